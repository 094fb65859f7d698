//! Swelling-driven disintegration (SPEC §9): from the ejected tablet on its lower punch, the
//! liquid front moves down from the initial top surface, every particle it has passed swells
//! by the single-particle model at each update interval, and the tablet expands, erodes and
//! breaks up. Runs on either engine; times in the outputs are process times (the swelling
//! clock), the simulation running them `time_scaling` times faster.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::analysis::clusters::contact_clusters;
use crate::analysis::maps::{try_porosity_maps, PorosityMaps};
use crate::analysis::porosity::{voxel_porosity, Region};
use crate::analysis::study::{PoreStudy, TabletState};
use crate::config::{Setup, SwellingSetup};
use crate::engine::control::ControlState;
use crate::engine::cpu::SwellStep;
use crate::engine::gpu::maps::porosity_maps_gpu;
use crate::engine::state::{DIE_WALL, LOWER_PUNCH, UPPER_PUNCH};
use crate::engine::{Device, Engine, SimState, Simulation};
use crate::error::{Error, Result};
use crate::io::series::Series;
use crate::io::vtu::ParticleFrame;
use crate::physics::front::FrontModel;
use crate::physics::geometry::equivalent_radius;
use crate::physics::luding::luding_normal_force;
use crate::physics::swelling::{max_radius, uptake, SwellingMaterial};
use crate::protocol::checkpoint::{Checkpoints, NoCheckpoints, Stage};
use crate::protocol::compaction::stage_volume;
use crate::protocol::progress::Progress;

/// Columns of the swelling time series.
pub const SWELL_COLUMNS: [&str; 16] = [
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
];

/// A wetted particle counts as fully swollen within this fraction of Qmax (SPEC §9).
pub const FULLY_SWOLLEN: f64 = 0.01;

/// Summary of a disintegration run.
#[derive(Debug, Clone, Serialize)]
pub struct SwellSummary {
    /// Tablet height at the start (m), from its top surface (SPEC §9).
    pub initial_height_m: f64,
    pub initial_radius_m: f64,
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
    pub dt_s: f64,
    pub mass_scaling: f64,
    pub time_scaling: f64,
    pub update_interval_s: f64,
    pub front_a_mm: f64,
    pub front_b: f64,
    pub backend: &'static str,
    pub device: String,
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

/// A tablet state kept for `tabletdem analyze` (written under `snapshots/`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Snapshot {
    pub time_s: f64,
    pub pos: Vec<DVec3>,
    pub radius: Vec<f64>,
    pub material: Vec<u32>,
    pub base_z_m: f64,
    pub top_z_m: f64,
    pub radius_m: f64,
    pub front_z_m: Option<f64>,
    pub front_depth_m: f64,
}

impl Snapshot {
    /// The state as the pore study sees it.
    pub fn state(&self) -> TabletState<'_> {
        TabletState {
            time_s: self.time_s,
            centres: &self.pos,
            radii: &self.radius,
            base_z_m: self.base_z_m,
            top_z_m: self.top_z_m,
            radius_m: self.radius_m,
            front_z_m: self.front_z_m,
            front_depth_m: self.front_depth_m,
        }
    }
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

/// Calls `visit(i, j, |Fn|)` for every touching pair i < j of a state, with the normal
/// force from the contact's history (the law evaluated without advancing it).
fn touching_pairs(sim: &Simulation, mut visit: impl FnMut(usize, usize, f64)) {
    let p = &sim.particles;
    let nl = &sim.neighbours;
    if nl.offsets.len() != p.len() + 1 {
        return;
    }
    for i in 0..p.len() {
        for e in nl.of(i) {
            let j = e.partner as usize;
            if j <= i {
                continue;
            }
            let d = (p.pos[j] - p.pos[i]).length();
            let overlap = p.radius[i] + p.radius[j] - d;
            if overlap < 0.0 {
                continue;
            }
            let law = &sim.pairs.pair(p.material[i], p.material[j]).luding;
            let r_star = equivalent_radius(p.radius[i], p.radius[j]);
            let mut h = e.history.normal;
            visit(
                i,
                j,
                luding_normal_force(overlap, r_star, law, &mut h).abs(),
            );
        }
    }
}

