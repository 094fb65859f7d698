//! The first step of validation: every field of a [`Config`] on its own (finite, in range,
//! consistent with the fields it depends on), before anything is resolved.

use super::*;

impl Config {
    /// Checks the fields of every section but `[swelling]`, `[[materials]]` and
    /// `[formulation]` (those are checked as they are resolved).
    pub(super) fn check_fields(&self) -> Result<()> {
        run_name(&self.name)?;
        let c = &self.contact;
        positive("contact.k1_n_per_m", c.k1_n_per_m)?;
        positive("contact.kp_n_per_m", c.kp_n_per_m)?;
        if c.kp_n_per_m <= c.k1_n_per_m {
            return Err(Error::invalid(
                "contact.kp_n_per_m",
                c.kp_n_per_m,
                format!("must be greater than contact.k1_n_per_m = {}", c.k1_n_per_m),
            ));
        }
        non_negative("contact.kc_over_k1", c.kc_over_k1)?;
        in_range("contact.phi_f", c.phi_f, 0.0, 1.0)?;
        non_negative("contact.ks_over_k1", c.ks_over_k1)?;
        damping("contact", c.damping_ratio, c.g0_ns_per_m)?;
        in_range_open_top("contact.local_damping", c.local_damping, 0.0, 1.0)?;
        if let Some(a) = c.wall_friction_angle_rad {
            friction_angle("contact.wall_friction_angle_rad", a)?;
        }

        let d = &self.die;
        positive("die.radius_m", d.radius_m)?;
        positive("die.height_m", d.height_m)?;

        let s = &self.sizes;
        in_range_open("sizes.tail_min_over_d10", s.tail_min_over_d10, 0.0, 1.0)?;
        if !(s.tail_max_over_d90.is_finite() && s.tail_max_over_d90 > 1.0) {
            return Err(Error::invalid(
                "sizes.tail_max_over_d90",
                s.tail_max_over_d90,
                "must be a finite number greater than 1",
            ));
        }

        let p = &self.packing;
        in_range_open(
            "packing.insertion_solid_fraction",
            p.insertion_solid_fraction,
            0.0,
            0.4,
        )?;
        in_range_open(
            "packing.impact_overlap_fraction",
            p.impact_overlap_fraction,
            0.0,
            0.5,
        )?;
        in_range_open(
            "packing.weight_overlap_fraction",
            p.weight_overlap_fraction,
            0.0,
            0.1,
        )?;
        in_range_open_top(
            "packing.settle_local_damping",
            p.settle_local_damping,
            0.0,
            1.0,
        )?;
        in_range_open(
            "packing.settle_speed_fraction",
            p.settle_speed_fraction,
            0.0,
            1.0,
        )?;
        if p.max_settle_steps == 0 {
            return Err(Error::invalid(
                "packing.max_settle_steps",
                0,
                "must be at least 1",
            ));
        }
        if let Some(f) = &p.file {
            if !f.is_file() {
                return Err(Error::invalid(
                    "packing.file",
                    format!("{:?}", f.display().to_string()),
                    "must name a readable packing CSV (id,x,y,z,r,material)",
                ));
            }
        }

        let k = &self.compaction;
        positive("compaction.mean_speed_m_per_s", k.mean_speed_m_per_s)?;
        positive("compaction.target_pressure_mpa", k.target_pressure_mpa)?;
        non_negative("compaction.ejection_min_time_s", k.ejection_min_time_s)?;
        if !(k.ejection_max_time_s.is_finite() && k.ejection_max_time_s >= k.ejection_min_time_s) {
            return Err(Error::invalid(
                "compaction.ejection_max_time_s",
                k.ejection_max_time_s,
                format!(
                    "must be at least compaction.ejection_min_time_s = {}",
                    k.ejection_min_time_s
                ),
            ));
        }
        positive("compaction.settled_speed_m_per_s", k.settled_speed_m_per_s)?;
        in_range_open(
            "compaction.stroke_end_over_dense_height",
            k.stroke_end_over_dense_height,
            0.0,
            1.0,
        )?;

        let n = &self.numerics;
        positive("numerics.dt_s", n.dt_s)?;
        positive("numerics.mass_scaling", n.mass_scaling)?;
        positive("numerics.time_scaling", n.time_scaling)?;
        if !(n.output_interval_s.is_finite() && n.output_interval_s >= n.dt_s) {
            return Err(Error::invalid(
                "numerics.output_interval_s",
                n.output_interval_s,
                format!("must be at least numerics.dt_s = {}", n.dt_s),
            ));
        }
        in_range_open("numerics.skin_over_dmin", n.skin_over_dmin, 0.0, 2.0)?;
        positive("numerics.porosity_voxel_m", n.porosity_voxel_m)?;
        let voxels_across = 2.0 * d.radius_m / n.porosity_voxel_m;
        if voxels_across > MAX_POROSITY_VOXELS_PER_AXIS {
            return Err(Error::invalid(
                "numerics.porosity_voxel_m",
                n.porosity_voxel_m,
                format!(
                    "gives {voxels_across:.3e} voxels across the die (die.radius_m = {}): at most \
                     {MAX_POROSITY_VOXELS_PER_AXIS}, so use a voxel of at least {:e} m",
                    d.radius_m,
                    2.0 * d.radius_m / MAX_POROSITY_VOXELS_PER_AXIS
                ),
            ));
        }
        non_negative("numerics.gravity_m_per_s2", n.gravity_m_per_s2)?;
        self.analysis.check()?;
        if let Some(t) = self
            .output
            .vtu_times_s
            .iter()
            .find(|t| !(t.is_finite() && **t >= 0.0))
        {
            return Err(Error::invalid(
                "output.vtu_times_s",
                t,
                "times must be finite and ≥ 0 s",
            ));
        }
        non_negative(
            "output.checkpoint_interval_s",
            self.output.checkpoint_interval_s,
        )?;
        Ok(())
    }
}

