//! Swelling-driven disintegration (SPEC §9): from the ejected tablet on its lower punch, the
//! liquid front moves down from the initial top surface, every particle it has passed swells
//! by the single-particle model at each update interval, and the tablet expands, erodes and
//! breaks up. Runs on either engine; times in the outputs are process times (the swelling
//! clock), the simulation running them `time_scaling` times faster.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::analysis::clusters::contact_clusters;
use crate::analysis::envelope::{half_density_envelope, Envelope};
use crate::analysis::height::radial_extent_quantile;
use crate::analysis::maps::{try_porosity_maps, PorosityMaps};
use crate::analysis::maps_gpu::porosity_maps_gpu;
use crate::analysis::porosity::{voxel_porosity, Region};
use crate::analysis::study::{PoreStudy, TabletState};
use crate::config::{
    Coupling, ErodedKind, FrontLaw, Setup, SwellingSetup, CARRY_OFF_GAP_DIAMETERS,
};
use crate::engine::control::ControlState;
use crate::engine::state::{SwellStep, DIE_WALL, LOWER_PUNCH, UPPER_PUNCH};
use crate::engine::{Device, Engine, SimState, Simulation};
use crate::error::{Error, Result};
use crate::io::series::Series;
use crate::io::snapshot::Snapshot;
use crate::io::vtu::ParticleFrame;
use crate::physics::front::{FrontModel, PowerLawFront};
use crate::physics::swelling::{max_radius, uptake, SwellingMaterial};
use crate::protocol::checkpoint::{Checkpoints, NoCheckpoints};
use crate::protocol::compaction::{measured_top_height, RADIUS_QUANTILE};
use crate::protocol::equilibrium::{advance_exactly, relax, Relaxed};
use crate::protocol::frames::{normal_force_stats, particle_frame};
use crate::protocol::network_front::{FrontStats, LiquidState, NetworkFront};
use crate::protocol::progress::Progress;

/// Columns of the swelling time series.
pub const SWELL_COLUMNS: [&str; 36] = [
    "t_s",
    "t_sim_s",
    "t_star",
    "front_depth_m",
    "height_m",
    "swelling",
    "normalised_swelling",
    "wetted",
    "mean_q",
    "porosity",
    "wetted_porosity",
    "mean_normal_force_n",
    "max_normal_force_n",
    "eroded_fraction",
    "clusters",
    "radius_m",
    "eroded_count",
    "eroded_max_distance_m",
    "relax_steps",
    "relax_capped",
    "unbalanced_force",
    "kinetic_energy_j",
    "max_speed_m_per_s",
    "height_hd_m",
    "swelling_hd",
    "radius_hd_m",
    "porosity_hd",
    "wetted_porosity_hd",
    "rattlers",
    "largest_cluster_fraction",
    "carried_off_count",
    "front_depth_spread_m",
    "filled_fraction",
    "front_throat_p10_m",
    "front_throat_p50_m",
    "front_throat_p90_m",
];

/// Index of a column of [`SWELL_COLUMNS`].
fn column(name: &str) -> usize {
    SWELL_COLUMNS
        .iter()
        .position(|c| *c == name)
        .expect("a column of SWELL_COLUMNS")
}

/// A wetted particle counts as fully swollen within this fraction of Qmax (SPEC §9).
pub const FULLY_SWOLLEN: f64 = 0.01;

/// Summary of a disintegration run.
#[derive(Debug, Clone, Serialize)]
pub struct SwellSummary {
    /// Tablet height at the start (m), from its top surface (SPEC §9).
    pub initial_height_m: f64,
    pub initial_radius_m: f64,
    /// How far the tablet was lowered onto its punch at the start (m; 0 when a sphere
    /// already touched it): see [`place_on_punch`].
    pub lowered_onto_punch_m: f64,
    /// D of the main component (largest mass), which defines T* = t·D/H0².
    pub t_star_diffusion_m2_per_s: f64,
    pub max_swelling: f64,
    /// Process time of the largest swelling ΔH/H0 (normalised swelling = 1), s.
    pub time_to_max_swelling_s: f64,
    pub t_star_at_max_swelling: f64,
    /// First output at which the normalised swelling reaches 0.9 (process s): a measure of
    /// speed that does not depend on where a plateau's noise puts the maximum.
    pub time_to_90_percent_swelling_s: f64,
    /// First output at which the largest contact cluster holds less than
    /// `breakup_cluster_fraction` of the mass (process s); `None` if it never did.
    pub breakup_time_s: Option<f64>,
    pub breakup_cluster_fraction: f64,
    pub final_wetted: usize,
    pub final_eroded_fraction: f64,
    pub end_reason: &'static str,
    pub process_time_s: f64,
    pub simulated_time_s: f64,
    pub steps: u64,
    /// `"equilibrium"` (relaxed after every update) or `"time_scaled"`.
    pub coupling: &'static str,
    /// The equilibrium coupling's threshold on Σ|net force| / Σ|contact force|.
    pub relax_unbalanced_force: Option<f64>,
    /// The equilibrium coupling's drag rate (1/s).
    pub relax_drag_rate_per_s: Option<f64>,
    /// The equilibrium coupling's rest bound (m/s; `None` when off or time scaled).
    pub relax_max_speed_m_per_s: Option<f64>,
    /// The step cap of one update (equilibrium), or its fixed steps (time scaled).
    pub max_steps_per_update: u64,
    /// The stop at the maximum (`swelling.stop_at_maximum_window_s` and its growth); `None`
    /// when off.
    pub stop_at_maximum: Option<crate::config::MaximumStop>,
    /// The most steps one update took.
    pub most_steps_of_an_update: u64,
    pub updates: u64,
    /// Updates whose relaxation stopped at the cap, not at the threshold.
    pub capped_updates: u64,
    /// Spheres outside the tablet (its largest contact cluster) at the end.
    pub final_eroded_count: usize,
    /// Farthest an eroded sphere's centre got from the tablet's envelope over the run (m;
    /// of the spheres still in the simulation at an output).
    pub eroded_max_distance_m: f64,
    /// `"kept"` or `"carried_off"` (`swelling.eroded`).
    pub eroded_spheres: &'static str,
    /// Spheres carried off over the run (included in `final_eroded_count`), and their
    /// fraction of the tablet's mass.
    pub carried_off_count: usize,
    pub carried_off_fraction: f64,
    pub dt_s: f64,
    pub mass_scaling: f64,
    pub time_scaling: f64,
    pub update_interval_s: f64,
    /// The prescribed front's a and b (Table 6's y = a·t^b, mm and s), or under the network
    /// front the measured one it is compared with (`None`: none given).
    pub front_a_mm: Option<f64>,
    pub front_b: Option<f64>,
    /// `"power_law"` or `"network"` (`swelling.front.model`).
    pub front_model: &'static str,
    /// The network front's predicted depth fitted by y = a·t^b, as the article fitted its
    /// measured ones (`None` under a prescribed front).
    pub front_fit: Option<FrontFit>,
    /// The network front's liquid balance at the end (`None` under a prescribed front).
    pub liquid: Option<LiquidBalance>,
    pub backend: &'static str,
    pub device: String,
}

