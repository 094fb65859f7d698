//! Run configuration: TOML types (unknown keys rejected), defaults from SPEC §2–7, and
//! validation into a resolved [`Setup`] whose errors name the field, the value and what is
//! allowed.

pub mod presets;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::physics::contact::WallLaw;
use crate::physics::geometry::ContactPoint;
use crate::physics::params::{ContactRatios, MaterialContact, PairTable};
use crate::physics::timestep::{
    check_time_step, critical_time_step, mass_scaling_for, StepCheck, DT_REFUSE_FRACTION,
    DT_WARN_FRACTION,
};
use crate::protocol::sizes::{SizeDistributionKind, SizeModel};

/// The quick-start configuration embedded in the binary (`tabletdem run` with no config).
pub const QUICKSTART_TOML: &str = include_str!("../../configs/quickstart.toml");

/// A whole run description, as read from TOML.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Run name, used for default output directories.
    #[serde(default = "default_name")]
    pub name: String,
    /// User-defined materials (presets PH101 and CCS need no entry).
    #[serde(default)]
    pub materials: Vec<MaterialSpec>,
    pub formulation: FormulationSpec,
    #[serde(default)]
    pub die: DieSpec,
    #[serde(default)]
    pub contact: ContactSpec,
    #[serde(default)]
    pub sizes: SizeSpec,
    #[serde(default)]
    pub packing: PackingSpec,
    pub compaction: CompactionSpec,
    #[serde(default)]
    pub numerics: NumericsSpec,
    #[serde(default)]
    pub swelling: SwellingSpec,
    /// Pore-structure analysis of the disintegrating tablet (SPEC §10).
    #[serde(default)]
    pub analysis: crate::analysis::study::AnalysisSpec,
    /// Optional outputs of a run.
    #[serde(default)]
    pub output: OutputSpec,
}

/// The `[output]` settings: ParaView particle snapshots and checkpoints.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSpec {
    /// Write `vtu/`: `.vtu` particle frames with `.pvd` time series, for the compaction
    /// (loose packing, peak, after unloading, after ejection) and the disintegration.
    pub vtu: bool,
    /// Process times (s) of the disintegration frames (each the first output at or after
    /// it); the last output is always one.
    pub vtu_times_s: Vec<f64>,
    /// Write a checkpoint at the first output after this much wall-clock time since the
    /// last one (s); 0 = never by time. SIGINT/SIGTERM always write one.
    pub checkpoint_interval_s: f64,
    /// Also write one every this many outputs of the running stage; 0 = never by count.
    pub checkpoint_every_outputs: u64,
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec {
            vtu: true,
            vtu_times_s: vec![0.0, 1.0, 3.0, 5.0, 10.0, 20.0],
            checkpoint_interval_s: 600.0,
            checkpoint_every_outputs: 0,
        }
    }
}

fn default_name() -> String {
    "tablet".into()
}

/// A material: a preset (`preset = "PH101"`) with optional overrides, or every field given.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d10_um: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d50_um: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d90_um: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density_kg_per_m3: Option<f64>,
    /// Maximum absorption ratio Qmax (g/g).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_max: Option<f64>,
    /// Water diffusion coefficient D (µm²/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diffusion_um2_per_s: Option<f64>,
    /// Contact friction angle (rad), the article's angle of repose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_angle_rad: Option<f64>,
    /// Per-material overrides of the `[contact]` parameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactOverride>,
}

/// Per-material contact overrides; unset fields take the `[contact]` value.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct ContactOverride {
    pub k1_n_per_m: Option<f64>,
    pub kp_n_per_m: Option<f64>,
    pub kc_over_k1: Option<f64>,
    pub phi_f: Option<f64>,
    pub ks_over_k1: Option<f64>,
    pub damping_ratio: Option<f64>,
    pub g0_ns_per_m: Option<f64>,
}

/// The blend: number counts per component, or mass fractions with a total count.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FormulationSpec {
    /// Total number of spheres when the components give mass fractions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_particles: Option<u64>,
    /// Instead of `total_particles` (with mass fractions): the spheres that make a tablet of
    /// this thickness in the die ([`tablet_particles`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tablet: Option<TabletSpec>,
    pub components: Vec<ComponentSpec>,
}

/// A compacted tablet that sets the sphere count: its thickness H, and η = H/H_s, its
/// thickness over the height of its spheres' volume spread over the die (H_s, overlaps
/// counted twice), as a run of the same formulation at the same pressure measures it
/// (`summary.json`: `compaction.tablet_height_m / compaction.dense_height_m`). Luding
/// contacts overlap, so η is not 1/(1 − porosity): 0.60–0.94 for the article's tablets.
#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TabletSpec {
    pub thickness_m: f64,
    pub thickness_over_dense_height: f64,
}

/// One component of the blend.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentSpec {
    pub material: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_fraction: Option<f64>,
}

