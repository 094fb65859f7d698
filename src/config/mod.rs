//! Run configuration in three steps: the TOML types with their defaults from SPEC §2–7
//! ([`types`]; unknown keys rejected), the checks of every field (`checks`), and the
//! resolution into a [`Setup`] ready to run (`resolve`: materials and their contact
//! parameters through [`crate::physics::params`], particle counts, pair table, critical
//! step; `swelling`: the swelling stage). [`Config::validate`] runs the last two; each error
//! names the field, the value and what is allowed.

mod checks;
pub mod presets;
mod resolve;
pub mod sizes;
mod swelling;
pub mod types;

use std::path::Path;

use crate::error::{Error, Result};

pub use resolve::{
    punch_advance_per_tc, stroke_end_pressure_pa, tablet_particles, DENSEST_FILL,
    MAX_PUNCH_ADVANCE_PER_TC,
};
pub use types::*;

/// The quick-start configuration embedded in the binary (`tabletdem run` with no config).
pub const QUICKSTART_TOML: &str = include_str!("../../configs/quickstart.toml");

impl Config {
    /// Parses TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config> {
        toml::from_str(text).map_err(|e| {
            let (location, context) = e
                .span()
                .map(|s| {
                    let before = &text[..s.start.min(text.len())];
                    let line = before.matches('\n').count() + 1;
                    let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                    // A span on a key (an unknown field) names that key's table; a span
                    // on a value names the value's key.
                    let after = &text[s.end.min(text.len())..];
                    let on_key = after.trim_start_matches([' ', '\t']).starts_with('=');
                    let context = if on_key {
                        table_header(before)
                            .map(|h| format!("{h}: "))
                            .unwrap_or_default()
                    } else {
                        key_context(before)
                    };
                    (format!(":{line}:{col}"), context)
                })
                .unwrap_or_default();
            let mut message = e.message().replace('\n', " ").trim().to_string();
            // Name what is duplicated (the span covers the key or the table's name).
            if message == "duplicate key" {
                if let Some(s) = e.span() {
                    let what = text.get(s.clone()).unwrap_or("").trim();
                    if !what.is_empty() && what.len() <= 100 {
                        message = format!("duplicate key `{what}`");
                    }
                }
            }
            Error::Parse {
                path: origin.to_string(),
                location,
                message: format!("{context}{message}"),
            }
        })
    }

    /// Reads and parses a TOML file.
    pub fn from_file(path: &Path) -> Result<Config> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("read config", path, e))?;
        Config::from_toml(&text, &path.display().to_string())
    }

    /// The embedded quick-start configuration.
    pub fn quickstart() -> Config {
        Config::from_toml(QUICKSTART_TOML, "quickstart.toml").expect("embedded quickstart parses")
    }

    /// This config with `[contact]` k1 and kp set: the one route by which a fitted pair
    /// (a calibration's candidate, `reproduce`'s calibrated set) enters a config. Refused
    /// where a material overrides either, since the pair would not reach that material.
    pub fn with_contact(&self, k1_n_per_m: f64, kp_n_per_m: f64) -> Result<Config> {
        if let Some(m) = self.materials.iter().find(|m| {
            m.contact
                .as_ref()
                .is_some_and(|c| c.k1_n_per_m.is_some() || c.kp_n_per_m.is_some())
        }) {
            return Err(Error::invalid(
                format!("materials.{}.contact", m.name),
                "k1_n_per_m/kp_n_per_m set",
                "a fitted k1/kp pair is set in [contact] for every material: remove the \
                 per-material values",
            ));
        }
        let mut c = self.clone();
        c.contact.k1_n_per_m = k1_n_per_m;
        c.contact.kp_n_per_m = kp_n_per_m;
        Ok(c)
    }

    /// Checks every value and resolves materials, counts and pair parameters.
    pub fn validate(&self) -> Result<Setup> {
        self.check_fields()?;
        self.resolve()
    }
}

/// "field `key` in [table]: " for the value that starts right after `before`, so that a
/// type error names its field (toml reports only the span).
fn key_context(before: &str) -> String {
    let line = before.rsplit('\n').next().unwrap_or("");
    let Some(eq) = line.rfind('=') else {
        return String::new();
    };
    let key = line[..eq]
        .trim()
        .rsplit(|c: char| c == '{' || c == ',' || c.is_whitespace())
        .next()
        .unwrap_or("")
        .trim_matches('"');
    if key.is_empty() {
        return String::new();
    }
    let table = table_header(before)
        .map(|h| format!(" in {h}"))
        .unwrap_or_default();
    format!("field `{key}`{table}: ")
}