/// The power-law fit of a predicted front (mm, s), over the outputs before it crossed the
/// tablet, and the predicted depth at Table 6's comparison times.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrontFit {
    pub a_mm: f64,
    pub b: f64,
    /// Outputs fitted and the process times they span (s).
    pub points: usize,
    pub from_s: f64,
    pub to_s: f64,
    /// The predicted mean depth (m) at 1, 5 and 20 s, interpolated between outputs
    /// (`None` past the run's end or once the front had crossed the tablet).
    pub depth_at_1_s_m: Option<f64>,
    pub depth_at_5_s_m: Option<f64>,
    pub depth_at_20_s_m: Option<f64>,
}

impl FrontFit {
    /// The fit of the `(t, depth)` outputs `curve`, the front crossing the tablet at
    /// `crossed_s` (∞: never).
    pub fn of(curve: &[(f64, f64)], crossed_s: f64) -> Option<FrontFit> {
        let before: Vec<(f64, f64)> = curve
            .iter()
            .copied()
            .filter(|&(t, y)| t < crossed_s && t > 0.0 && y > 0.0)
            .collect();
        let f = PowerLawFront::fit(&before)?;
        let at = |w: f64| {
            if w >= crossed_s {
                return None;
            }
            let k = curve.iter().position(|&(t, _)| t >= w - 1e-9)?;
            if k == 0 {
                return Some(curve[0].1);
            }
            let ((t0, y0), (t1, y1)) = (curve[k - 1], curve[k]);
            Some(y0 + (w - t0) / (t1 - t0) * (y1 - y0))
        };
        Some(FrontFit {
            a_mm: f.a_mm,
            b: f.b,
            points: before.len(),
            from_s: before.first().map_or(0.0, |p| p.0),
            to_s: before.last().map_or(0.0, |p| p.0),
            depth_at_1_s_m: at(1.0),
            depth_at_5_s_m: at(5.0),
            depth_at_20_s_m: at(20.0),
        })
    }
}

/// The network front's liquid at the end of a run (m³): entered + exchanged = held +
/// absorbed, `imbalance` the rounding left of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LiquidBalance {
    pub entered_m3: f64,
    pub exchanged_m3: f64,
    pub held_m3: f64,
    pub absorbed_m3: f64,
    pub imbalance_m3: f64,
    /// Uptake not taken: of full bodies cut off from the liquid, and of wetted particles
    /// with no full body at hand.
    pub unsupplied_m3: f64,
    pub stranded_m3: f64,
    pub filled_fraction: f64,
    /// Pressure solves retried with the diagonal preconditioner, and left unsolved.
    pub retried_solves: u64,
    pub unsolved: u64,
    /// Passes of the imbibition and pressure solves in all.
    pub passes: u64,
    pub solves: u64,
}

impl LiquidBalance {
    fn of(s: &LiquidState, filled_fraction: f64) -> LiquidBalance {
        LiquidBalance {
            entered_m3: s.entered_m3,
            exchanged_m3: s.exchanged_m3,
            held_m3: s.held_m3(),
            absorbed_m3: s.absorbed_m3,
            imbalance_m3: s.imbalance_m3(),
            unsupplied_m3: s.unsupplied_m3,
            stranded_m3: s.stranded_m3,
            filled_fraction,
            retried_solves: s.retried_solves,
            unsolved: s.unsolved,
            passes: s.passes,
            solves: s.solves,
        }
    }
}

/// Result of a disintegration run.
pub struct SwellOutcome {
    pub series: Series,
    pub summary: SwellSummary,
    pub sim: Simulation,
    /// The pore study at the analysed outputs (`None` with `analysis.enabled = false`).
    pub pores: Option<PoreStudy>,
    /// The states the pore study saw at its profile and map times, and the first and last.
    pub snapshots: Vec<Snapshot>,
    /// ParaView frames (with `output.vtu`) at `output.vtu_times_s` and the last output.
    pub frames: Vec<ParticleFrame>,
}

/// The cumulative porosity maps on `device`: the GPU kernel when it is a GPU, else the CPU
/// reference (both give the same maps, bit for bit).
pub fn maps_on(
    device: &Device,
) -> impl FnMut(&[DVec3], &[f64], DVec3, DVec3, f64) -> Result<PorosityMaps> + '_ {
    move |pos, radius, lo, hi, voxel_m| match device {
        Device::Gpu(gpu) => porosity_maps_gpu(gpu, pos, radius, lo, hi, voxel_m),
        Device::Cpu => try_porosity_maps(pos, radius, lo, hi, voxel_m),
    }
}

/// The tablet during disintegration (SPEC §9.1): its largest contact cluster, which sets its
/// height and radius, plus the *rattlers* — spheres without a load-bearing contact that lie
/// inside that cluster's cylinder (in its pores): they are the tablet's solid, not eroded.
/// Everything else has left the tablet: eroded.
#[derive(Debug, Clone)]
pub struct TabletBody {
    /// Whether each particle belongs to the tablet (the cluster or a rattler in it).
    pub member: Vec<bool>,
    /// The members' centres and radii, in particle order.
    pub pos: Vec<DVec3>,
    pub radius: Vec<f64>,
    /// 99th percentile of the cluster's outer distance from the axis (m).
    pub radius_m: f64,
    /// Height H of the cluster's top surface above the punch (SPEC §9; NaN if none).
    pub height_m: f64,
    /// Contact clusters, single spheres included.
    pub clusters: usize,
    /// Mass fraction of the largest contact cluster (the break-up criterion's).
    pub largest_cluster_fraction: f64,
    /// Spheres outside the cluster but inside its cylinder.
    pub rattlers: usize,
    /// Spheres outside the tablet, and their mass fraction.
    pub eroded_count: usize,
    pub eroded_fraction: f64,
    /// Farthest distance of an eroded sphere's centre from the tablet's cylinder (of
    /// `radius_m` from the punch to `height_m`), 0 without one (m).
    pub eroded_max_distance_m: f64,
    /// The members' half-density envelope (`analysis::envelope`), if measurable.
    pub half_density: Option<Envelope>,
    /// Kinetic energy of the members, translation and rotation, with true masses (J).
    pub kinetic_energy_j: f64,
    /// Fastest member (m/s).
    pub max_speed_m_per_s: f64,
}