/// Die geometry (SPEC §2: the scaled DEM die, radius 1 mm, height 3 mm).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DieSpec {
    pub radius_m: f64,
    pub height_m: f64,
}

impl Default for DieSpec {
    fn default() -> Self {
        DieSpec {
            radius_m: 1e-3,
            height_m: 3e-3,
        }
    }
}

/// Contact parameters shared by all materials (SPEC §2, §4 and Table 5).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactSpec {
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    pub kc_over_k1: f64,
    pub phi_f: f64,
    pub ks_over_k1: f64,
    /// Normal damping ratio on the median pair of each material, giving G0.
    pub damping_ratio: f64,
    /// Explicit G0 (N·s/m), overriding `damping_ratio`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub g0_ns_per_m: Option<f64>,
    /// Cundall local damping coefficient.
    pub local_damping: f64,
    pub wall_law: WallLaw,
    pub contact_point: ContactPoint,
    /// Friction angle of the walls (rad); default: the particle's own.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_friction_angle_rad: Option<f64>,
}

impl Default for ContactSpec {
    fn default() -> Self {
        ContactSpec {
            k1_n_per_m: 10_000.0,
            kp_n_per_m: 140_000.0,
            kc_over_k1: 0.1,
            phi_f: 0.999,
            ks_over_k1: 0.2,
            damping_ratio: 0.05,
            g0_ns_per_m: None,
            local_damping: 0.2,
            wall_law: WallLaw::Elastic,
            contact_point: ContactPoint::Radical,
            wall_friction_angle_rad: None,
        }
    }
}

/// Particle-size options (SPEC §3).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SizeSpec {
    pub distribution: SizeDistributionKind,
    /// Lower bound of the tails / lognormal truncation, as a fraction of D10.
    pub tail_min_over_d10: f64,
    /// Upper bound of the tails / lognormal truncation, as a multiple of D90.
    pub tail_max_over_d90: f64,
}

impl Default for SizeSpec {
    fn default() -> Self {
        SizeSpec {
            distribution: SizeDistributionKind::TruncatedTable,
            tail_min_over_d10: 0.5,
            tail_max_over_d90: 1.5,
        }
    }
}

/// Loose packing (SPEC §6; method in docs/packing.md).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PackingSpec {
    /// Import this packing CSV instead of generating one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Solid fraction of the random sequential insertion before settling.
    pub insertion_solid_fraction: f64,
    /// Largest impact overlap while settling, as a fraction of the smallest radius
    /// (sets the terminal fall speed).
    pub impact_overlap_fraction: f64,
    /// Static overlap at the bottom of the column under the raised settling gravity, as a
    /// fraction of the smallest radius (sets that gravity).
    pub weight_overlap_fraction: f64,
    /// Local damping while settling.
    pub settle_local_damping: f64,
    /// Settling stops when the rms speed falls below this fraction of the terminal speed.
    pub settle_speed_fraction: f64,
    /// Give up (error) after this many settling steps.
    pub max_settle_steps: u64,
}

impl Default for PackingSpec {
    fn default() -> Self {
        PackingSpec {
            file: None,
            insertion_solid_fraction: 0.35,
            impact_overlap_fraction: 0.1,
            weight_overlap_fraction: 0.005,
            settle_local_damping: 0.5,
            settle_speed_fraction: 0.01,
            max_settle_steps: 200_000,
        }
    }
}

/// Punch speed profile (SPEC §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SpeedProfile {
    #[default]
    Sinusoidal,
    Constant,
}

/// Compaction protocol (SPEC §7).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CompactionSpec {
    #[serde(default)]
    pub profile: SpeedProfile,
    #[serde(default = "default_speed")]
    pub mean_speed_m_per_s: f64,
    /// Upper-punch pressure at which the punch turns (MPa).
    pub target_pressure_mpa: f64,
    /// Shortest relaxation after the die is removed (s).
    #[serde(default = "default_eject_min")]
    pub ejection_min_time_s: f64,
    /// Longest relaxation after the die is removed (s).
    #[serde(default = "default_eject_max")]
    pub ejection_max_time_s: f64,
    /// Ejection ends once the 99th-percentile particle speed is below this (m/s).
    #[serde(default = "default_settle_speed")]
    pub settled_speed_m_per_s: f64,
    /// End of the planned punch stroke, as a fraction of the height of the sphere volume
    /// spread over the die cross-section (the sinusoid is planned over this stroke).
    #[serde(default = "default_stroke_end")]
    pub stroke_end_over_dense_height: f64,
}

fn default_stroke_end() -> f64 {
    0.3
}

fn default_speed() -> f64 {
    0.026
}
fn default_eject_min() -> f64 {
    1e-4
}
fn default_eject_max() -> f64 {
    2e-3
}
fn default_settle_speed() -> f64 {
    1e-3
}