/// The last table header (`[die]`, `[[materials]]`) in `before`, if any.
fn table_header(before: &str) -> Option<&str> {
    before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
}

/// Largest particle count a configuration may ask for (u32 ids, headroom for the GPU).
pub const MAX_PARTICLES: u64 = 100_000_000;

/// Most porosity voxels across the die (`numerics.porosity_voxel_m`): a voxel layer is then
/// at most 2³⁰ bits (128 MiB), as for the porosity maps
/// ([`crate::analysis::maps::MAX_VOXELS_PER_AXIS`]).
pub const MAX_POROSITY_VOXELS_PER_AXIS: f64 = crate::analysis::maps::MAX_VOXELS_PER_AXIS as f64;

/// Largest ratio of the largest to the smallest sphere that can be drawn: the cell grid is
/// sized by the largest, so a cell would otherwise hold ~ratio³ of the smallest (powders:
/// D90/D10 of 2–10).
pub const MAX_SIZE_RATIO: f64 = 1000.0;

/// Most simulated steps the swelling stage may plan: far inside u64 products of step counts
/// and exact in f64 (2⁴⁸ ≈ 2.8·10¹⁴ steps, centuries at any speed this code reaches).
pub const MAX_STAGE_STEPS: u64 = 1 << 48;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fitted_pair_enters_by_with_contact_and_is_refused_under_overrides() {
        let c = Config::quickstart()
            .with_contact(8_000.0, 110_000.0)
            .unwrap();
        let s = c.validate().unwrap();
        assert_eq!(
            (s.materials[0].contact.k1, s.materials[0].contact.kp),
            (8_000.0, 110_000.0)
        );
        let mut over = Config::quickstart();
        let mut m = presets::preset("PH101").unwrap().to_spec();
        m.contact = Some(ContactOverride {
            kp_n_per_m: Some(120_000.0),
            ..ContactOverride::default()
        });
        over.materials.push(m);
        let e = over
            .with_contact(8_000.0, 110_000.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("materials.PH101.contact"), "{e}");
    }

    #[test]
    fn quickstart_and_shipped_configs_validate() {
        let q = Config::quickstart().validate().unwrap();
        assert!(!q.materials.is_empty());
        for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let setup = Config::from_file(&path).unwrap().validate();
                assert!(setup.is_ok(), "{}: {:?}", path.display(), setup.err());
            }
        }
    }

    #[test]
    fn the_default_rest_bound_is_a_distance_per_contact_time_and_inf_switches_it_off() {
        // The quick-start with `old` replaced by `new` in its text.
        let bound = |old: &str, new: &str| {
            let text = QUICKSTART_TOML.replace(old, new);
            let s = Config::from_toml(&text, "q").unwrap().validate().unwrap();
            let sw = *s.swelling().unwrap();
            match sw.coupling {
                Coupling::Equilibrium(r) => (r.max_speed_m_per_s, sw.tc_s),
                Coupling::TimeScaled { .. } => panic!("not the equilibrium coupling"),
            }
        };
        // The quick-start's tc = 7.246 µs gives the study's 20 µm/s (docs/validation.md).
        let (v, tc) = bound("", "");
        let v = v.unwrap();
        assert!((v * tc / DEFAULT_RELAX_REST_DISTANCE_PER_TC_M - 1.0).abs() < 1e-12);
        assert!((v / 2e-5 - 1.0).abs() < 1e-3, "{v}");
        // Ten times the mass scaling: tc × √10, the bound / √10.
        let (v10, tc10) = bound("mass_scaling = 1e4", "mass_scaling = 1e5");
        assert!((tc10 / tc / 10f64.sqrt() - 1.0).abs() < 1e-12);
        assert!((v10.unwrap() * 10f64.sqrt() / v - 1.0).abs() < 1e-12);
        assert_eq!(
            bound(
                "[swelling]\n",
                "[swelling]\nrelax_max_speed_m_per_s = 3e-5\n"
            )
            .0,
            Some(3e-5)
        );
        assert_eq!(
            bound(
                "[swelling]\n",
                "[swelling]\nrelax_max_speed_m_per_s = inf\n"
            )
            .0,
            None
        );
        assert_eq!(
            SwellingSpec::default().update_interval_s,
            DEFAULT_UPDATE_INTERVAL_S
        );
    }

    #[test]
    fn a_time_scaled_interval_rounded_to_whole_steps_must_still_hold_the_outputs() {
        let text = |interval: f64, output: f64| {
            QUICKSTART_TOML
                .replace("[swelling]\n", "[swelling]\ncoupling = \"time_scaled\"\n")
                .replace("[numerics]\n", "[numerics]\ntime_scaling = 1000\n")
                .replace(
                    "update_interval_s = 0.00625",
                    &format!("update_interval_s = {interval}"),
                )
                .replace(
                    "output_interval_s = 0.5",
                    &format!("output_interval_s = {output}"),
                )
        };
        // dt = 1e-6 s at S = 1000: 0.00625 s is 6.25 steps, run as 6 (0.006 s), which
        // 0.5 s is no whole multiple of: refused, naming what the steps make.
        let e = Config::from_toml(&text(0.00625, 0.5), "q")
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("swelling.output_interval_s = 0.5"), "{e}");
        assert!(e.contains("runs as 6e-3 s"), "{e}");
        // 0.006 s is 6 whole steps; 0.48 s is 80 of its updates.
        let s = Config::from_toml(&text(0.006, 0.48), "q")
            .unwrap()
            .validate()
            .unwrap();
        let sw = s.swelling().unwrap();
        assert_eq!(sw.updates_per_output, 80);
        assert!(matches!(
            sw.coupling,
            Coupling::TimeScaled {
                steps_per_update: 6
            }
        ));
    }

    #[test]
    fn the_network_front_resolves_its_liquid_and_refuses_what_does_not_belong() {
        let material = |theta: f64| {
            format!("[[materials]]\nname = \"PH101\"\npreset = \"PH101\"\ncontact_angle_deg = {theta}\n")
        };
        let with_front = |front: &str, extra: &str| {
            QUICKSTART_TOML
                .replace(
                    r#"front = { preset = "ph101_eps22" }"#,
                    &format!("front = {front}"),
                )
                .replace("[formulation]\n", &format!("{extra}[formulation]\n"))
        };
        let s = Config::from_toml(&with_front(r#"{ model = "network" }"#, ""), "q")
            .unwrap()
            .validate()
            .unwrap();
        let sw = s.swelling().unwrap();
        let FrontLaw::Network { liquid, reference } = sw.front else {
            panic!("{:?}", sw.front)
        };
        assert_eq!(liquid.surface_tension_n_per_m, 0.0728);
        assert_eq!(liquid.viscosity_pa_s, 1.002e-3);
        assert_eq!(liquid.event_window_s, 0.00625 / 100.0);
        assert_eq!(liquid.event_fraction, DEFAULT_EVENT_FRACTION);
        // The run's name "quickstart" is no Table 6 formulation: nothing to compare with.
        assert_eq!(reference, None);
        assert!((s.materials[0].contact_angle_rad - 40f64.to_radians()).abs() < 1e-15);
        let s = Config::from_toml(
            &with_front(
                r#"{ model = "network", preset = "ph101_eps15", surface_tension_n_per_m = 0.07, viscosity_pa_s = 7e-4, event_window_s = 1e-5, event_fraction = 0.3 }"#,
                &material(30.0),
            ),
            "q",
        )
        .unwrap()
        .validate()
        .unwrap();
        let sw = s.swelling().unwrap();
        let FrontLaw::Network { liquid, .. } = sw.front else {
            panic!("{:?}", sw.front)
        };
        assert_eq!((liquid.event_window_s, liquid.event_fraction), (1e-5, 0.3));
        assert_eq!(
            sw.front.power_law(),
            crate::physics::front::table6("ph101_eps15")
        );
        assert!((s.materials[0].contact_angle_rad - 30f64.to_radians()).abs() < 1e-15);
        let refused = |front: &str, extra: &str| {
            Config::from_toml(&with_front(front, extra), "q")
                .unwrap()
                .validate()
                .unwrap_err()
                .to_string()
        };
        let m95 = material(95.0);
        for (front, extra, key) in [
            (
                r#"{ model = "network", a_mm = 0.4, b = 0.5 }"#,
                "",
                "swelling.front.a_mm",
            ),
            (r#"{ model = "capillary" }"#, "", "swelling.front.model"),
            (
                r#"{ preset = "ph101_eps22", viscosity_pa_s = 1e-3 }"#,
                "",
                "swelling.front.viscosity_pa_s",
            ),
            (
                r#"{ model = "network", surface_tension_n_per_m = -1 }"#,
                "",
                "swelling.front.surface_tension_n_per_m",
            ),
            (
                r#"{ model = "network", event_window_s = 1 }"#,
                "",
                "swelling.front.event_window_s",
            ),
            (
                r#"{ model = "network", event_fraction = 1 }"#,
                "",
                "swelling.front.event_fraction",
            ),
            (
                r#"{ preset = "ph101_eps22", event_fraction = 0.1 }"#,
                "",
                "swelling.front.event_fraction",
            ),
            (
                r#"{ model = "network" }"#,
                m95.as_str(),
                "materials[PH101].contact_angle_deg",
            ),
        ] {
            let e = refused(front, extra);
            assert!(e.contains(key), "{front} {extra}: {e}");
        }
    }

    #[test]
    fn the_stop_at_the_maximum_needs_a_window_without_growth_after_the_front() {
        let stop = MaximumStop {
            window_s: 2.0,
            growth: 0.01,
        };
        // Outputs every 0.5 s.
        let curve = |f: &dyn Fn(f64) -> f64, to: f64| -> Vec<(f64, f64)> {
            (0..=(to * 2.0) as usize)
                .map(|k| (k as f64 * 0.5, f(k as f64 * 0.5)))
                .collect()
        };
        // Still rising by 2% of its value over the window: not past the maximum.
        let rising = curve(&|t| 0.1 * (1.0 + 0.01 * t), 10.0);
        assert!(!stop.reached(&rising, true));
        // Flat from 6 s: at 8 s the window (6, 8] adds nothing to the 6-s value.
        let flat = |t: f64| 0.2 * t.min(6.0) / 6.0;
        assert!(!stop.reached(&curve(&flat, 7.5), true));
        assert!(stop.reached(&curve(&flat, 8.0), true));
        // The front has not crossed: wetting goes on, so does the swelling.
        assert!(!stop.reached(&curve(&flat, 8.0), false));
        // A peak then a fall (erosion): past the maximum one window after it.
        let peak = |t: f64| 0.2 - 0.01 * (t - 5.0).abs();
        assert!(!stop.reached(&curve(&peak, 6.5), true));
        assert!(stop.reached(&curve(&peak, 7.0), true));
        // Growth at the allowance counts as reached, above it not: (6, 8] rises to
        // (1 + growth) × the 6-s value.
        let step = |g: f64| {
            move |t: f64| {
                if t <= 6.0 {
                    0.2
                } else {
                    0.2 * (1.0 + g)
                }
            }
        };
        assert!(stop.reached(&curve(&step(0.01), 8.0), true));
        assert!(!stop.reached(&curve(&step(0.011), 8.0), true));
        // A series shorter than the window, or never positive, has no maximum yet.
        assert!(!stop.reached(&curve(&flat, 1.5), true));
        assert!(!stop.reached(&curve(&|_| -0.01, 10.0), true));
        assert!(!stop.reached(&[], true));
    }

    #[test]
    fn the_stop_at_the_maximum_is_resolved_and_its_bad_values_are_refused() {
        let with = |extra: &str| {
            let text = QUICKSTART_TOML.replace("[swelling]\n", &format!("[swelling]\n{extra}\n"));
            Config::from_toml(&text, "q").unwrap().validate()
        };
        let sw = *with("").unwrap().swelling().unwrap();
        assert_eq!(sw.stop_at_maximum, None, "off by default");
        let sw = *with("stop_at_maximum_window_s = 2")
            .unwrap()
            .swelling()
            .unwrap();
        assert_eq!(
            sw.stop_at_maximum,
            Some(MaximumStop {
                window_s: 2.0,
                growth: DEFAULT_STOP_AT_MAXIMUM_GROWTH
            })
        );
        // The quick-start writes every 0.5 s and ends at 5 s.
        for (extra, field) in [
            (
                "stop_at_maximum_window_s = 0.25",
                "swelling.stop_at_maximum_window_s = 0.25",
            ),
            (
                "stop_at_maximum_window_s = 5",
                "swelling.stop_at_maximum_window_s = 5",
            ),
            (
                "stop_at_maximum_window_s = -1",
                "swelling.stop_at_maximum_window_s = -1",
            ),
            (
                "stop_at_maximum_window_s = nan",
                "swelling.stop_at_maximum_window_s = NaN",
            ),
            (
                "stop_at_maximum_growth = -0.1",
                "swelling.stop_at_maximum_growth = -0.1",
            ),
            (
                "stop_at_maximum_growth = 2",
                "swelling.stop_at_maximum_growth = 2",
            ),
        ] {
            let e = with(extra).unwrap_err().to_string();
            assert!(e.contains(field), "{extra}: {e}");
        }
    }

    #[test]
    fn median_pair_damping_ratio_gives_g0() {
        let s = Config::quickstart().validate().unwrap();
        let m = &s.materials[0];
        let m50 = m.sphere_mass(m.d50_m);
        let zeta = DEFAULT_DAMPING_RATIO;
        let want = 2.0 * zeta * (m.contact.k1 * m50 / 2.0).sqrt();
        assert!((m.contact.g0 / want - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mass_fractions_give_counts_in_proportion() {
        let text = r#"
            [formulation]
            total_particles = 10000
            components = [ { material = "PH101", mass_fraction = 0.95 },
                           { material = "CCS", mass_fraction = 0.05 } ]
            [compaction]
            target_pressure_mpa = 162
        "#;
        let s = Config::from_toml(text, "t").unwrap().validate().unwrap();
        assert_eq!(s.counts.iter().sum::<u64>(), 10000);
        let mass = |i: usize| {
            s.counts[i] as f64
                * s.materials[i].density_kg_per_m3
                * s.materials[i].size.mean_volume_m3()
        };
        let w = mass(1) / (mass(0) + mass(1));
        assert!((w - 0.05).abs() < 0.001, "{w}");
    }

    #[test]
    fn a_tablet_of_given_thickness_and_porosity_sets_the_count() {
        let config = |formulation: &str| {
            Config::from_toml(
                &format!(
                    "[formulation]\n{formulation}\n[die]\nradius_m = 5e-3\nheight_m = 6e-3\n\
                     [compaction]\ntarget_pressure_mpa = 162\n"
                ),
                "t",
            )
            .unwrap()
            .validate()
        };
        // The real tablet (10 mm × 2 mm) of a blend at η = 0.8: the spheres' volume is
        // πR²·H/η (to the rounding of the counts) and the blend keeps its mass fractions.
        let s = config(
            r#"tablet = { thickness_m = 2e-3, thickness_over_dense_height = 0.8 }
               components = [ { material = "PH101", mass_fraction = 0.92 },
                              { material = "CCS", mass_fraction = 0.08 } ]"#,
        )
        .unwrap();
        let volume = |i: usize| s.counts[i] as f64 * s.materials[i].size.mean_volume_m3();
        let solid = std::f64::consts::PI * 25e-6 * 2e-3 / 0.8;
        let total = s.counts.iter().sum::<u64>() as f64;
        assert!(((volume(0) + volume(1)) / solid - 1.0).abs() < 2.0 / total);
        let mass = |i: usize| volume(i) * s.materials[i].density_kg_per_m3;
        assert!((mass(1) / (mass(0) + mass(1)) - 0.08).abs() < 1e-4);
        assert!((4e5..1e6).contains(&total), "{total}");
        // One material: N = πR²·H/(η·E[V]).
        let one = config(
            r#"tablet = { thickness_m = 2e-3, thickness_over_dense_height = 0.8 }
               components = [ { material = "PH101", mass_fraction = 1.0 } ]"#,
        )
        .unwrap();
        let want = (solid / one.materials[0].size.mean_volume_m3()).round() as u64;
        assert_eq!(one.counts, vec![want]);
        // Bad ones name the field.
        for (formulation, field) in [
            (
                r#"tablet = { thickness_m = 2e-3, thickness_over_dense_height = 0.8 }
                   total_particles = 100
                   components = [ { material = "PH101", mass_fraction = 1.0 } ]"#,
                "formulation.total_particles",
            ),
            (
                r#"tablet = { thickness_m = 2e-3, thickness_over_dense_height = 0.8 }
                   components = [ { material = "PH101", count = 100 } ]"#,
                "formulation.tablet",
            ),
            (
                r#"tablet = { thickness_m = -2e-3, thickness_over_dense_height = 0.8 }
                   components = [ { material = "PH101", mass_fraction = 1.0 } ]"#,
                "formulation.tablet.thickness_m",
            ),
            (
                r#"tablet = { thickness_m = 2e-3, thickness_over_dense_height = 2.0 }
                   components = [ { material = "PH101", mass_fraction = 1.0 } ]"#,
                "formulation.tablet.thickness_over_dense_height",
            ),
            (
                r#"tablet = { thickness_m = 2, thickness_over_dense_height = 0.8 }
                   components = [ { material = "PH101", mass_fraction = 1.0 } ]"#,
                "formulation.tablet",
            ),
        ] {
            let e = config(formulation).unwrap_err().to_string();
            assert!(e.contains(field), "{formulation}: {e}");
        }
    }
}
