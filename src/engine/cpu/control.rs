//! Control stage: the upper punch's force control after every step (SPEC §7), the twin of
//! `shaders/control.wgsl`. The rebuild criterion, which the WGSL stage also decides, is
//! [`crate::engine::Simulation::needs_rebuild`] on the CPU.

use crate::engine::control::{ControlState, Event, Phase, PunchControl};
use crate::engine::state::WallTotals;
use crate::engine::state::{Walls, UPPER_PUNCH};

/// Advances the control state by the step just taken (whose wall totals are `totals`):
/// raises the protocol's events and sets the punch velocity of the next step.
pub fn control(
    state: &mut ControlState,
    punch: &PunchControl,
    totals: &WallTotals,
    walls: &mut Walls,
    dt_s: f64,
) {
    let t_phase = state.step - state.phase_start;
    state.step += 1;
    let pressure = totals.force[UPPER_PUNCH].z / punch.area_m2;
    state.pressure_pa = pressure;
    match state.phase {
        Phase::Loading => {
            state.peak_pressure_pa = state.peak_pressure_pa.max(pressure);
            if pressure >= punch.target_pa {
                state.event = Some(Event::TargetReached);
                state.phase = Phase::Unloading;
                state.turn_steps = t_phase;
                state.phase_start = state.step;
            } else if walls[UPPER_PUNCH].position_m <= punch.stroke_end_m {
                state.event = Some(Event::StrokeEnd);
            }
        }
        Phase::Unloading => {
            if totals.contacts[UPPER_PUNCH] == 0 {
                state.event = Some(Event::LostContact);
            }
        }
        Phase::Free => {}
    }
    walls[UPPER_PUNCH].velocity_m_per_s = state.punch_velocity(punch, dt_s);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SpeedProfile;
    use crate::engine::control::PunchProfile;
    use crate::engine::state::die_walls;
    use glam::DVec3;

    fn punch() -> PunchControl {
        PunchControl {
            profile: PunchProfile {
                kind: SpeedProfile::Constant,
                mean_speed_m_per_s: 0.5,
                stroke_time_s: 1.0,
            },
            area_m2: 2.0,
            target_pa: 10.0,
            stroke_end_m: 0.1,
        }
    }

    fn totals(force_z: f64, contacts: u32) -> WallTotals {
        let mut t = WallTotals::default();
        t.force[UPPER_PUNCH] = DVec3::new(0.0, 0.0, force_z);
        t.contacts[UPPER_PUNCH] = contacts;
        t
    }

    #[test]
    fn punch_turns_at_the_target_and_stops_when_out_of_contact() {
        let p = punch();
        let mut walls = die_walls(1.0, 1.0);
        let mut s = ControlState::loading(0);
        for _ in 0..3 {
            control(&mut s, &p, &totals(4.0, 5), &mut walls, 1e-3);
            assert_eq!(s.event, None);
            assert_eq!(walls[UPPER_PUNCH].velocity_m_per_s, -0.5);
        }
        // 20 N over 2 m² = 10 Pa: the target.
        control(&mut s, &p, &totals(20.0, 5), &mut walls, 1e-3);
        assert_eq!(s.event, Some(Event::TargetReached));
        assert_eq!(
            (s.phase, s.turn_steps, s.phase_start),
            (Phase::Unloading, 3, 4)
        );
        assert_eq!(s.peak_pressure_pa, 10.0);
        assert_eq!(walls[UPPER_PUNCH].velocity_m_per_s, 0.5);
        s.event = None;
        control(&mut s, &p, &totals(5.0, 2), &mut walls, 1e-3);
        assert_eq!(s.event, None);
        control(&mut s, &p, &totals(0.0, 0), &mut walls, 1e-3);
        assert_eq!(s.event, Some(Event::LostContact));
    }

    #[test]
    fn stroke_end_without_the_target_is_an_event() {
        let p = punch();
        let mut walls = die_walls(1.0, 0.1);
        let mut s = ControlState::loading(0);
        control(&mut s, &p, &totals(1.0, 1), &mut walls, 1e-3);
        assert_eq!(s.event, Some(Event::StrokeEnd));
    }
}