/// Numerical settings (SPEC §5).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct NumericsSpec {
    pub dt_s: f64,
    /// Mass scaling s: masses and inertias × s (SPEC §5).
    pub mass_scaling: f64,
    /// Time scaling S of the swelling clock (SPEC §5), recorded in outputs.
    pub time_scaling: f64,
    pub output_interval_s: f64,
    pub seed: u64,
    /// Verlet skin as a fraction of the smallest diameter.
    pub skin_over_dmin: f64,
    /// Voxel size of the porosity series (m).
    pub porosity_voxel_m: f64,
    pub gravity_m_per_s2: f64,
}

impl Default for NumericsSpec {
    fn default() -> Self {
        NumericsSpec {
            dt_s: 1e-8,
            mass_scaling: 1.0,
            time_scaling: 1.0,
            output_interval_s: 1e-5,
            seed: 1,
            skin_over_dmin: 0.25,
            porosity_voxel_m: 2e-6,
            gravity_m_per_s2: 9.81,
        }
    }
}

/// The liquid front: a Table 6 preset or the power law's coefficients.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct FrontSpec {
    /// A Table 6 formulation name (`ph101_eps10`, …, `ph101_ccs8`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// y = a·t^b: a in mm/s^b.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<f64>,
}

/// Disintegration after ejection (SPEC §9). Times are process times (the swelling clock,
/// unscaled); the simulation runs them `numerics.time_scaling` times faster.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SwellingSpec {
    /// Whether `tabletdem run` goes on from the ejected tablet to disintegration.
    pub enabled: bool,
    /// Front law; unset: the Table 6 front of the run's `name`, if it is one.
    pub front: FrontSpec,
    /// Simulated time step of the swelling stage (s); unset: `numerics.dt_s`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_s: Option<f64>,
    /// Mass scaling of the swelling stage; unset: `numerics.mass_scaling`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_scaling: Option<f64>,
    /// Update interval Δtu of the swelling model (process s; the article: 0.1 s).
    pub update_interval_s: f64,
    /// Output interval (process s), a multiple of the update interval.
    pub output_interval_s: f64,
    /// Stop at this process time (s) at the latest.
    pub end_time_s: f64,
    pub water_density_kg_per_m3: f64,
    /// Break-up: the first output at which the largest contact cluster holds less than this
    /// fraction of the tablet's mass.
    pub breakup_cluster_fraction: f64,
    /// How the mechanics follow the swelling between two updates (SPEC §9.1).
    pub coupling: CouplingKind,
    /// Equilibrium coupling: the tablet has relaxed once Σ|net force| / Σ|contact force|
    /// is at or below this.
    pub relax_unbalanced_force: f64,
    /// Equilibrium coupling: background drag on every particle's velocity while the tablet
    /// relaxes (1/s; zero at rest, so equilibria are unchanged): without it the top of a
    /// free tablet, kicked by an update, coasts away at constant speed under no force.
    /// Unset: [`DEFAULT_RELAX_DRAG_TIMES_TC`] / tc of the swelling stage, so that the
    /// drag keeps its effect on the dynamics whatever the mass scaling.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relax_drag_rate_per_s: Option<f64>,
    /// Equilibrium coupling: steps between two checks of the force balance.
    pub relax_check_steps: u64,
    /// Equilibrium coupling: at most this many steps after one update (the article's 10⁵
    /// steps of one update); every update that reaches it is counted in the outputs.
    pub relax_max_steps: u64,
}

/// The coupling of the swelling clock and the mechanics (SPEC §9.1).
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CouplingKind {
    /// After each update the tablet is stepped until it is at mechanical equilibrium (the
    /// quasi-static limit: water uptake is ~10⁶ times slower than the tablet's response).
    Equilibrium,
    /// Each update interval is a fixed simulated time, Δtu / `numerics.time_scaling`.
    TimeScaled,
}

impl Default for SwellingSpec {
    fn default() -> Self {
        SwellingSpec {
            enabled: true,
            front: FrontSpec::default(),
            dt_s: None,
            mass_scaling: None,
            update_interval_s: 0.1,
            output_interval_s: 0.1,
            end_time_s: 60.0,
            water_density_kg_per_m3: 1000.0,
            breakup_cluster_fraction: 0.5,
            coupling: CouplingKind::Equilibrium,
            relax_unbalanced_force: DEFAULT_RELAX_UNBALANCED_FORCE,
            relax_drag_rate_per_s: None,
            relax_check_steps: DEFAULT_RELAX_CHECK_STEPS,
            relax_max_steps: DEFAULT_RELAX_MAX_STEPS,
        }
    }
}