/// Who belongs to the tablet: its largest contact cluster, the cylinder that cluster sets
/// (its r99 radius, from the punch to its top surface) and the spheres inside it.
struct Membership {
    in_cluster: Vec<bool>,
    member: Vec<bool>,
    clusters: usize,
    radius_m: f64,
    height_m: f64,
    base_z_m: f64,
    top_z_m: f64,
}

impl Membership {
    fn of(sim: &Simulation, base_z_m: f64, die_radius_m: f64) -> Membership {
        let p = &sim.particles;
        let clusters = contact_clusters(p, &sim.neighbours);
        let in_cluster = clusters.largest_mask();
        let (radius_m, height_m) = {
            let (pos, radius): (Vec<_>, Vec<_>) = (0..p.len())
                .filter(|&i| in_cluster[i])
                .map(|i| (p.pos[i], p.radius[i]))
                .unzip();
            body_volume(&pos, &radius, base_z_m, die_radius_m)
        };
        let top_z_m = if height_m.is_finite() {
            base_z_m + height_m
        } else {
            base_z_m
        };
        let mut m = Membership {
            member: Vec::new(),
            in_cluster,
            clusters: clusters.sizes.len(),
            radius_m,
            height_m,
            base_z_m,
            top_z_m,
        };
        m.member = (0..p.len())
            .map(|i| m.in_cluster[i] || m.outside(p.pos[i]) == 0.0)
            .collect();
        m
    }

    /// How far a centre lies outside the cluster's cylinder (0 inside).
    fn outside(&self, c: DVec3) -> f64 {
        let radial = (c.truncate().length() - self.radius_m).max(0.0);
        let axial = (c.z - self.top_z_m).max(self.base_z_m - c.z).max(0.0);
        radial.hypot(axial)
    }
}

/// Spheres carried off the tablet so far (`swelling.eroded = "carried_off"`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CarriedOff {
    pub count: usize,
    /// Their true mass (kg).
    pub mass_kg: f64,
}

/// The spheres to carry off now, as the mask of those that stay (`None` when none leaves):
/// every eroded sphere (not a member of the tablet) whose centre lies more than
/// [`CARRY_OFF_GAP_DIAMETERS`] largest diameters outside the tablet's cylinder.
pub fn carry_off(sim: &Simulation, base_z_m: f64, die_radius_m: f64) -> Option<Vec<bool>> {
    let p = &sim.particles;
    let body = Membership::of(sim, base_z_m, die_radius_m);
    let gap = CARRY_OFF_GAP_DIAMETERS * 2.0 * p.radius.iter().copied().fold(0.0, f64::max);
    let keep: Vec<bool> = (0..p.len())
        .map(|i| body.member[i] || body.outside(p.pos[i]) <= gap)
        .collect();
    keep.contains(&false).then_some(keep)
}

impl TabletBody {
    /// Measures the tablet of a state; `base_z_m` is the punch face, `die_radius_m` sets
    /// the top surface's measuring disc (SPEC §9), `voxel_m` the profiles' resolution;
    /// `gone` are the spheres carried off before (counted as eroded, their mass as part of
    /// the tablet's for the fractions).
    pub fn of(
        sim: &Simulation,
        base_z_m: f64,
        die_radius_m: f64,
        voxel_m: f64,
        gone: CarriedOff,
    ) -> TabletBody {
        let p = &sim.particles;
        let m = Membership::of(sim, base_z_m, die_radius_m);
        let (in_cluster, member) = (&m.in_cluster, &m.member);
        let (radius_m, height_m) = (m.radius_m, m.height_m);
        let total_mass: f64 = p.mass.iter().sum::<f64>() + gone.mass_kg;
        let fraction = |mass: f64| {
            if total_mass > 0.0 {
                mass / total_mass
            } else {
                0.0
            }
        };
        let (mut cluster_mass, mut eroded_mass, mut far) = (0.0, gone.mass_kg, 0.0f64);
        let (mut rattlers, mut eroded_count) = (0, gone.count);
        let (mut kinetic_energy_j, mut max_speed_m_per_s) = (0.0, 0.0f64);
        for i in 0..p.len() {
            if in_cluster[i] {
                cluster_mass += p.mass[i];
            } else if member[i] {
                rattlers += 1;
            } else {
                eroded_count += 1;
                eroded_mass += p.mass[i];
                far = far.max(m.outside(p.pos[i]));
            }
            if member[i] {
                kinetic_energy_j += 0.5 * p.mass[i] * p.vel[i].length_squared()
                    + 0.5 * p.inertia[i] * p.omega[i].length_squared();
                max_speed_m_per_s = max_speed_m_per_s.max(p.vel[i].length());
            }
        }
        let (pos, radius): (Vec<_>, Vec<_>) = (0..p.len())
            .filter(|&i| member[i])
            .map(|i| (p.pos[i], p.radius[i]))
            .unzip();
        let half_density = half_density_envelope(&pos, &radius, base_z_m, voxel_m);
        TabletBody {
            member: m.member,
            pos,
            radius,
            radius_m,
            height_m,
            clusters: m.clusters,
            largest_cluster_fraction: fraction(cluster_mass),
            rattlers,
            eroded_count,
            eroded_fraction: fraction(eroded_mass),
            eroded_max_distance_m: far,
            half_density,
            kinetic_energy_j,
            max_speed_m_per_s,
        }
    }
}

