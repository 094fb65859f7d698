//! The swelling stage's part of validation: `[swelling]` checked and resolved into a
//! [`SwellingSetup`] (the front, the step and scalings, the coupling).

use super::checks::*;
use super::*;
use crate::physics::timestep::{
    check_time_step, critical_time_step, mass_scaling_for, StepCheck, DT_REFUSE_FRACTION,
    DT_WARN_FRACTION,
};

/// The network front's default event window: the update interval over this.
pub const DEFAULT_EVENTS_PER_UPDATE: f64 = 100.0;

impl Config {
    pub(super) fn validate_swelling(
        &self,
        m_dry_min: f64,
        k_max: f64,
    ) -> Result<std::result::Result<SwellingSetup, String>> {
        let sw = &self.swelling;
        if !sw.enabled {
            return Ok(Err("swelling.enabled = false in the configuration".into()));
        }
        let front = match sw.front.model.as_deref() {
            None | Some("power_law") => match self.power_law_front()? {
                Ok(f) => FrontLaw::PowerLaw(f),
                Err(why) => return Ok(Err(why)),
            },
            Some("network") => {
                let f = &sw.front;
                if f.a_mm.is_some() || f.b.is_some() {
                    return Err(Error::invalid(
                        "swelling.front.a_mm",
                        format!("{:?} / b = {:?}", f.a_mm, f.b),
                        "not with model = \"network\": the network predicts the front (give \
                         preset to compare it with a measured one)",
                    ));
                }
                let surface_tension = f
                    .surface_tension_n_per_m
                    .unwrap_or(WATER_20C_SURFACE_TENSION_N_PER_M);
                let viscosity = f.viscosity_pa_s.unwrap_or(WATER_20C_VISCOSITY_PA_S);
                positive("swelling.front.surface_tension_n_per_m", surface_tension)?;
                positive("swelling.front.viscosity_pa_s", viscosity)?;
                let window = f
                    .event_window_s
                    .unwrap_or(sw.update_interval_s / DEFAULT_EVENTS_PER_UPDATE);
                non_negative("swelling.front.event_window_s", window)?;
                if window > sw.update_interval_s {
                    return Err(Error::invalid(
                        "swelling.front.event_window_s",
                        window,
                        format!(
                            "must be at most swelling.update_interval_s = {}",
                            sw.update_interval_s
                        ),
                    ));
                }
                let fraction = f.event_fraction.unwrap_or(DEFAULT_EVENT_FRACTION);
                if !(0.0..1.0).contains(&fraction) {
                    return Err(Error::invalid(
                        "swelling.front.event_fraction",
                        fraction,
                        "must be at least 0 (off) and less than 1",
                    ));
                }
                FrontLaw::Network {
                    liquid: NetworkLiquid {
                        surface_tension_n_per_m: surface_tension,
                        viscosity_pa_s: viscosity,
                        event_window_s: window,
                        event_fraction: fraction,
                    },
                    reference: self.power_law_front()?.ok(),
                }
            }
            Some(other) => {
                return Err(Error::invalid(
                    "swelling.front.model",
                    format!("{other:?}"),
                    "must be \"power_law\" (Table 6's y = a·t^b, the default) or \"network\" \
                     (the pore network's capillary imbibition)",
                ))
            }
        };
        if matches!(front, FrontLaw::PowerLaw(_)) {
            let f = &sw.front;
            for (key, given) in [
                ("surface_tension_n_per_m", f.surface_tension_n_per_m),
                ("viscosity_pa_s", f.viscosity_pa_s),
                ("event_window_s", f.event_window_s),
                ("event_fraction", f.event_fraction),
            ] {
                if let Some(v) = given {
                    return Err(Error::invalid(
                        format!("swelling.front.{key}"),
                        v,
                        "is a property of the network front's liquid: give model = \"network\" \
                         or leave it out",
                    ));
                }
            }
        }
        let n = &self.numerics;
        let dt = sw.dt_s.unwrap_or(n.dt_s);
        let mass_scaling = sw.mass_scaling.unwrap_or(n.mass_scaling);
        positive("swelling.dt_s", dt)?;
        positive("swelling.mass_scaling", mass_scaling)?;
        positive("swelling.update_interval_s", sw.update_interval_s)?;
        positive("swelling.output_interval_s", sw.output_interval_s)?;
        positive("swelling.end_time_s", sw.end_time_s)?;
        positive(
            "swelling.water_density_kg_per_m3",
            sw.water_density_kg_per_m3,
        )?;
        in_range_open(
            "swelling.breakup_cluster_fraction",
            sw.breakup_cluster_fraction,
            0.0,
            1.0,
        )?;
        let tc = critical_time_step(m_dry_min * mass_scaling, k_max);
        if let StepCheck::Refuse { fraction } = check_time_step(dt, tc) {
            return Err(Error::invalid(
                "swelling.dt_s",
                dt,
                format!(
                    "is {fraction:.2}·tc, above the stable {DT_REFUSE_FRACTION}·tc of the \
                     swelling stage (tc = {tc:.3e} s with mass scaling {mass_scaling}): use \
                     dt_s ≤ {:.3e}, or swelling.mass_scaling ≥ {:.3e}; numerics.time_scaling \
                     (now {}) shortens the simulated time instead",
                    DT_WARN_FRACTION * tc,
                    mass_scaling * mass_scaling_for(dt, tc, DT_WARN_FRACTION),
                    n.time_scaling
                ),
            ));
        }
        let updates = (sw.end_time_s / sw.update_interval_s).ceil();
        let coupling = match sw.coupling {
            CouplingKind::Equilibrium => {
                if n.time_scaling != 1.0 {
                    return Err(Error::invalid(
                        "numerics.time_scaling",
                        n.time_scaling,
                        "applies to swelling.coupling = \"time_scaled\" only: the \
                         equilibrium coupling (the default) relaxes the tablet after every \
                         update instead; remove it or set swelling.coupling = \"time_scaled\"",
                    ));
                }
                in_range_open(
                    "swelling.relax_unbalanced_force",
                    sw.relax_unbalanced_force,
                    0.0,
                    1.0,
                )?;
                if sw.relax_check_steps < 1 {
                    return Err(Error::invalid(
                        "swelling.relax_check_steps",
                        sw.relax_check_steps,
                        "at least 1",
                    ));
                }
                if sw.relax_max_steps < sw.relax_check_steps {
                    return Err(Error::invalid(
                        "swelling.relax_max_steps",
                        sw.relax_max_steps,
                        format!(
                            "at least swelling.relax_check_steps = {}",
                            sw.relax_check_steps
                        ),
                    ));
                }
                let planned = updates * sw.relax_max_steps as f64;
                if !(planned.is_finite() && planned <= MAX_STAGE_STEPS as f64) {
                    return Err(Error::invalid(
                        "swelling.relax_max_steps",
                        sw.relax_max_steps,
                        format!(
                            "allows {planned:.3e} steps over {updates:.3e} updates: at most \
                             {MAX_STAGE_STEPS}"
                        ),
                    ));
                }
                let drag = sw
                    .relax_drag_rate_per_s
                    .unwrap_or(DEFAULT_RELAX_DRAG_TIMES_TC / tc);
                if !(drag.is_finite() && drag >= 0.0) {
                    return Err(Error::invalid(
                        "swelling.relax_drag_rate_per_s",
                        drag,
                        "a finite rate ≥ 0 (1/s)",
                    ));
                }
                if drag * dt > 0.5 {
                    return Err(Error::invalid(
                        "swelling.relax_drag_rate_per_s",
                        drag,
                        format!(
                            "at most 0.5 / swelling dt = {:e} 1/s (the drag must not stop a \
                             particle within one step)",
                            0.5 / dt
                        ),
                    ));
                }
                let rest = sw
                    .relax_max_speed_m_per_s
                    .unwrap_or(DEFAULT_RELAX_REST_DISTANCE_PER_TC_M / tc);
                if rest.is_nan() || rest <= 0.0 {
                    return Err(Error::invalid(
                        "swelling.relax_max_speed_m_per_s",
                        rest,
                        "a speed > 0 (m/s), inf to switch the bound off, or leave it out (the default \
                         bound)",
                    ));
                }
                Coupling::Equilibrium(Relaxation {
                    unbalanced_force: sw.relax_unbalanced_force,
                    drag_rate_per_s: drag,
                    check_steps: sw.relax_check_steps,
                    max_steps: sw.relax_max_steps,
                    max_speed_m_per_s: rest.is_finite().then_some(rest),
                })
            }
            CouplingKind::TimeScaled => {
                let sim_update = sw.update_interval_s / n.time_scaling;
                let steps_per_update = (sim_update / dt).round() as u64;
                if steps_per_update < 1 {
                    return Err(Error::invalid(
                        "swelling.update_interval_s",
                        sw.update_interval_s,
                        format!(
                            "is shorter than one step: at least swelling dt × \
                             numerics.time_scaling = {:e} s",
                            dt * n.time_scaling
                        ),
                    ));
                }
                let planned = updates * steps_per_update as f64;
                if !(planned.is_finite() && planned <= MAX_STAGE_STEPS as f64) {
                    return Err(Error::invalid(
                        "swelling.end_time_s",
                        sw.end_time_s,
                        format!(
                            "plans {planned:.3e} steps ({updates:.3e} updates of \
                             {steps_per_update} steps of dt = {dt:e} s at \
                             numerics.time_scaling = {}): at most {MAX_STAGE_STEPS}",
                            n.time_scaling
                        ),
                    ));
                }
                Coupling::TimeScaled { steps_per_update }
            }
        };
        if sw.output_interval_s > sw.end_time_s {
            return Err(Error::invalid(
                "swelling.output_interval_s",
                sw.output_interval_s,
                format!(
                    "must be at most swelling.end_time_s = {} (the run would have no output \
                     before its end)",
                    sw.end_time_s
                ),
            ));
        }
        // The interval the steps make: the configured one, unless the time-scaled coupling
        // rounds it to a whole number of steps.
        let interval = match coupling {
            Coupling::TimeScaled { steps_per_update } => {
                let made = steps_per_update as f64 * dt * n.time_scaling;
                if (made - sw.update_interval_s).abs() <= 1e-9 * sw.update_interval_s {
                    sw.update_interval_s
                } else {
                    made
                }
            }
            Coupling::Equilibrium(_) => sw.update_interval_s,
        };
        let ratio = sw.output_interval_s / interval;
        let updates_per_output = ratio.round() as u64;
        if updates_per_output < 1 || (ratio - updates_per_output as f64).abs() > 1e-6 * ratio {
            let made = if interval == sw.update_interval_s {
                String::new()
            } else {
                format!(
                    ", which the time-scaled coupling runs as {interval:e} s (a whole number of \
                     steps of swelling dt × numerics.time_scaling)"
                )
            };
            return Err(Error::invalid(
                "swelling.output_interval_s",
                sw.output_interval_s,
                format!(
                    "must be a whole multiple of swelling.update_interval_s = {}{made}",
                    sw.update_interval_s
                ),
            ));
        }
        in_range(
            "swelling.stop_at_maximum_growth",
            sw.stop_at_maximum_growth,
            0.0,
            1.0,
        )?;
        let stop_at_maximum = match sw.stop_at_maximum_window_s {
            None => None,
            Some(window_s) => {
                positive("swelling.stop_at_maximum_window_s", window_s)?;
                if window_s < sw.output_interval_s || window_s >= sw.end_time_s {
                    return Err(Error::invalid(
                        "swelling.stop_at_maximum_window_s",
                        window_s,
                        format!(
                            "must be at least swelling.output_interval_s = {} (the window \
                             holds the outputs it compares) and less than \
                             swelling.end_time_s = {}",
                            sw.output_interval_s, sw.end_time_s
                        ),
                    ));
                }
                Some(MaximumStop {
                    window_s,
                    growth: sw.stop_at_maximum_growth,
                })
            }
        };
        Ok(Ok(SwellingSetup {
            front,
            dt_s: dt,
            mass_scaling,
            time_scaling: n.time_scaling,
            coupling,
            updates_per_output,
            update_interval_s: interval,
            end_time_s: sw.end_time_s,
            stop_at_maximum,
            water_density_kg_per_m3: sw.water_density_kg_per_m3,
            breakup_cluster_fraction: sw.breakup_cluster_fraction,
            tc_s: tc,
            eroded: sw.eroded,
        }))
    }