/// The equilibrium coupling's default threshold on Σ|net force| / Σ|contact force|, from
/// the convergence study of docs/validation.md ("Disintegration scalings").
pub const DEFAULT_RELAX_UNBALANCED_FORCE: f64 = 1e-5;
/// The convergence study's step between settings: the next finer threshold is the
/// default's divided by this.
pub const RELAX_STUDY_REFINEMENT: f64 = 3.0;
/// The equilibrium coupling's default drag rate times the swelling stage's critical step
/// tc (dimensionless), from the same study: 5,000 1/s for the quick-start's tc = 7.25 µs.
pub const DEFAULT_RELAX_DRAG_TIMES_TC: f64 = 0.036;
/// Steps between two checks of the force balance.
pub const DEFAULT_RELAX_CHECK_STEPS: u64 = 100;
/// The article's steps between two updates (10⁵ steps of 1e-6 s): equilibrium never costs
/// more than the article's own protocol.
pub const DEFAULT_RELAX_MAX_STEPS: u64 = 100_000;

/// The resolved coupling of the swelling stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Coupling {
    /// Step after each update until the force balance holds (see [`Relaxation`]).
    Equilibrium(Relaxation),
    /// A fixed number of steps per update.
    TimeScaled { steps_per_update: u64 },
}

/// When a tablet counts as relaxed after an update (the equilibrium coupling).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Relaxation {
    /// Relaxed once Σ|net force| / Σ|contact force| ≤ this.
    pub unbalanced_force: f64,
    /// Drag on every particle's velocity during the disintegration (1/s).
    pub drag_rate_per_s: f64,
    pub check_steps: u64,
    pub max_steps: u64,
}

impl Coupling {
    /// `"equilibrium"` or `"time_scaled"`, as in the config.
    pub fn name(&self) -> &'static str {
        match self {
            Coupling::Equilibrium(_) => "equilibrium",
            Coupling::TimeScaled { .. } => "time_scaled",
        }
    }

    /// The most steps one update may take.
    pub fn max_steps_per_update(&self) -> u64 {
        match self {
            Coupling::Equilibrium(r) => r.max_steps,
            Coupling::TimeScaled { steps_per_update } => *steps_per_update,
        }
    }
}

/// The swelling stage's settings, resolved.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SwellingSetup {
    pub front: crate::physics::front::PowerLawFront,
    pub dt_s: f64,
    pub mass_scaling: f64,
    pub time_scaling: f64,
    /// How the mechanics follow each update.
    pub coupling: Coupling,
    /// Updates per output.
    pub updates_per_output: u64,
    pub update_interval_s: f64,
    pub end_time_s: f64,
    pub water_density_kg_per_m3: f64,
    pub breakup_cluster_fraction: f64,
    /// Critical step of the swelling stage (dry masses × its mass scaling).
    pub tc_s: f64,
}

/// A material with every property resolved, in SI units.
#[derive(Debug, Clone, Serialize)]
pub struct Material {
    pub name: String,
    pub d10_m: f64,
    pub d50_m: f64,
    pub d90_m: f64,
    pub density_kg_per_m3: f64,
    pub q_max: f64,
    pub diffusion_m2_per_s: f64,
    pub contact: MaterialContact,
    #[serde(skip)]
    pub size: SizeModel,
}

impl Material {
    /// Mass of a sphere of diameter `d_m` of this material (kg).
    pub fn sphere_mass(&self, d_m: f64) -> f64 {
        sphere_mass(self.density_kg_per_m3, d_m)
    }
}

/// Mass of a sphere of diameter `d_m` and density `density_kg_per_m3` (kg).
fn sphere_mass(density_kg_per_m3: f64, d_m: f64) -> f64 {
    density_kg_per_m3 * std::f64::consts::PI / 6.0 * d_m.powi(3)
}

/// A validated configuration, ready to run.
#[derive(Debug, Clone)]
pub struct Setup {
    pub config: Config,
    /// Materials in formulation order (material index = component index).
    pub materials: Vec<Material>,
    /// Number of spheres of each material.
    pub counts: Vec<u64>,
    pub pairs: PairTable,
    /// Critical time step for the smallest sphere that can be drawn (s).
    pub tc_s: f64,
    pub dt_check: StepCheck,
    /// The swelling stage, or why there is none: `[swelling]` disabled, or no front given
    /// for a run whose name is not a Table 6 formulation (an error only for the commands
    /// that swell).
    pub swelling: std::result::Result<SwellingSetup, String>,
}

