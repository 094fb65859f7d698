//! The configuration's types: what a TOML file holds (`Config` and its sections, with
//! their defaults) and what it resolves to (`Setup`, `Material`, `SwellingSetup`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::sizes::{SizeDistributionKind, SizeModel};
use crate::error::{Error, Result};
use crate::physics::contact::WallLaw;
use crate::physics::geometry::ContactPoint;
use crate::physics::params::{MaterialContact, PairTable};
use crate::physics::timestep::StepCheck;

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
    /// Water's contact angle on the material (degrees, below 90: a wetting liquid), used by
    /// the network front (`swelling.front = { model = "network" }`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_angle_deg: Option<f64>,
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
    /// this thickness in the die ([`tablet_particles`](super::tablet_particles)).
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
    /// Normal damping ratio on the median pair of each material, giving G0; unset:
    /// [`DEFAULT_DAMPING_RATIO`]. Give it or `g0_ns_per_m`, not both.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping_ratio: Option<f64>,
    /// Explicit G0 (N·s/m), instead of `damping_ratio`.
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
            damping_ratio: None,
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

/// The liquid front: a Table 6 preset or the power law's coefficients, or the network
/// front (`model = "network"`: the capillary imbibition of the tablet's pore network,
/// docs/pores.md), with the liquid's properties.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct FrontSpec {
    /// `"power_law"` (the default: Table 6's y = a·t^b) or `"network"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// A Table 6 formulation name (`ph101_eps10`, …, `ph101_ccs8`). With the network model,
    /// the measured front the predicted one is compared with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// y = a·t^b: a in mm/s^b.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<f64>,
    /// The network model's liquid: surface tension (N/m); unset: water at 20 °C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_tension_n_per_m: Option<f64>,
    /// The network model's liquid: dynamic viscosity (Pa·s); unset: water at 20 °C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscosity_pa_s: Option<f64>,
    /// The network model's event window (process s): bodies that fill within it of the
    /// next one fill together (`physics::imbibition`); unset: the update interval / 100.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event_window_s: Option<f64>,
    /// The network model's event fraction: a pass of the imbibition also lasts until this
    /// fraction of the advancing menisci have filled (`physics::imbibition`); unset:
    /// [`DEFAULT_EVENT_FRACTION`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event_fraction: Option<f64>,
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
    /// Update interval Δtu of the swelling model (process s; the article: 0.1 s). Default
    /// [`DEFAULT_UPDATE_INTERVAL_S`], from the convergence study (docs/validation.md).
    pub update_interval_s: f64,
    /// Output interval (process s), a multiple of the update interval.
    pub output_interval_s: f64,
    /// Stop at this process time (s) at the latest.
    pub end_time_s: f64,
    /// Stop once the swelling has reached its maximum (see [`MaximumStop`]): the front has
    /// crossed the tablet and the largest ΔH/H0 of the last this many seconds of process
    /// time is at most (1 + `stop_at_maximum_growth`) × the largest before them. Unset: off
    /// (the run ends at `end_time_s`, or once every wetted particle is swollen).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_at_maximum_window_s: Option<f64>,
    /// How much (relative) the window may still raise the largest swelling and count as
    /// past the maximum; used with `stop_at_maximum_window_s`.
    pub stop_at_maximum_growth: f64,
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
    /// Equilibrium coupling: also require that no particle moves faster than this (m/s)
    /// before a relaxation counts as ended (a tablet at rest, not in a slow creep that the
    /// force ratio alone lets through). Unset: [`DEFAULT_RELAX_REST_DISTANCE_PER_TC_M`] / tc
    /// of the swelling stage (20 µm/s for the quick-start's), so that the bound keeps its
    /// meaning whatever the mass scaling; `inf` switches it off (the force ratio alone).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relax_max_speed_m_per_s: Option<f64>,
    /// What becomes of spheres that leave the tablet (docs/disintegration.md).
    pub eroded: ErodedKind,
}

/// What becomes of eroded spheres during disintegration.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ErodedKind {
    /// They stay in the simulation, reported (they may touch the tablet again and rejoin).
    Kept,
    /// Once one lies more than [`CARRY_OFF_GAP_DIAMETERS`] largest diameters outside the
    /// tablet's cylinder it is removed and counted, as the article's flow cell carries
    /// eroded particles off.
    CarriedOff,
}