/// Porosity of the cylinder of `radius_m` from `base_z_m` to `top_z_m` and of its wetted
/// slab (from `front_z_m` up; NaN while thinner than one voxel) for the spheres given.
fn cylinder_porosities(
    pos: &[DVec3],
    radius: &[f64],
    radius_m: f64,
    base_z_m: f64,
    top_z_m: f64,
    front_z_m: f64,
    voxel_m: f64,
) -> (f64, f64) {
    if !(top_z_m > base_z_m && radius_m > 0.0) {
        return (f64::NAN, f64::NAN);
    }
    let cylinder = |z0_m: f64| Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m,
        z0_m,
        z1_m: top_z_m,
    };
    let porosity = voxel_porosity(pos, radius, &cylinder(base_z_m), voxel_m).porosity;
    let wetted = if top_z_m - front_z_m > voxel_m {
        voxel_porosity(pos, radius, &cylinder(front_z_m), voxel_m).porosity
    } else {
        f64::NAN
    };
    (porosity, wetted)
}

/// An envelope that could not be measured: every dimension NaN.
const NO_ENVELOPE: Envelope = Envelope {
    height_m: f64::NAN,
    radius_m: f64::NAN,
    axial_core_solid_fraction: f64::NAN,
    radial_core_solid_fraction: f64::NAN,
};

/// Whether every wetted particle holds at least (1 − [`FULLY_SWOLLEN`]) of its material's
/// largest uptake.
fn all_swollen(
    p: &crate::engine::state::Particles,
    materials: &[SwellingMaterial],
    water: f64,
) -> bool {
    (0..p.len()).filter(|&i| p.wetted[i]).all(|i| {
        let m = &materials[p.material[i] as usize];
        uptake(p.radius[i], p.radius_dry[i], m, water) >= (1.0 - FULLY_SWOLLEN) * m.q_max
    })
}

/// Steps and relaxations of the whole run (or since the last output).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
struct RunRelax {
    steps: u64,
    capped: u64,
    /// The most steps one update took.
    most: u64,
}

impl RunRelax {
    fn add(&mut self, r: &Relaxed) {
        self.steps += r.steps;
        self.capped += u64::from(r.capped);
        self.most = self.most.max(r.steps);
    }
}

/// Radius (r99) and height (top surface) of the spheres `pos`, `radius`.
fn body_volume(pos: &[DVec3], radius: &[f64], base_z_m: f64, die_radius_m: f64) -> (f64, f64) {
    if pos.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean_d = 2.0 * radius.iter().sum::<f64>() / radius.len() as f64;
    let r = radial_extent_quantile(pos, radius, DVec2::ZERO, RADIUS_QUANTILE);
    let h = measured_top_height(pos, radius, base_z_m, die_radius_m, mean_d);
    (r, h)
}

/// Swelling properties of the setup's materials, in material order.
pub fn swelling_materials(setup: &Setup) -> Vec<SwellingMaterial> {
    setup
        .materials
        .iter()
        .map(|m| SwellingMaterial {
            solid_density_kg_per_m3: m.density_kg_per_m3,
            q_max: m.q_max,
            diffusion_m2_per_s: m.diffusion_m2_per_s,
        })
        .collect()
}

/// The disintegration's state after an output, for checkpoints: the engine's state and
/// everything the loop has gathered.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DisintegrationState {
    pub sim: SimState,
    /// Updates done.
    pub update: u64,
    /// The steps and relaxations so far.
    relaxations: RunRelax,
    start: Start,
    study: Option<PoreStudy>,
    snapshots: Vec<Snapshot>,
    frames: Vec<ParticleFrame>,
    last_output_t: f64,
    rows: Vec<Vec<f64>>,
    /// Spheres carried off so far.
    carried: CarriedOff,
    /// Each particle's index at the start (its id in the pore study), empty while none has
    /// been carried off.
    ids: Vec<u32>,
    /// The network front's liquid (`None` under a prescribed front).
    liquid: Option<LiquidState>,
}

impl DisintegrationState {
    /// The time series so far (normalised swelling not yet filled in).
    pub fn series(&self) -> Series {
        let mut s = Series::new(&SWELL_COLUMNS);
        s.rows.clone_from(&self.rows);
        s
    }

    /// Process time of the state (s).
    pub fn process_time_s(&self, setup: &Setup) -> f64 {
        setup
            .swelling()
            .map_or(f64::NAN, |sw| self.update as f64 * sw.update_interval_s)
    }

    /// Spheres carried off the tablet so far: the state holds that many fewer than the
    /// run's packing.
    pub fn carried_off(&self) -> CarriedOff {
        self.carried
    }

    /// Initial tablet height H0 and the D that defines T*.
    pub fn scales(&self) -> (f64, f64) {
        (self.start.h0, self.start.d_main)
    }
}

/// Where a disintegration starts: an ejected tablet, or a checkpointed state.
pub enum DisintegrationStart {
    Tablet(Box<Simulation>),
    Resume(Box<DisintegrationState>),
}

/// Runs the disintegration protocol on an ejected tablet (die and upper punch are removed).
pub fn disintegrate(
    setup: &Setup,
    sim: Simulation,
    device: &Device,
    show_progress: bool,
) -> Result<SwellOutcome> {
    disintegrate_resumable(
        setup,
        DisintegrationStart::Tablet(Box::new(sim)),
        device,
        show_progress,
        &mut NoCheckpoints,
    )
}

/// The measured start of a disintegration: the base, the tablet's radius and height, the
/// initial top surface, D of the main component and the largest radius a particle can
/// swell to.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Start {
    base: f64,
    r0_tablet: f64,
    h0: f64,
    /// Height of the half-density envelope (NaN if not measurable).
    h0_hd: f64,
    top0: f64,
    d_main: f64,
    r_limit: f64,
    /// Gap closed by [`place_on_punch`] (m).
    lowered_m: f64,
}

/// Lowers a tablet that hovers above its punch onto it, rigidly, so that its lowest sphere
/// touches the punch face `base_z_m` (SPEC §9: the disintegration starts from the tablet *on*
/// its lower punch). An ejection that ends before the tablet has settled leaves it up to tens
/// of µm above the punch; under mass scaling s it would fall at g/s (5 µm in 0.1 s at
/// s = 10⁴, and not at all against the equilibrium coupling's drag), and its height, measured
/// from the punch face, would count the gap. A tablet with any sphere touching the punch is
/// left as it is. Returns the gap closed (m).
pub fn place_on_punch(pos: &mut [DVec3], radius: &[f64], base_z_m: f64) -> f64 {
    let gap = pos
        .iter()
        .zip(radius)
        .map(|(c, r)| c.z - r - base_z_m)
        .fold(f64::INFINITY, f64::min);
    if !(gap > 0.0 && gap.is_finite()) {
        return 0.0;
    }
    for c in pos.iter_mut() {
        c.z -= gap;
    }
    gap
}