/// Contact statistics of a state: mean and largest interparticle normal force (N) over the
/// touching pairs, from each contact's history (the law evaluated without advancing it).
pub fn normal_force_stats(sim: &Simulation) -> (f64, f64) {
    let (mut sum, mut max, mut count) = (0.0, 0.0f64, 0usize);
    touching_pairs(sim, |_, _, f| {
        sum += f;
        max = max.max(f);
        count += 1;
    });
    (if count > 0 { sum / count as f64 } else { 0.0 }, max)
}

/// A ParaView frame of a state at `time_s`; `swelling` (the materials' swelling properties
/// and the water density) gives each particle's uptake Q, which is 1 without it (dry).
pub fn particle_frame(
    sim: &Simulation,
    time_s: f64,
    swelling: Option<(&[SwellingMaterial], f64)>,
) -> ParticleFrame {
    let p = &sim.particles;
    let n = p.len();
    let mut contacts = vec![0u32; n];
    let mut normal_force_n = vec![0.0; n];
    touching_pairs(sim, |i, j, f| {
        contacts[i] += 1;
        contacts[j] += 1;
        normal_force_n[i] += f;
        normal_force_n[j] += f;
    });
    let uptake_q = (0..n)
        .map(|i| {
            swelling.map_or(1.0, |(m, water)| {
                uptake(
                    p.radius[i],
                    p.radius_dry[i],
                    &m[p.material[i] as usize],
                    water,
                )
            })
        })
        .collect();
    ParticleFrame {
        time_s,
        pos: p.pos.clone(),
        radius_m: p.radius.clone(),
        radius_dry_m: p.radius_dry.clone(),
        material: p.material.clone(),
        wetted: p.wetted.clone(),
        uptake_q,
        contacts,
        normal_force_n,
    }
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
    start: Start,
    study: Option<PoreStudy>,
    snapshots: Vec<Snapshot>,
    frames: Vec<ParticleFrame>,
    last_output_t: f64,
    rows: Vec<Vec<f64>>,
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
    top0: f64,
    d_main: f64,
    r_limit: f64,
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
    sim.params.drag_rate_per_s = 0.0;
    for w in &mut sim.particles.wetted {
        *w = false;
    }
    let base = sim.walls[LOWER_PUNCH].position_m;
    let (r0_tablet, h0) = stage_volume(sim, die_r, 2);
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
        top0: base + h0,
        d_main: materials[main].diffusion_m2_per_s,
        r_limit,
    })
}