impl ErodedKind {
    /// The config's name of the choice.
    pub fn name(self) -> &'static str {
        match self {
            ErodedKind::Kept => "kept",
            ErodedKind::CarriedOff => "carried_off",
        }
    }
}

/// How far outside the tablet's cylinder an eroded sphere's centre must be, in largest
/// sphere diameters, before `swelling.eroded = "carried_off"` removes it. An eroded sphere
/// touches no sphere of the largest cluster already; one diameter more means it is on its
/// way off, not one that lies loose at the surface and may settle back onto the tablet.
pub const CARRY_OFF_GAP_DIAMETERS: f64 = 1.0;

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
            update_interval_s: DEFAULT_UPDATE_INTERVAL_S,
            output_interval_s: 0.1,
            end_time_s: 60.0,
            stop_at_maximum_window_s: None,
            stop_at_maximum_growth: DEFAULT_STOP_AT_MAXIMUM_GROWTH,
            water_density_kg_per_m3: 1000.0,
            breakup_cluster_fraction: 0.5,
            coupling: CouplingKind::Equilibrium,
            relax_unbalanced_force: DEFAULT_RELAX_UNBALANCED_FORCE,
            relax_drag_rate_per_s: None,
            relax_check_steps: DEFAULT_RELAX_CHECK_STEPS,
            relax_max_steps: DEFAULT_RELAX_MAX_STEPS,
            relax_max_speed_m_per_s: None,
            eroded: ErodedKind::Kept,
        }
    }
}

/// The normal damping ratio on the median pair where neither it nor G0 is given (SPEC §4).
pub const DEFAULT_DAMPING_RATIO: f64 = 0.05;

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
/// The equilibrium coupling's default rest bound times the swelling stage's critical step
/// tc (a distance: how far a sphere at the bound moves in one contact time), from the
/// convergence study of docs/validation.md: 20 µm/s for the quick-start's tc = 7.25 µs.
/// Speeds under mass scaling go as 1/√s, as 1/tc does, so the bound means the same rest at
/// any mass scaling.
pub const DEFAULT_RELAX_REST_DISTANCE_PER_TC_M: f64 = 1.4492e-10;
/// The swelling model's default update interval (process s), from the convergence study
/// of docs/validation.md: the article's 0.1 s is not converged (its pore sizes lie ~15%
/// above the limit of finer intervals); 0.00625 s is, to 10 s of process time.
pub const DEFAULT_UPDATE_INTERVAL_S: f64 = 0.00625;
/// The article's steps between two updates (10⁵ steps of 1e-6 s): equilibrium never costs
/// more than the article's own protocol.
pub const DEFAULT_RELAX_MAX_STEPS: u64 = 100_000;

/// The growth of the largest swelling that `stop_at_maximum_window_s` still counts as the
/// maximum reached (relative): 0.5%. Where the curve levels off for good, the maximum is
/// then known within 0.5%, which moves the time to 90% of it by 0.005·max / slope there:
/// 0.2 s (2%) on the study tablet's curve (docs/disintegration.md, "Stopping at the
/// maximum").
pub const DEFAULT_STOP_AT_MAXIMUM_GROWTH: f64 = 0.005;

/// When a run counts as past its largest swelling (`swelling.stop_at_maximum_window_s`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MaximumStop {
    /// Process time (s) over which the largest swelling may grow by at most `growth`.
    pub window_s: f64,
    /// Relative growth allowed over the window.
    pub growth: f64,
}

impl MaximumStop {
    /// Whether the swelling series `(t, ΔH/H0)` (process times ascending, one row an
    /// output) has reached its maximum at its last row: the largest value within the last
    /// `window_s` is at most (1 + `growth`) × the largest value before the window, which
    /// must be positive, and the series spans at least the window. `front_crossed`: the
    /// front has passed the tablet's base (before that, wetting goes on and so does
    /// the swelling, whatever a window shows).
    pub fn reached(&self, series: &[(f64, f64)], front_crossed: bool) -> bool {
        let Some(&(t_end, _)) = series.last() else {
            return false;
        };
        // Outputs lie on multiples of the update interval: a relative slack keeps a row
        // exactly one window back inside "before".
        let cut = t_end - self.window_s * (1.0 - 1e-9);
        let before = series
            .iter()
            .filter(|r| r.0 <= cut)
            .map(|r| r.1)
            .fold(f64::NEG_INFINITY, f64::max);
        let within = series
            .iter()
            .filter(|r| r.0 > cut)
            .map(|r| r.1)
            .fold(f64::NEG_INFINITY, f64::max);
        front_crossed && before > 0.0 && within <= before * (1.0 + self.growth)
    }
}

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
    /// Relaxed only once no particle is faster than this (m/s); `None`: no bound.
    pub max_speed_m_per_s: Option<f64>,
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