/// Prepares an ejected tablet for swelling and measures its start.
fn start_swelling(setup: &Setup, sim: &mut Simulation, sw: &SwellingSetup) -> Result<Start> {
    let die_r = setup.config.die.radius_m;
    let water = sw.water_density_kg_per_m3;
    let materials = swelling_materials(setup);
    sim.walls[UPPER_PUNCH].enabled = false;
    sim.walls[UPPER_PUNCH].velocity_m_per_s = 0.0;
    sim.walls[DIE_WALL].enabled = false;
    sim.params.dt_s = sw.dt_s;
    sim.params.mass_scaling = sw.mass_scaling;
    // The equilibrium coupling's drag (SPEC §9.1); the time-scaled coupling has none.
    sim.params.drag_rate_per_s = match sw.coupling {
        Coupling::Equilibrium(r) => r.drag_rate_per_s,
        Coupling::TimeScaled { .. } => 0.0,
    };
    for w in &mut sim.particles.wetted {
        *w = false;
    }
    let base = sim.walls[LOWER_PUNCH].position_m;
    let lowered_m = {
        let p = &mut sim.particles;
        place_on_punch(&mut p.pos, &p.radius, base)
    };
    let body = TabletBody::of(
        sim,
        base,
        die_r,
        setup.config.numerics.porosity_voxel_m,
        CarriedOff::default(),
    );
    let (r0_tablet, h0) = (body.radius_m, body.height_m);
    let h0_hd = body.half_density.map_or(f64::NAN, |e| e.height_m);
    // NaN (no measurable top surface) fails this test too.
    if h0.is_nan() || h0 <= 0.0 {
        return Err(Error::Run(
            "the tablet has no measurable top surface".into(),
        ));
    }
    // T* uses D of the component with the largest mass.
    let mut mass_of = vec![0.0; materials.len()];
    for (m, mass) in sim.particles.material.iter().zip(&sim.particles.mass) {
        mass_of[*m as usize] += mass;
    }
    let main = (0..materials.len())
        .max_by(|&a, &b| mass_of[a].total_cmp(&mass_of[b]))
        .unwrap_or(0);
    let r_limit = (0..sim.particles.len())
        .map(|i| {
            let m = &materials[sim.particles.material[i] as usize];
            max_radius(sim.particles.radius_dry[i], m, water).max(sim.particles.radius[i])
        })
        .fold(0.0, f64::max);
    Ok(Start {
        base,
        r0_tablet,
        h0,
        h0_hd,
        top0: base + h0,
        d_main: materials[main].diffusion_m2_per_s,
        r_limit,
        lowered_m,
    })
}

/// One update under the network front (docs/pores.md, "The network front"): the network
/// rebuilt from the particles as they are, the particles the liquid touches wetted, the
/// swelling update (`swell`, with no front plane), and the imbibition over the interval
/// with the particles' uptake; returns the front after it.
fn network_update(
    engine: &mut Engine,
    nf: &mut NetworkFront,
    ids: &[u32],
    interval_s: f64,
    top0_m: f64,
    column_m: f64,
    swell: impl Fn(&mut Engine, f64) -> Result<()>,
) -> Result<FrontStats> {
    let p = &engine.sync()?.particles;
    nf.rebuild(&p.pos, &p.radius, &p.material, ids);
    let touched = nf.touched(p.len());
    let newly: Vec<usize> = (0..p.len())
        .filter(|&i| touched[i] && !p.wetted[i])
        .collect();
    let before = p.radius.clone();
    engine.mark_wetted(&newly)?;
    swell(engine, f64::INFINITY)?;
    let after = &engine.sync()?.particles.radius;
    let uptake: Vec<f64> = before
        .iter()
        .zip(after)
        .map(|(b, a)| 4.0 / 3.0 * std::f64::consts::PI * (a.powi(3) - b.powi(3)).max(0.0))
        .collect();
    nf.advance(&uptake, interval_s);
    Ok(nf.stats(top0_m, column_m))
}

