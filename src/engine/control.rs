//! The control stage's state and parameters, shared by both backends: the upper punch's
//! force control of the compaction protocol (SPEC §7) runs inside the engine, once per
//! step, so that the GPU never needs a per-step read-back. The CPU twin is
//! [`crate::engine::cpu::control::control`]; the WGSL one is `shaders/control.wgsl`.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::config::SpeedProfile;

/// Slowest punch speed, as a fraction of the mean (keeps the sine's ends from stalling).
pub const SPEED_FLOOR_FRACTION: f64 = 0.02;

/// Punch speed profile over the planned stroke.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PunchProfile {
    pub kind: SpeedProfile,
    pub mean_speed_m_per_s: f64,
    /// Duration of the planned stroke, stroke / mean speed (s).
    pub stroke_time_s: f64,
}

impl PunchProfile {
    /// Speed (m/s, ≥ 0) at time `t_s` since the start of loading. The sinusoidal profile is
    /// (π/2)·v̄·sin(πt/T): its mean over the planned stroke T is v̄; the punch slows towards
    /// the end of the planned stroke, as a press does towards its bottom dead centre.
    pub fn speed(&self, t_s: f64) -> f64 {
        let v = self.mean_speed_m_per_s;
        let raw = match self.kind {
            SpeedProfile::Constant => v,
            SpeedProfile::Sinusoidal => {
                if (0.0..=self.stroke_time_s).contains(&t_s) {
                    0.5 * PI * v * (PI * t_s / self.stroke_time_s).sin()
                } else {
                    0.0
                }
            }
        };
        raw.max(SPEED_FLOOR_FRACTION * v)
    }
}

/// The force control of the upper punch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PunchControl {
    pub profile: PunchProfile,
    /// Die cross-section (m²).
    pub area_m2: f64,
    /// The punch turns when its pressure reaches this (Pa).
    pub target_pa: f64,
    /// Loading fails when the punch passes this height without reaching the target (m).
    pub stroke_end_m: f64,
}

/// Phase of the controlled punch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Moving down with the profile until the target pressure.
    Loading = 0,
    /// Retracting with the mirrored profile until it loses contact.
    Unloading = 1,
    /// No punch control (ejection, relaxation).
    Free = 2,
}

/// What made the control stage halt the engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Event {
    /// The punch pressure reached the target; the punch turned.
    TargetReached,
    /// The retracting punch lost its last contact.
    LostContact,
    /// The punch passed the planned stroke end without reaching the target.
    StrokeEnd,
}

/// State of the control stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlState {
    /// Steps done since the engine started.
    pub step: u64,
    pub phase: Phase,
    /// Step at which the phase began.
    pub phase_start: u64,
    /// Loading steps before the turn.
    pub turn_steps: u64,
    /// Last event, until the host clears it.
    pub event: Option<Event>,
    pub peak_pressure_pa: f64,
    /// Punch pressure of the last step (Pa).
    pub pressure_pa: f64,
}

impl Default for ControlState {
    fn default() -> Self {
        ControlState {
            step: 0,
            phase: Phase::Free,
            phase_start: 0,
            turn_steps: 0,
            event: None,
            peak_pressure_pa: 0.0,
            pressure_pa: 0.0,
        }
    }
}

impl ControlState {
    /// Loading from step `step` on.
    pub fn loading(step: u64) -> Self {
        ControlState {
            step,
            phase: Phase::Loading,
            phase_start: step,
            ..Default::default()
        }
    }

    /// Upper punch velocity (m/s, along z) for the next step in the current phase.
    pub fn punch_velocity(&self, punch: &PunchControl, dt_s: f64) -> f64 {
        let into_phase = self.step - self.phase_start;
        match self.phase {
            Phase::Loading => -punch.profile.speed(into_phase as f64 * dt_s),
            Phase::Unloading => punch
                .profile
                .speed((self.turn_steps as f64 - into_phase as f64) * dt_s),
            Phase::Free => 0.0,
        }
    }
}

/// Event codes of `Control.event` in types.wgsl.
pub fn event_code(e: Option<Event>) -> u32 {
    match e {
        None => 0,
        Some(Event::TargetReached) => 1,
        Some(Event::LostContact) => 2,
        Some(Event::StrokeEnd) => 3,
    }
}

/// The event of a `Control.event` code (4, a list overflow, is the GPU engine's own).
pub fn event_of_code(code: u32) -> Option<Event> {
    match code {
        1 => Some(Event::TargetReached),
        2 => Some(Event::LostContact),
        3 => Some(Event::StrokeEnd),
        _ => None,
    }
}

/// Phase of a `Control.phase` code.
pub fn phase_of_code(code: u32) -> Phase {
    match code {
        0 => Phase::Loading,
        1 => Phase::Unloading,
        _ => Phase::Free,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoidal_profile_has_the_configured_mean_over_the_stroke() {
        let p = PunchProfile {
            kind: SpeedProfile::Sinusoidal,
            mean_speed_m_per_s: 0.026,
            stroke_time_s: 0.05,
        };
        let n = 100_000;
        let mean: f64 = (0..n)
            .map(|i| p.speed((i as f64 + 0.5) / n as f64 * 0.05))
            .sum::<f64>()
            / n as f64;
        // The floor adds at most SPEED_FLOOR_FRACTION² of the mean near the ends.
        assert!((mean / 0.026 - 1.0).abs() < 1e-3, "{mean}");
        assert!((p.speed(0.025) - 0.5 * PI * 0.026).abs() < 1e-12);
        assert_eq!(p.speed(0.0), SPEED_FLOOR_FRACTION * 0.026);
        let c = PunchProfile {
            kind: SpeedProfile::Constant,
            ..p
        };
        assert_eq!(c.speed(0.3), 0.026);
    }

    #[test]
    fn event_codes_round_trip() {
        for e in [
            None,
            Some(Event::TargetReached),
            Some(Event::LostContact),
            Some(Event::StrokeEnd),
        ] {
            assert_eq!(event_of_code(event_code(e)), e);
        }
    }
}