/// Runs the disintegration protocol from an ejected tablet or a checkpointed state,
/// offering `checkpoints` the state at every output.
pub fn disintegrate_resumable(
    setup: &Setup,
    start: DisintegrationStart,
    device: &Device,
    show_progress: bool,
    checkpoints: &mut dyn Checkpoints,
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
    let (sim, st, mut study, mut snapshots, mut frames, mut last_output_t, mut update) = match start
    {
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
            (sim, st, study, snapshots, frames, 0.0, 0u64)
        }
        DisintegrationStart::Resume(state) => {
            let s = *state;
            series.rows = s.rows;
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
            )
        }
    };
    let Start {
        base,
        r0_tablet,
        h0,
        top0,
        d_main,
        r_limit,
    } = st;
    let skin = sim.params.skin_m;
    let contact_point = sim.params.contact_point;
    let mut engine = Engine::new(device, sim, None, ControlState::default())?;
    engine.set_max_radius(r_limit, skin)?;

    let interval = sw.update_interval_s;
    let updates_total = (sw.end_time_s / interval).ceil() as u64;
    let progress = Progress::new(
        "swelling",
        updates_total * sw.steps_per_update,
        show_progress,
    );
    let end_reason;
    loop {
        let done = engine.advance(sw.steps_per_update)?;
        if done != sw.steps_per_update {
            return Err(Error::Run(format!(
                "the engine stopped after {done} of {} steps",
                sw.steps_per_update
            )));
        }
        update += 1;
        let t = update as f64 * interval;
        let depth = sw.front.depth_m(t);
        engine.swell(&SwellStep {
            materials: &materials,
            water_density_kg_per_m3: water,
            front_z_m: top0 - depth,
            interval_s: interval,
            contact_point,
        })?;
        let at_end = t >= sw.end_time_s - 1e-9 * interval;
        if !(update.is_multiple_of(sw.updates_per_output) || at_end) {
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
        let (radius, height) = stage_volume(sim, die_r, 2);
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
        let all_swollen = wetted
            .iter()
            .all(|&i| q(i) >= (1.0 - FULLY_SWOLLEN) * materials[p.material[i] as usize].q_max);
        let outputs = update / sw.updates_per_output;
        let last = at_end || (depth >= h0 && all_swollen);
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
        // The pore study measured the same two regions at the same voxel size.
        let (porosity, wetted_porosity) = analysed.unwrap_or_else(|| {
            let tablet = Region::Cylinder {
                center_xy: DVec2::ZERO,
                radius_m: radius,
                z0_m: base,
                z1_m: base + height,
            };
            let porosity = voxel_porosity(&p.pos, &p.radius, &tablet, voxel).porosity;
            let wetted_porosity = if base + height - front_z > voxel {
                let slab = Region::Cylinder {
                    center_xy: DVec2::ZERO,
                    radius_m: radius,
                    z0_m: front_z,
                    z1_m: base + height,
                };
                voxel_porosity(&p.pos, &p.radius, &slab, voxel).porosity
            } else {
                f64::NAN
            };
            (porosity, wetted_porosity)
        });
        let wanted = vtu
            .vtu_times_s
            .iter()
            .any(|&w| w > 0.0 && t >= w - 1e-9 * interval && last_output_t < w - 1e-9 * interval);
        if vtu.vtu && !vtu.vtu_times_s.is_empty() && (wanted || last) {
            frames.push(particle_frame(sim, t, swelling_props));
        }
        last_output_t = t;
        let (mean_f, max_f) = normal_force_stats(sim);
        let clusters = contact_clusters(p, &sim.neighbours);
        let largest_mass = clusters.largest().map_or(0.0, |big| {
            (0..p.len())
                .filter(|&i| clusters.label[i] == big)
                .map(|i| p.mass[i])
                .sum::<f64>()
        });
        let total_mass: f64 = p.mass.iter().sum();
        let eroded = 1.0 - largest_mass / total_mass;
        series.push(vec![
            t,
            (update * sw.steps_per_update) as f64 * sw.dt_s,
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
            eroded,
            clusters.sizes.len() as f64,
            radius,
        ]);
        progress.update(update * sw.steps_per_update, || {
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
        if last {
            end_reason = "front crossed the tablet and every wetted particle is swollen";
            break;
        }
        if checkpoints.due() {
            let state = DisintegrationState {
                sim: engine.sync()?.state(),
                update,
                start: st,
                study: study.clone(),
                snapshots: snapshots.clone(),
                frames: frames.clone(),
                last_output_t,
                rows: series.rows.clone(),
            };
            checkpoints.save(Stage::Disintegration(Box::new(state)))?;
        }
    }
    progress.finish();
    let sim = engine.into_simulation()?;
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
        .find(|r| 1.0 - r[13] < sw.breakup_cluster_fraction)
        .map(|r| r[0]);
    let last = series.rows.last().cloned().unwrap_or_default();
    let summary = SwellSummary {
        initial_height_m: h0,
        initial_radius_m: r0_tablet,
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
        simulated_time_s: (update * sw.steps_per_update) as f64 * sw.dt_s,
        steps: update * sw.steps_per_update,
        dt_s: sw.dt_s,
        mass_scaling: sw.mass_scaling,
        time_scaling: sw.time_scaling,
        update_interval_s: interval,
        front_a_mm: sw.front.a_mm,
        front_b: sw.front.b,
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