impl Setup {
    /// The swelling stage, or the error that says why it cannot run.
    pub fn swelling(&self) -> Result<&SwellingSetup> {
        self.swelling
            .as_ref()
            .map_err(|why| Error::invalid("swelling", "not runnable", why.clone()))
    }
}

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
                    (format!(":{line}:{col}"), key_context(before))
                })
                .unwrap_or_default();
            Error::Parse {
                path: origin.to_string(),
                location,
                message: format!("{context}{}", e.message().replace('\n', " ").trim()),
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

    /// Checks every value and resolves materials, counts and pair parameters.
    pub fn validate(&self) -> Result<Setup> {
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
        non_negative("contact.damping_ratio", c.damping_ratio)?;
        if let Some(g) = c.g0_ns_per_m {
            non_negative("contact.g0_ns_per_m", g)?;
        }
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

        let (materials, counts) = self.resolve_formulation()?;
        let d_min = materials
            .iter()
            .map(|m| m.size.d_min_m())
            .fold(f64::INFINITY, f64::min);
        let d_max = materials
            .iter()
            .map(|m| m.size.d_max_m())
            .fold(0.0, f64::max);
        if !(d_min > 0.0 && d_max / d_min <= MAX_SIZE_RATIO) {
            return Err(Error::invalid(
                "materials (sizes)",
                format!("{d_min:e} to {d_max:e} m"),
                format!(
                    "the largest sphere that can be drawn may be at most {MAX_SIZE_RATIO} times \
                     the smallest (D10·sizes.tail_min_over_d10 to D90·sizes.tail_max_over_d90 \
                     over all materials)"
                ),
            ));
        }
        for m in &materials {
            let r_max = 0.5 * m.size.d_max_m();
            if r_max > d.radius_m {
                return Err(Error::invalid(
                    "die.radius_m",
                    d.radius_m,
                    format!(
                        "must be at least the largest sphere's radius, {r_max:e} m (material {:?})",
                        m.name
                    ),
                ));
            }
        }
        let contacts: Vec<MaterialContact> = materials.iter().map(|m| m.contact).collect();
        let pairs = PairTable::new(&contacts, c.wall_friction_angle_rad);
        let m_min = materials
            .iter()
            .map(|m| m.sphere_mass(m.size.d_min_m()))
            .fold(f64::INFINITY, f64::min)
            * n.mass_scaling;
        let tc = critical_time_step(m_min, pairs.max_stiffness());
        if !(tc.is_finite() && tc > 0.0) {
            return Err(Error::invalid(
                "materials",
                format!("tc = {tc:e} s"),
                "the smallest sphere's mass and the stiffest contact must give a finite critical \
                 time step greater than 0",
            ));
        }
        let dt_check = check_time_step(n.dt_s, tc);
        if let StepCheck::Refuse { fraction } = dt_check {
            return Err(Error::invalid(
                "numerics.dt_s",
                n.dt_s,
                format!(
                    "is {fraction:.2}·tc, above the stable {DT_REFUSE_FRACTION}·tc \
                     (tc = π·sqrt(m_min/k_max) = {tc:.3e} s): use dt_s ≤ {:.3e} \
                     or numerics.mass_scaling ≥ {:.3e}",
                    DT_WARN_FRACTION * tc,
                    n.mass_scaling * mass_scaling_for(n.dt_s, tc, DT_WARN_FRACTION)
                ),
            ));
        }
        let m_dry_min = m_min / n.mass_scaling;
        let swelling = self.validate_swelling(m_dry_min, pairs.max_stiffness())?;
        Ok(Setup {
            config: self.clone(),
            materials,
            counts,
            pairs,
            tc_s: tc,
            dt_check,
            swelling,
        })
    }

    fn validate_swelling(
        &self,
        m_dry_min: f64,
        k_max: f64,
    ) -> Result<std::result::Result<SwellingSetup, String>> {
        let sw = &self.swelling;
        if !sw.enabled {
            return Ok(Err("swelling.enabled = false in the configuration".into()));
        }
        use crate::physics::front::{table6, PowerLawFront, TABLE6};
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
                return Err(Error::invalid(
                    "swelling.front",
                    format!("{:?}", sw.front),
                    "give either preset, or both a_mm and b",
                ))
            }
        };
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
                Coupling::Equilibrium(Relaxation {
                    unbalanced_force: sw.relax_unbalanced_force,
                    drag_rate_per_s: drag,
                    check_steps: sw.relax_check_steps,
                    max_steps: sw.relax_max_steps,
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
        let ratio = sw.output_interval_s / sw.update_interval_s;
        let updates_per_output = ratio.round() as u64;
        if updates_per_output < 1 || (ratio - updates_per_output as f64).abs() > 1e-6 * ratio {
            return Err(Error::invalid(
                "swelling.output_interval_s",
                sw.output_interval_s,
                format!(
                    "must be a whole multiple of swelling.update_interval_s = {}",
                    sw.update_interval_s
                ),
            ));
        }
        Ok(Ok(SwellingSetup {
            front,
            dt_s: dt,
            mass_scaling,
            time_scaling: n.time_scaling,
            coupling,
            updates_per_output,
            // The interval the steps make (the configured one unless it is not a whole
            // number of steps).
            update_interval_s: match coupling {
                Coupling::TimeScaled { steps_per_update } => {
                    let made = steps_per_update as f64 * dt * n.time_scaling;
                    if (made - sw.update_interval_s).abs() <= 1e-9 * sw.update_interval_s {
                        sw.update_interval_s
                    } else {
                        made
                    }
                }
                Coupling::Equilibrium(_) => sw.update_interval_s,
            },
            end_time_s: sw.end_time_s,
            water_density_kg_per_m3: sw.water_density_kg_per_m3,
            breakup_cluster_fraction: sw.breakup_cluster_fraction,
            tc_s: tc,
        }))
    }

    fn material_spec(&self, name: &str, field: &str) -> Result<MaterialSpec> {
        let defined: Vec<&MaterialSpec> =
            self.materials.iter().filter(|m| m.name == name).collect();
        if defined.len() > 1 {
            return Err(Error::invalid(
                "materials.name",
                format!("{name:?}"),
                "each material name may be defined once",
            ));
        }
        let spec = match defined.first() {
            Some(m) => (*m).clone(),
            None => match presets::preset(name) {
                Some(p) => p.to_spec(),
                None => {
                    return Err(Error::invalid(
                        field,
                        format!("{name:?}"),
                        format!(
                            "must be a preset ({}) or a material defined in [[materials]]",
                            presets::PRESETS.map(|p| p.name).join(", ")
                        ),
                    ))
                }
            },
        };
        // Fill unset fields from the named preset.
        let Some(pname) = &spec.preset else {
            return Ok(spec);
        };
        let base = presets::preset(pname).ok_or_else(|| {
            Error::invalid(
                format!("materials[{name}].preset"),
                format!("{pname:?}"),
                format!(
                    "must be one of {}",
                    presets::PRESETS.map(|p| p.name).join(", ")
                ),
            )
        })?;
        let b = base.to_spec();
        Ok(MaterialSpec {
            name: spec.name.clone(),
            preset: spec.preset.clone(),
            d10_um: spec.d10_um.or(b.d10_um),
            d50_um: spec.d50_um.or(b.d50_um),
            d90_um: spec.d90_um.or(b.d90_um),
            density_kg_per_m3: spec.density_kg_per_m3.or(b.density_kg_per_m3),
            q_max: spec.q_max.or(b.q_max),
            diffusion_um2_per_s: spec.diffusion_um2_per_s.or(b.diffusion_um2_per_s),
            friction_angle_rad: spec.friction_angle_rad.or(b.friction_angle_rad),
            contact: spec.contact.clone(),
        })
    }

    fn resolve_material(&self, spec: &MaterialSpec) -> Result<Material> {
        let f = |key: &str| format!("materials[{}].{key}", spec.name);
        let need = |key: &str, v: Option<f64>| {
            v.ok_or_else(|| Error::invalid(f(key), "missing", "required (or set a preset)"))
        };
        let d10 = need("d10_um", spec.d10_um)?;
        let d50 = need("d50_um", spec.d50_um)?;
        let d90 = need("d90_um", spec.d90_um)?;
        positive(&f("d10_um"), d10)?;
        positive(&f("d50_um"), d50)?;
        positive(&f("d90_um"), d90)?;
        if d10 >= d50 {
            return Err(Error::invalid(
                f("d10_um"),
                d10,
                format!("must be less than d50_um = {d50}"),
            ));
        }
        if d50 >= d90 {
            return Err(Error::invalid(
                f("d90_um"),
                d90,
                format!("must be greater than d50_um = {d50}"),
            ));
        }
        let density = need("density_kg_per_m3", spec.density_kg_per_m3)?;
        positive(&f("density_kg_per_m3"), density)?;
        let q_max = need("q_max", spec.q_max)?;
        if !(q_max.is_finite() && q_max >= 1.0) {
            return Err(Error::invalid(
                f("q_max"),
                q_max,
                "must be at least 1 (g/g)",
            ));
        }
        let diffusion = need("diffusion_um2_per_s", spec.diffusion_um2_per_s)?;
        non_negative(&f("diffusion_um2_per_s"), diffusion)?;
        let phi = need("friction_angle_rad", spec.friction_angle_rad)?;
        friction_angle(&f("friction_angle_rad"), phi)?;

        let c = &self.contact;
        let o = spec.contact.clone().unwrap_or_default();
        let k1 = o.k1_n_per_m.unwrap_or(c.k1_n_per_m);
        let kp = o.kp_n_per_m.unwrap_or(c.kp_n_per_m);
        positive(&f("contact.k1_n_per_m"), k1)?;
        positive(&f("contact.kp_n_per_m"), kp)?;
        if kp <= k1 {
            return Err(Error::invalid(
                f("contact.kp_n_per_m"),
                kp,
                format!("must be greater than k1 = {k1}"),
            ));
        }
        let kc_over = o.kc_over_k1.unwrap_or(c.kc_over_k1);
        non_negative(&f("contact.kc_over_k1"), kc_over)?;
        let phi_f = o.phi_f.unwrap_or(c.phi_f);
        in_range(&f("contact.phi_f"), phi_f, 0.0, 1.0)?;
        let ks_over = o.ks_over_k1.unwrap_or(c.ks_over_k1);
        non_negative(&f("contact.ks_over_k1"), ks_over)?;
        let zeta = o.damping_ratio.unwrap_or(c.damping_ratio);
        non_negative(&f("contact.damping_ratio"), zeta)?;
        let d_m = 1e-6;
        let size = SizeModel::new(
            self.sizes.distribution,
            d10 * d_m,
            d50 * d_m,
            d90 * d_m,
            d10 * d_m * self.sizes.tail_min_over_d10,
            d90 * d_m * self.sizes.tail_max_over_d90,
        );
        let g0_ns_per_m = o.g0_ns_per_m.or(c.g0_ns_per_m);
        if let Some(g) = g0_ns_per_m {
            non_negative(&f("contact.g0_ns_per_m"), g)?;
        }
        let ratios = ContactRatios {
            kc_over_k1: kc_over,
            phi_f,
            ks_over_k1: ks_over,
            g0_ns_per_m,
            damping_ratio: zeta,
            friction_angle_rad: phi,
        };
        // G0 from the damping ratio on the median pair (unless given).
        let m50 = sphere_mass(density, d50 * d_m);
        let material = Material {
            name: spec.name.clone(),
            d10_m: d10 * d_m,
            d50_m: d50 * d_m,
            d90_m: d90 * d_m,
            density_kg_per_m3: density,
            q_max,
            diffusion_m2_per_s: diffusion * 1e-12,
            contact: MaterialContact::derive(k1, kp, &ratios, m50),
            size,
        };
        Ok(material)
    }

    fn resolve_formulation(&self) -> Result<(Vec<Material>, Vec<u64>)> {
        let comps = &self.formulation.components;
        if comps.is_empty() {
            return Err(Error::invalid(
                "formulation.components",
                "[]",
                "must list at least one component",
            ));
        }
        let mut materials = Vec::new();
        for (i, comp) in comps.iter().enumerate() {
            let field = format!("formulation.components[{i}].material");
            if comps[..i].iter().any(|c| c.material == comp.material) {
                return Err(Error::invalid(
                    field,
                    format!("{:?}", comp.material),
                    "each material may appear in one component only",
                ));
            }
            let spec = self.material_spec(&comp.material, &field)?;
            materials.push(self.resolve_material(&spec)?);
        }
        let by_count = comps
            .iter()
            .all(|c| c.count.is_some() && c.mass_fraction.is_none());
        let by_mass = comps
            .iter()
            .all(|c| c.mass_fraction.is_some() && c.count.is_none());
        let counts = if by_count {
            let mut total = 0u64;
            for (i, c) in comps.iter().enumerate() {
                let field = format!("formulation.components[{i}].count");
                let count = c.count.unwrap_or(0);
                if count == 0 {
                    return Err(Error::invalid(field, 0, "must be at least 1"));
                }
                // Checked one at a time, so that the sum cannot overflow.
                total += count;
                if total > MAX_PARTICLES {
                    return Err(Error::invalid(
                        field,
                        count,
                        format!(
                            "the counts must total at most {MAX_PARTICLES} particles (the largest \
                             run; the components so far total {total})"
                        ),
                    ));
                }
            }
            if self.formulation.total_particles.is_some() {
                return Err(Error::invalid(
                    "formulation.total_particles",
                    self.formulation.total_particles.unwrap_or(0),
                    "only with mass fractions (the counts already give the total)",
                ));
            }
            if self.formulation.tablet.is_some() {
                return Err(Error::invalid(
                    "formulation.tablet",
                    "given",
                    "only with mass fractions (the counts already give the total)",
                ));
            }
            comps.iter().map(|c| c.count.unwrap_or(0)).collect()
        } else if by_mass {
            let total = match (self.formulation.total_particles, self.formulation.tablet) {
                (Some(n), None) => n,
                (None, Some(t)) => tablet_particles(t, self.die.radius_m, comps, &materials)?,
                (Some(n), Some(_)) => {
                    return Err(Error::invalid(
                        "formulation.total_particles",
                        n,
                        "give total_particles or tablet, not both",
                    ))
                }
                (None, None) => {
                    return Err(Error::invalid(
                        "formulation.total_particles",
                        "missing",
                        "required when components give mass_fraction (or formulation.tablet = \
                         { thickness_m, porosity })",
                    ))
                }
            };
            if !(1..=MAX_PARTICLES).contains(&total) {
                return Err(Error::invalid(
                    "formulation.total_particles",
                    total,
                    format!("must be 1..={MAX_PARTICLES} (the largest run)"),
                ));
            }
            mass_fraction_counts(comps, &materials, total)?
        } else {
            return Err(Error::invalid(
                "formulation.components",
                "mixed",
                "every component needs exactly one of count or mass_fraction, the same for all",
            ));
        };
        let total: u64 = counts.iter().sum();
        if !(1..=MAX_PARTICLES).contains(&total) {
            return Err(Error::invalid(
                "formulation",
                total,
                format!("total particle count must be 1..={MAX_PARTICLES}"),
            ));
        }
        Ok((materials, counts))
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
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| format!(" in {l}"))
        .unwrap_or_default();
    format!("field `{key}`{table}: ")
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

/// The sphere count of a tablet of thickness H and η = H/H_s ([`TabletSpec`]) in a die of
/// radius R, made of components with mass fractions w_i (density ρ_i, mean sphere volume
/// E[V_i]):
///
/// N = (πR²·H/η) · Σ w_i/(ρ_i·E[V_i]) / Σ w_i/ρ_i,
///
/// the spheres' volume πR²·H_s over the blend's mean sphere volume (with
/// N_i ∝ w_i/(ρ_i·E[V_i]), Σ N_i·E[V_i] is that volume). The fractions are checked by
/// [`mass_fraction_counts`].
pub fn tablet_particles(
    tablet: TabletSpec,
    die_radius_m: f64,
    comps: &[ComponentSpec],
    materials: &[Material],
) -> Result<u64> {
    positive("formulation.tablet.thickness_m", tablet.thickness_m)?;
    in_range_open(
        "formulation.tablet.thickness_over_dense_height",
        tablet.thickness_over_dense_height,
        0.0,
        2.0,
    )?;
    let (mut per_volume, mut volume) = (0.0, 0.0);
    for (c, m) in comps.iter().zip(materials) {
        let w = c.mass_fraction.unwrap_or(0.0);
        per_volume += w / (m.density_kg_per_m3 * m.size.mean_volume_m3());
        volume += w / m.density_kg_per_m3;
    }
    let spheres = std::f64::consts::PI * die_radius_m.powi(2) * tablet.thickness_m
        / tablet.thickness_over_dense_height;
    let n = (spheres * per_volume / volume).round();
    if !(n >= 1.0 && n <= MAX_PARTICLES as f64) {
        return Err(Error::invalid(
            "formulation.tablet",
            format!(
                "{{ thickness_m = {}, thickness_over_dense_height = {} }}",
                tablet.thickness_m, tablet.thickness_over_dense_height
            ),
            format!(
                "gives {n:.3e} spheres in the die of radius {die_radius_m} m: must be \
                 1..={MAX_PARTICLES}"
            ),
        ));
    }
    Ok(n as u64)
}

/// Number counts from mass fractions: N_i ∝ w_i/(ρ_i·E[V_i]), rounded so they sum to
/// `total`.
fn mass_fraction_counts(
    comps: &[ComponentSpec],
    materials: &[Material],
    total: u64,
) -> Result<Vec<u64>> {
    let mut sum = 0.0;
    for (i, c) in comps.iter().enumerate() {
        let w = c.mass_fraction.unwrap_or(0.0);
        in_range_open_top(
            &format!("formulation.components[{i}].mass_fraction"),
            w,
            0.0,
            1.0 + 1e-12,
        )?;
        if w == 0.0 {
            return Err(Error::invalid(
                format!("formulation.components[{i}].mass_fraction"),
                w,
                "must be greater than 0",
            ));
        }
        sum += w;
    }
    if (sum - 1.0).abs() > 1e-6 {
        return Err(Error::invalid(
            "formulation.components.mass_fraction",
            sum,
            "the fractions must sum to 1",
        ));
    }
    let weights: Vec<f64> = comps
        .iter()
        .zip(materials)
        .map(|(c, m)| {
            c.mass_fraction.unwrap_or(0.0) / (m.density_kg_per_m3 * m.size.mean_volume_m3())
        })
        .collect();
    let wsum: f64 = weights.iter().sum();
    let mut counts: Vec<u64> = weights
        .iter()
        .map(|w| (w / wsum * total as f64).round() as u64)
        .collect();
    // Give the rounding remainder to the largest component.
    let assigned: u64 = counts.iter().sum();
    let big = (0..counts.len()).max_by_key(|&i| counts[i]).unwrap_or(0);
    counts[big] = (counts[big] + total).saturating_sub(assigned);
    Ok(counts)
}

fn positive(field: &str, v: f64) -> Result<()> {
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

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "must be a finite number ≥ 0"))
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in [{lo}, {hi}]")))
    }
}

fn in_range_open(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in ({lo}, {hi})")))
    }
}

fn in_range_open_top(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, format!("must be in [{lo}, {hi})")))
    }
}

fn friction_angle(field: &str, v: f64) -> Result<()> {
    in_range_open_top(field, v, 0.0, std::f64::consts::FRAC_PI_2)
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn median_pair_damping_ratio_gives_g0() {
        let s = Config::quickstart().validate().unwrap();
        let m = &s.materials[0];
        let m50 = m.sphere_mass(m.d50_m);
        let zeta = s.config.contact.damping_ratio;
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