/// Longest run name, in characters (it names the default output directory, `runs/NAME`).
pub const MAX_NAME_CHARS: usize = 100;

/// A run name is a name, not a path: 1 to [`MAX_NAME_CHARS`] characters, no path separator,
/// no control character, not `.` or `..` and not starting with `.` (a hidden directory).
fn run_name(name: &str) -> Result<()> {
    let n = name.chars().count();
    let bad = name
        .chars()
        .find(|&c| c == '/' || c == '\\' || c.is_control());
    let problem = if n == 0 {
        Some("must not be empty".to_string())
    } else if n > MAX_NAME_CHARS {
        Some(format!(
            "{n} characters; at most {MAX_NAME_CHARS} are allowed"
        ))
    } else if let Some(c) = bad {
        Some(format!(
            "contains {c:?}; a name has no path separators or control characters"
        ))
    } else if name.starts_with('.') {
        Some("must not start with '.' (no hidden directories, no '..')".to_string())
    } else {
        None
    };
    match problem {
        None => Ok(()),
        Some(allowed) => {
            let shown: String = name.chars().take(40).collect();
            let shown = if n > 40 { format!("{shown}…") } else { shown };
            Err(Error::invalid("name", format!("{shown:?}"), allowed))
        }
    }
}

/// The damping of one `[contact]` table (`table` names it): a damping ratio or a G0, each
/// finite and ≥ 0, never both (one would silently win).
pub(super) fn damping(table: &str, zeta: Option<f64>, g0: Option<f64>) -> Result<()> {
    if let Some(z) = zeta {
        non_negative(&format!("{table}.damping_ratio"), z)?;
    }
    if let Some(g) = g0 {
        non_negative(&format!("{table}.g0_ns_per_m"), g)?;
        if let Some(z) = zeta {
            return Err(Error::invalid(
                format!("{table}.g0_ns_per_m"),
                g,
                format!(
                    "is given with {table}.damping_ratio = {z}: G0 is either given or \
                     derived from the damping ratio, so give one of the two"
                ),
            ));
        }
    }
    Ok(())
}

pub(super) fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            v,
            "must be a finite number greater than 0",
        ))
    }
}

pub(super) fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "must be a finite number ≥ 0"))
    }
}

pub(super) fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in [{lo}, {hi}]")))
    }
}

pub(super) fn in_range_open(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in ({lo}, {hi})")))
    }
}

pub(super) fn in_range_open_top(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in [{lo}, {hi})")))
    }
}

pub(super) fn friction_angle(field: &str, v: f64) -> Result<()> {
    in_range_open_top(field, v, 0.0, std::f64::consts::FRAC_PI_2)
}