/// Runs the disintegration protocol from an ejected tablet or a checkpointed state,
/// offering `checkpoints` the state at every output.
pub fn disintegrate_resumable(
    setup: &Setup,
    start: DisintegrationStart,
    device: &Device,
    show_progress: bool,
    checkpoints: &mut dyn Checkpoints<DisintegrationState>,
) -> Result<SwellOutcome> {
    let sw: SwellingSetup = *setup.swelling()?;
    let cfg = &setup.config;
    let die_r = cfg.die.radius_m;
    let voxel = cfg.numerics.porosity_voxel_m;
    let water = sw.water_density_kg_per_m3;
    let materials = swelling_materials(setup);
    let analysis = &cfg.analysis;
    let swelling_props = Some((materials.as_slice(), water));
    let vtu = &cfg.output;
    let mut maps = maps_on(device);
    let snapshot_times: Vec<f64> = analysis
        .profile_times_s
        .iter()
        .chain(&analysis.map_times_s)
        .copied()
        .collect();
    let mut series = Series::new(&SWELL_COLUMNS);
    // Each particle's index at the start, once spheres have been carried off.
    let mut ids: Vec<u32> = Vec::new();
    let (
        sim,
        st,
        mut study,
        mut snapshots,
        mut frames,
        mut last_output_t,
        mut update,
        mut run,
        mut carried,
        liquid,
    ) = match start {
        DisintegrationStart::Tablet(sim) => {
            let mut sim = *sim;
            let st = start_swelling(setup, &mut sim, &sw)?;
            let mut study = analysis
                .enabled
                .then(|| PoreStudy::new(analysis.clone(), voxel));
            let mut snapshots = Vec::new();
            if let Some(study) = &mut study {
                let snap = Snapshot {
                    time_s: 0.0,
                    pos: sim.particles.pos.clone(),
                    radius: sim.particles.radius.clone(),
                    material: sim.particles.material.clone(),
                    base_z_m: st.base,
                    top_z_m: st.top0,
                    radius_m: st.r0_tablet,
                    front_z_m: None,
                    front_depth_m: 0.0,
                };
                study.observe(&snap.state(), &mut maps)?;
                snapshots.push(snap);
            }
            let mut frames = Vec::new();
            if vtu.vtu && !vtu.vtu_times_s.is_empty() {
                frames.push(particle_frame(&sim, 0.0, swelling_props));
            }
            (
                sim,
                st,
                study,
                snapshots,
                frames,
                0.0,
                0u64,
                RunRelax::default(),
                CarriedOff::default(),
                None,
            )
        }
        DisintegrationStart::Resume(state) => {
            let s = *state;
            series.rows = s.rows;
            ids = s.ids;
            let st = s.start;
            let sim = Simulation::from_state(s.sim, setup.pairs.clone());
            (
                sim,
                st,
                s.study,
                s.snapshots,
                s.frames,
                s.last_output_t,
                s.update,
                s.relaxations,
                s.carried,
                s.liquid,
            )
        }
    };
    let Start {
        base,
        r0_tablet,
        h0,
        h0_hd,
        top0,
        d_main,
        r_limit,
        lowered_m,
    } = st;
    let skin = sim.params.skin_m;
    let contact_point = sim.params.contact_point;
    // Columns of the network front's depth: two mean diameters wide.
    let column_m =
        4.0 * sim.particles.radius_dry.iter().sum::<f64>() / sim.particles.len().max(1) as f64;
    // The depth at which the front has crossed the tablet: a plane past its base, or the
    // liquid within one mean diameter of the punch on average over the cross-section.
    let crossing_depth_m = match sw.front {
        FrontLaw::PowerLaw(_) => h0,
        FrontLaw::Network { .. } => h0 - 0.5 * column_m,
    };
    let mut network_front = match sw.front {
        FrontLaw::Network { liquid: l, .. } => {
            let angles: Vec<f64> = setup
                .materials
                .iter()
                .map(|m| m.contact_angle_rad)
                .collect();
            Some(NetworkFront::resume(l, &angles, liquid.unwrap_or_default()))
        }
        FrontLaw::PowerLaw(_) => None,
    };
    let mut engine = Engine::new(device, sim, None, ControlState::default())?;
    engine.set_max_radius(r_limit, skin)?;

    let interval = sw.update_interval_s;
    let updates_total = (sw.end_time_s / interval).ceil() as u64;
    // Progress counts updates: an equilibrium update takes as many steps as it needs.
    let progress = Progress::new("swelling", updates_total, show_progress);
    crate::stop::test_signal_at("disintegration");
    let mut since_output = RunRelax::default();
    // The first output at which the front had crossed the tablet (∞: not yet).
    let mut crossed_at_s = series
        .rows
        .iter()
        .find(|r| r[column("front_depth_m")] >= crossing_depth_m)
        .map_or(f64::INFINITY, |r| r[0]);
    let end_reason;
    loop {
        update += 1;
        let t = update as f64 * interval;
        let swell = |engine: &mut Engine, front_z_m: f64| {
            engine.swell(&SwellStep {
                materials: &materials,
                water_density_kg_per_m3: water,
                front_z_m,
                interval_s: interval,
                contact_point,
            })
        };
        let (depth, front) = match (&mut network_front, sw.front) {
            (Some(nf), _) => {
                let stats = network_update(&mut engine, nf, &ids, interval, top0, column_m, swell)?;
                (stats.depth_mean_m, Some(stats))
            }
            (None, FrontLaw::PowerLaw(f)) => {
                let depth = f.depth_m(t);
                swell(&mut engine, top0 - depth)?;
                (depth, None)
            }
            (None, FrontLaw::Network { .. }) => unreachable!("the network front is made above"),
        };
        let front_crossed = depth >= crossing_depth_m;
        let relaxed = match sw.coupling {
            Coupling::Equilibrium(r) => relax(&mut engine, &r)?,
            Coupling::TimeScaled { steps_per_update } => {
                advance_exactly(&mut engine, steps_per_update)?;
                Relaxed {
                    steps: steps_per_update,
                    unbalanced_force: engine.force_balance()?.ratio(),
                    capped: false,
                }
            }
        };
        since_output.add(&relaxed);
        run.add(&relaxed);
        if sw.eroded == ErodedKind::CarriedOff {
            // Checked at every update (a read-back), not at outputs only: a sphere flung
            // off the top must not coast on until the next output.
            let sim = engine.sync()?;
            if let Some(keep) = carry_off(sim, base, die_r) {
                let p = &sim.particles;
                for i in (0..p.len()).filter(|&i| !keep[i]) {
                    carried.count += 1;
                    carried.mass_kg += p.mass[i];
                }
                if ids.is_empty() {
                    ids = (0..p.len() as u32).collect();
                }
                ids = ids
                    .iter()
                    .zip(&keep)
                    .filter_map(|(&id, &k)| k.then_some(id))
                    .collect();
                engine.remove_particles(&keep)?;
            }
        }
        let at_end = t >= sw.end_time_s - 1e-9 * interval;
        // Once the front has passed the base, the run ends at the first update at which
        // every particle is fully swollen: checked at every update (a read-back), not at
        // outputs only, so that the end does not depend on the output interval.
        let swollen_end =
            front_crossed && all_swollen(&engine.sync()?.particles, &materials, water);
        if !(update.is_multiple_of(sw.updates_per_output) || at_end || swollen_end) {
            continue;
        }
        let sim = engine.sync()?;
        if let Some(why) = sim.blow_up(die_r) {
            return Err(Error::Run(format!(
                "blow-up at t = {t:e} s (process time; step {}, disintegration): {why}",
                sim.steps
            )));
        }
        let p = &sim.particles;
        let body = TabletBody::of(sim, base, die_r, voxel, carried);
        let (radius, height) = (body.radius_m, body.height_m);
        let wetted: Vec<usize> = (0..p.len()).filter(|&i| p.wetted[i]).collect();
        let q = |i: usize| {
            uptake(
                p.radius[i],
                p.radius_dry[i],
                &materials[p.material[i] as usize],
                water,
            )
        };
        let mean_q = if wetted.is_empty() {
            1.0
        } else {
            wetted.iter().map(|&i| q(i)).sum::<f64>() / wetted.len() as f64
        };
        let outputs = update / sw.updates_per_output;
        // Past the maximum: judged on the series with this output's swelling appended.
        let past_maximum = sw.stop_at_maximum.is_some_and(|stop| {
            let mut curve: Vec<(f64, f64)> = series
                .rows
                .iter()
                .map(|r| (r[0], r[column("swelling")]))
                .collect();
            curve.push((t, (height - h0) / h0));
            stop.reached(&curve, front_crossed)
        });
        let last = at_end || swollen_end || past_maximum;
        let front_z = (top0 - depth).max(base);
        let mut analysed = None;
        if let Some(study) = &mut study {
            if outputs.is_multiple_of(analysis.every_outputs) || last {
                let previous = study.records.last().map_or(0.0, |r| r.time_s);
                let state = TabletState {
                    time_s: t,
                    centres: &p.pos,
                    radii: &p.radius,
                    base_z_m: base,
                    top_z_m: base + height,
                    radius_m: radius,
                    front_z_m: Some(front_z),
                    front_depth_m: depth,
                    ids: &ids,
                };
                let record = study.observe(&state, &mut maps)?;
                analysed = Some((record.porosity, record.porosity_wetted));
                let wanted = snapshot_times
                    .iter()
                    .any(|&w| t >= w - 1e-9 && previous < w - 1e-9);
                if wanted || last {
                    snapshots.push(Snapshot {
                        time_s: t,
                        pos: p.pos.clone(),
                        radius: p.radius.clone(),
                        material: p.material.clone(),
                        base_z_m: base,
                        top_z_m: base + height,
                        radius_m: radius,
                        front_z_m: Some(front_z),
                        front_depth_m: depth,
                    });
                }
            }
        }
        // The tablet's porosity from its own spheres (SPEC §9.1): eroded ones are neither
        // its envelope nor its solid.
        // The tablet's cylinders (its own, never widened by eroded spheres) hold its
        // members; an eroded sphere's edge reaching into one counts as solid there, as in
        // the pore study, which measures the same cylinder.
        // (The pore study, where it ran, measured these same two regions.)
        let (pos, rad) = (&p.pos, &p.radius);
        let (porosity, wetted_porosity) = analysed.unwrap_or_else(|| {
            cylinder_porosities(pos, rad, radius, base, base + height, front_z, voxel)
        });
        let hd = body.half_density.unwrap_or(NO_ENVELOPE);
        let (porosity_hd, wetted_porosity_hd) = cylinder_porosities(
            pos,
            rad,
            hd.radius_m,
            base,
            base + hd.height_m,
            front_z,
            voxel,
        );
        let wanted = vtu
            .vtu_times_s
            .iter()
            .any(|&w| w > 0.0 && t >= w - 1e-9 * interval && last_output_t < w - 1e-9 * interval);
        if vtu.vtu && !vtu.vtu_times_s.is_empty() && (wanted || last) {
            frames.push(particle_frame(sim, t, swelling_props));
        }
        last_output_t = t;
        if front_crossed && crossed_at_s.is_infinite() {
            crossed_at_s = t;
        }
        let (mean_f, max_f) = normal_force_stats(sim);
        series.push(vec![
            t,
            run.steps as f64 * sw.dt_s,
            t * d_main / (h0 * h0),
            depth,
            height,
            (height - h0) / h0,
            0.0,
            wetted.len() as f64,
            mean_q,
            porosity,
            wetted_porosity,
            mean_f,
            max_f,
            body.eroded_fraction,
            body.clusters as f64,
            radius,
            body.eroded_count as f64,
            body.eroded_max_distance_m,
            since_output.steps as f64,
            since_output.capped as f64,
            relaxed.unbalanced_force,
            body.kinetic_energy_j,
            body.max_speed_m_per_s,
            hd.height_m,
            (hd.height_m - h0_hd) / h0_hd,
            hd.radius_m,
            porosity_hd,
            wetted_porosity_hd,
            body.rattlers as f64,
            body.largest_cluster_fraction,
            carried.count as f64,
            front.map_or(0.0, |f| f.depth_spread_m),
            front.map_or(f64::NAN, |f| f.filled_fraction),
            front.map_or(f64::NAN, |f| f.front_throat_radius_m[0]),
            front.map_or(f64::NAN, |f| f.front_throat_radius_m[1]),
            front.map_or(f64::NAN, |f| f.front_throat_radius_m[2]),
        ]);
        since_output = RunRelax::default();
        progress.update(update, || {
            format!(
                "t = {t:.2} s, front {:.3} mm, H {:.3} mm, {} wetted",
                depth * 1e3,
                height * 1e3,
                wetted.len()
            )
        });
        if at_end {
            end_reason = "end time";
            break;
        }
        if swollen_end {
            end_reason = "front crossed the tablet and every wetted particle is swollen";
            break;
        }
        if past_maximum {
            end_reason = "the swelling levelled off (swelling.stop_at_maximum_window_s)";
            break;
        }
        if checkpoints.due() {
            let state = DisintegrationState {
                sim: engine.sync()?.state(),
                update,
                relaxations: run,
                start: st,
                study: study.clone(),
                snapshots: snapshots.clone(),
                frames: frames.clone(),
                last_output_t,
                rows: series.rows.clone(),
                carried,
                ids: ids.clone(),
                liquid: network_front.as_ref().map(|nf| nf.carried.clone()),
            };
            checkpoints.save(state)?;
        }
    }
    progress.finish();
    let sim = engine.into_simulation()?;
    let tablet_mass_kg = sim.particles.mass.iter().sum::<f64>() + carried.mass_kg;
    // Normalised swelling: ΔH/H0 over its maximum.
    let k_sw = 5;
    let swelling: Vec<f64> = series.rows.iter().map(|r| r[k_sw]).collect();
    let (k_max, max_swelling) =
        swelling
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (k, v)| if v > acc.1 { (k, v) } else { acc },
            );
    for r in &mut series.rows {
        r[6] = if max_swelling > 0.0 {
            r[k_sw] / max_swelling
        } else {
            0.0
        };
    }
    let breakup_time_s = series
        .rows
        .iter()
        .find(|r| r[column("largest_cluster_fraction")] < sw.breakup_cluster_fraction)
        .map(|r| r[0]);
    let last = series.rows.last().cloned().unwrap_or_default();
    let summary = SwellSummary {
        initial_height_m: h0,
        initial_radius_m: r0_tablet,
        lowered_onto_punch_m: lowered_m,
        t_star_diffusion_m2_per_s: d_main,
        max_swelling,
        time_to_max_swelling_s: series.rows.get(k_max).map_or(0.0, |r| r[0]),
        t_star_at_max_swelling: series.rows.get(k_max).map_or(0.0, |r| r[2]),
        time_to_90_percent_swelling_s: series
            .rows
            .iter()
            .find(|r| r[6] >= 0.9)
            .map_or(0.0, |r| r[0]),
        breakup_time_s,
        breakup_cluster_fraction: sw.breakup_cluster_fraction,
        final_wetted: last.get(7).copied().unwrap_or(0.0) as usize,
        final_eroded_fraction: last.get(13).copied().unwrap_or(0.0),
        end_reason,
        process_time_s: last.first().copied().unwrap_or(0.0),
        simulated_time_s: run.steps as f64 * sw.dt_s,
        steps: run.steps,
        coupling: sw.coupling.name(),
        relax_unbalanced_force: match sw.coupling {
            Coupling::Equilibrium(r) => Some(r.unbalanced_force),
            Coupling::TimeScaled { .. } => None,
        },
        relax_drag_rate_per_s: match sw.coupling {
            Coupling::Equilibrium(r) => Some(r.drag_rate_per_s),
            Coupling::TimeScaled { .. } => None,
        },
        relax_max_speed_m_per_s: match sw.coupling {
            Coupling::Equilibrium(r) => r.max_speed_m_per_s,
            Coupling::TimeScaled { .. } => None,
        },
        max_steps_per_update: sw.coupling.max_steps_per_update(),
        stop_at_maximum: sw.stop_at_maximum,
        most_steps_of_an_update: run.most,
        updates: update,
        capped_updates: run.capped,
        final_eroded_count: last.get(column("eroded_count")).copied().unwrap_or(0.0) as usize,
        eroded_max_distance_m: series
            .rows
            .iter()
            .map(|r| r[column("eroded_max_distance_m")])
            .fold(0.0, f64::max),
        eroded_spheres: sw.eroded.name(),
        carried_off_count: carried.count,
        carried_off_fraction: if tablet_mass_kg > 0.0 {
            carried.mass_kg / tablet_mass_kg
        } else {
            0.0
        },
        dt_s: sw.dt_s,
        mass_scaling: sw.mass_scaling,
        time_scaling: sw.time_scaling,
        update_interval_s: interval,
        front_a_mm: sw.front.power_law().map(|f| f.a_mm),
        front_b: sw.front.power_law().map(|f| f.b),
        front_model: sw.front.name(),
        front_fit: network_front.as_ref().and_then(|_| {
            let curve: Vec<(f64, f64)> = series
                .rows
                .iter()
                .map(|r| (r[0], r[column("front_depth_m")]))
                .collect();
            FrontFit::of(&curve, crossed_at_s)
        }),
        liquid: network_front.as_ref().map(|nf| {
            LiquidBalance::of(
                &nf.carried,
                last.get(column("filled_fraction"))
                    .copied()
                    .unwrap_or(f64::NAN),
            )
        }),
        backend: device.kind(),
        device: device.describe(),
    };
    Ok(SwellOutcome {
        series,
        summary,
        sim,
        pores: study,
        snapshots,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The front's fit takes the outputs before the crossing only, and the depths at the
    /// comparison times are interpolated between outputs, none past the crossing or the end.
    #[test]
    fn the_front_fit_stops_at_the_crossing_and_interpolates_the_comparison_depths() {
        // y = 0.3·t^0.5 mm at outputs every 0.5 s to 6 s; crossed at 4 s (a flat tail after).
        let curve: Vec<(f64, f64)> = (0..=12)
            .map(|k| {
                let t = 0.5 * k as f64;
                (t, 0.3e-3 * t.min(4.0).sqrt())
            })
            .collect();
        let f = FrontFit::of(&curve, 4.0).unwrap();
        assert!(
            (f.a_mm - 0.3).abs() < 1e-12 && (f.b - 0.5).abs() < 1e-12,
            "{f:?}"
        );
        // t = 0 (depth 0) is left out: 0.5 … 3.5 s.
        assert_eq!((f.points, f.from_s, f.to_s), (7, 0.5, 3.5));
        // 1 s is an output; 5 and 20 s lie past the crossing.
        assert!((f.depth_at_1_s_m.unwrap() - 0.3e-3).abs() < 1e-15);
        assert_eq!((f.depth_at_5_s_m, f.depth_at_20_s_m), (None, None));
        // Never crossed: 5 s is an output of the flat tail (4 s's depth), 20 s past the
        // run's end.
        let g = FrontFit::of(&curve, f64::INFINITY).unwrap();
        assert_eq!(g.points, 12);
        assert!((g.depth_at_5_s_m.unwrap() - 0.6e-3).abs() < 1e-15);
        assert_eq!(g.depth_at_20_s_m, None);
        // Between outputs: the linear interpolation of its neighbours.
        let h = FrontFit::of(&[(0.5, 1e-4), (1.5, 3e-4)], f64::INFINITY).unwrap();
        assert!((h.depth_at_1_s_m.unwrap() - 2e-4).abs() < 1e-18);
        // One output before the crossing: no fit.
        assert!(FrontFit::of(&curve[..2], f64::INFINITY).is_none());
    }

    #[test]
    fn a_hovering_tablet_is_lowered_rigidly_onto_its_punch() {
        let base = 1e-4;
        let radius = [20e-6, 10e-6, 15e-6];
        let mut pos = vec![
            DVec3::new(0.0, 0.0, base + 20e-6 + 3e-6),
            DVec3::new(30e-6, 0.0, base + 10e-6 + 7e-6),
            DVec3::new(0.0, 30e-6, base + 60e-6),
        ];
        let before = pos.clone();
        let gap = place_on_punch(&mut pos, &radius, base);
        // The lowest bottom was 3 µm up; every centre moves down by it, nothing else.
        assert!((gap - 3e-6).abs() < 1e-15, "gap {gap}");
        for (a, b) in pos.iter().zip(&before) {
            assert_eq!((a.x, a.y), (b.x, b.y));
            assert!((b.z - a.z - 3e-6).abs() < 1e-15);
        }
        let lowest = pos
            .iter()
            .zip(&radius)
            .map(|(c, r)| c.z - r)
            .fold(f64::INFINITY, f64::min);
        assert!((lowest - base).abs() < 1e-15);
    }

    #[test]
    fn a_tablet_touching_its_punch_is_left_as_it_is() {
        let base = 0.0;
        let radius = [20e-6, 10e-6];
        // The first sphere overlaps the punch by 0.1 µm.
        let mut pos = vec![
            DVec3::new(0.0, 0.0, 20e-6 - 1e-7),
            DVec3::new(0.0, 0.0, 60e-6),
        ];
        let before = pos.clone();
        assert_eq!(place_on_punch(&mut pos, &radius, base), 0.0);
        assert_eq!(pos, before);
        assert_eq!(place_on_punch(&mut [], &[], base), 0.0);
    }
}