/// Water at 20 °C: surface tension against air 72.8 mN/m and dynamic viscosity
/// 1.002 mPa·s (CRC Handbook of Chemistry and Physics; IAPWS for the viscosity), the
/// network front's liquid unless the config gives another.
pub const WATER_20C_SURFACE_TENSION_N_PER_M: f64 = 0.0728;
pub const WATER_20C_VISCOSITY_PA_S: f64 = 1.002e-3;

/// The network front's liquid (its contact angle is the solid's: per material).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NetworkLiquid {
    pub surface_tension_n_per_m: f64,
    pub viscosity_pa_s: f64,
    /// Events closer than this (process s) are taken together.
    pub event_window_s: f64,
    /// And at least this fraction of the advancing menisci fill in one pass (0: off).
    #[serde(default)]
    pub event_fraction: f64,
}

/// The network front's default event fraction: off, since 0.05 moved one tablet's filled
/// fraction by 2.1% (docs/validation.md, "The overflow passed on, and the event fraction").
pub const DEFAULT_EVENT_FRACTION: f64 = 0.0;

/// Where the liquid is: a prescribed front, or the pore network's imbibition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrontLaw {
    /// y = a·t^b (Table 6).
    PowerLaw(crate::physics::front::PowerLawFront),
    /// The capillary imbibition of the pore network, and the measured front it is
    /// compared with (Table 6's of the preset or of the run's name), if any.
    Network {
        liquid: NetworkLiquid,
        reference: Option<crate::physics::front::PowerLawFront>,
    },
}

impl FrontLaw {
    /// The power law: the front's own, or the network's reference.
    pub fn power_law(&self) -> Option<crate::physics::front::PowerLawFront> {
        match *self {
            FrontLaw::PowerLaw(f) => Some(f),
            FrontLaw::Network { reference, .. } => reference,
        }
    }

    /// One line for headers and `validate`: `front y = a·t^b mm`, or the network's liquid
    /// and its reference.
    pub fn describe(&self) -> String {
        match self {
            FrontLaw::PowerLaw(f) => format!("front y = {}·t^{} mm", f.a_mm, f.b),
            FrontLaw::Network { liquid, reference } => format!(
                "front from the pore network's capillary imbibition (surface tension {} N/m, \
                 viscosity {} Pa·s, contact angles per material, events within {} s{} \
                 together){}",
                liquid.surface_tension_n_per_m,
                liquid.viscosity_pa_s,
                liquid.event_window_s,
                if liquid.event_fraction > 0.0 {
                    format!(" or of {}% of the menisci", 100.0 * liquid.event_fraction)
                } else {
                    String::new()
                },
                reference.map_or(String::new(), |f| format!(
                    ", compared with y = {}·t^{} mm",
                    f.a_mm, f.b
                ))
            ),
        }
    }

    /// `"power_law"` or `"network"`.
    pub fn name(&self) -> &'static str {
        match self {
            FrontLaw::PowerLaw(_) => "power_law",
            FrontLaw::Network { .. } => "network",
        }
    }
}

/// The swelling stage's settings, resolved.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SwellingSetup {
    pub front: FrontLaw,
    pub dt_s: f64,
    pub mass_scaling: f64,
    pub time_scaling: f64,
    /// How the mechanics follow each update.
    pub coupling: Coupling,
    /// Updates per output.
    pub updates_per_output: u64,
    pub update_interval_s: f64,
    pub end_time_s: f64,
    /// Stop once the swelling is past its maximum; `None`: off.
    pub stop_at_maximum: Option<MaximumStop>,
    pub water_density_kg_per_m3: f64,
    pub breakup_cluster_fraction: f64,
    /// Critical step of the swelling stage (dry masses × its mass scaling).
    pub tc_s: f64,
    /// What becomes of eroded spheres.
    pub eroded: ErodedKind,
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
    /// Water's contact angle on the material (rad).
    pub contact_angle_rad: f64,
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
pub(super) fn sphere_mass(density_kg_per_m3: f64, d_m: f64) -> f64 {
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