    /// The power-law front of `[swelling].front` (a preset, or a and b, or the run's name
    /// if it is a Table 6 formulation); `Ok(Err)` when none is given.
    fn power_law_front(
        &self,
    ) -> Result<std::result::Result<crate::physics::front::PowerLawFront, String>> {
        use crate::physics::front::{table6, PowerLawFront, TABLE6};
        let sw = &self.swelling;
        let presets = TABLE6.map(|(n, _)| n).join(", ");
        let front = match (&sw.front.preset, sw.front.a_mm, sw.front.b) {
            (Some(p), None, None) => table6(p).ok_or_else(|| {
                Error::invalid(
                    "swelling.front.preset",
                    format!("{p:?}"),
                    format!("must be a Table 6 formulation: {presets}"),
                )
            })?,
            (None, Some(a), Some(b)) => {
                positive("swelling.front.a_mm", a)?;
                positive("swelling.front.b", b)?;
                PowerLawFront { a_mm: a, b }
            }
            (None, None, None) => match table6(&self.name) {
                Some(f) => f,
                None => {
                    return Ok(Err(format!(
                        "swelling.front is unset and the run name {:?} is not a Table 6 \
                         formulation: give swelling.front.preset (one of {presets}) or \
                         swelling.front.a_mm and .b",
                        self.name
                    )))
                }
            },
            _ => {
                let f = &sw.front;
                let given: Vec<String> = [
                    f.preset.as_ref().map(|p| format!("preset = {p:?}")),
                    f.a_mm.map(|a| format!("a_mm = {a}")),
                    f.b.map(|b| format!("b = {b}")),
                ]
                .into_iter()
                .flatten()
                .collect();
                return Err(Error::invalid(
                    "swelling.front",
                    format!("{{ {} }}", given.join(", ")),
                    "give either preset, or both a_mm and b",
                ));
            }
        };
        Ok(Ok(front))
    }
}
