//! Die compaction (SPEC §7): the upper punch moves down with a sinusoidal (or constant)
//! speed profile, turns when its pressure reaches the target (force control, checked every
//! step), retracts with the mirrored profile until it loses contact; then the die wall is
//! removed and the tablet relaxes on the lower punch.

use std::f64::consts::PI;

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::analysis::clusters::contact_clusters;
use crate::analysis::envelope::half_density_envelope;
use crate::analysis::height::{radial_extent_quantile, top_surface_height};
use crate::analysis::porosity::{voxel_porosity, Region};
use crate::config::{Setup, SpeedProfile};
use crate::engine::control::{self, ControlState, Event, PunchControl};
pub use crate::engine::control::{PunchProfile, SPEED_FLOOR_FRACTION};
use crate::engine::state::{die_walls, Particles, DIE_WALL, LOWER_PUNCH, UPPER_PUNCH};
use crate::engine::{Device, Engine, SimState, Simulation};
use crate::error::{Error, Result};
use crate::io::series::Series;
use crate::io::vtu::ParticleFrame;
use crate::protocol::checkpoint::{Checkpoints, NoCheckpoints};
use crate::protocol::frames::particle_frame;
use crate::protocol::progress::Progress;

/// Quantile of ρ + r used as the tablet radius out of the die (SPEC §13).
pub const RADIUS_QUANTILE: f64 = 0.99;
/// The top surface is averaged over cells within this fraction of the die radius (SPEC §9),
/// for every volume definition: a fixed area, so the height does not jump when the measured
/// tablet radius moves the edge of the averaging area across a cell.
pub const HEIGHT_AXIS_FRACTION: f64 = 0.5;

/// Phase of the compaction protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    Loading = 0,
    Unloading = 1,
    Ejection = 2,
}

/// Porosity with the volume it refers to.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StagePorosity {
    pub porosity: f64,
    /// Porosity of the core: inner 80% of the radius and of the height.
    pub core_porosity: f64,
    pub height_m: f64,
    pub radius_m: f64,
    /// How the volume was measured.
    pub volume: String,
    /// The same state measured in its half-density envelope (`analysis::envelope`): robust
    /// to the few edge spheres that move the top surface and the r99 radius; `None` if not
    /// measurable.
    pub half_density: Option<EnvelopePorosity>,
}

/// Porosity in the half-density envelope and the envelope's dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvelopePorosity {
    pub porosity: f64,
    pub height_m: f64,
    pub radius_m: f64,
}

/// The half-density envelope of `pos`, `radius` on the punch face at `base_z_m` and the
/// porosity in it.
pub fn envelope_porosity(
    pos: &[DVec3],
    radius: &[f64],
    base_z_m: f64,
    voxel_m: f64,
) -> Option<EnvelopePorosity> {
    let e = half_density_envelope(pos, radius, base_z_m, voxel_m)?;
    let region = Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: e.radius_m,
        z0_m: base_z_m,
        z1_m: base_z_m + e.height_m,
    };
    Some(EnvelopePorosity {
        porosity: voxel_porosity(pos, radius, &region, voxel_m).porosity,
        height_m: e.height_m,
        radius_m: e.radius_m,
    })
}

/// Summary of a compaction (SPEC §7).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompactionSummary {
    pub peak_pressure_mpa: f64,
    pub target_pressure_mpa: f64,
    pub time_at_peak_s: f64,
    pub at_peak: StagePorosity,
    pub after_unloading: StagePorosity,
    pub after_ejection: StagePorosity,
    pub tablet_height_m: f64,
    pub tablet_radius_m: f64,
    /// H_s: the spheres' volume spread over the die cross-section (overlaps counted twice).
    /// `tablet_height_m` / H_s is what `formulation.tablet` needs to size another tablet of
    /// this formulation and pressure.
    pub dense_height_m: f64,
    pub steps: u64,
    /// Neighbour-list builds over the run.
    pub neighbour_builds: u64,
    pub simulated_time_s: f64,
    pub dt_s: f64,
    pub mass_scaling: f64,
    pub time_scaling: f64,
    pub punch_profile: SpeedProfile,
    pub mean_punch_speed_m_per_s: f64,
    pub ejection_settled: bool,
    /// The engine that ran it (`cpu` or `gpu`) and its description.
    pub backend: String,
    pub device: String,
}

/// Result of a compaction: the time series, the summary and the final state.
pub struct CompactionOutcome {
    pub series: Series,
    pub summary: CompactionSummary,
    pub sim: Simulation,
    /// ParaView frames (with `output.vtu`): the loose packing, the peak, after unloading,
    /// after ejection.
    pub frames: Vec<ParticleFrame>,
}

/// Columns of the compaction time series.
pub const COLUMNS: [&str; 16] = [
    "t_s",
    "phase",
    "lower_punch_z_m",
    "upper_punch_z_m",
    "upper_punch_force_n",
    "lower_punch_force_n",
    "die_radial_force_n",
    "pressure_mpa",
    "porosity",
    "volume_definition",
    "coordination",
    "mean_overlap_ratio",
    "max_overlap_ratio",
    "kinetic_energy_j",
    "contacts",
    "upper_punch_contacts",
];

/// Meaning of the `volume_definition` codes, written into the CSV header.
pub const VOLUME_DEFINITIONS: [&str; 3] = [
    "0 = die cross-section between the punches",
    "1 = die cross-section up to the measured top surface (punch out of contact)",
    "2 = cylinder of the 99th-percentile radius up to the measured top surface (die removed)",
];

/// Radius and height of the volume of a definition (see [`VOLUME_DEFINITIONS`]); with
/// definition 2, the measured dimensions of a tablet out of the die.
pub fn stage_volume(sim: &Simulation, die_radius_m: f64, definition: usize) -> (f64, f64) {
    let p = &sim.particles;
    let base = sim.walls[LOWER_PUNCH].position_m;
    let mean_d = 2.0 * p.radius.iter().sum::<f64>() / p.len().max(1) as f64;
    let radius = if definition == 2 {
        radial_extent_quantile(&p.pos, &p.radius, DVec2::ZERO, RADIUS_QUANTILE)
    } else {
        die_radius_m
    };
    let height = if definition == 0 {
        sim.walls[UPPER_PUNCH].position_m - base
    } else {
        // SPEC §9: the top surface of the largest contact cluster (knocked-off spheres and
        // bouncing ones are not the tablet's surface).
        let member = contact_clusters(p, &sim.neighbours).largest_mask();
        let (pos, radius): (Vec<_>, Vec<_>) = (0..p.len())
            .filter(|&i| member[i])
            .map(|i| (p.pos[i], p.radius[i]))
            .unzip();
        measured_top_height(&pos, &radius, base, die_radius_m, mean_d)
    };
    (radius, height)
}

/// SPEC §9's tablet height of the spheres `pos`, `radius` above `base_z_m`: the mean over
/// cells of two `mean_diameter_m` within [`HEIGHT_AXIS_FRACTION`] of the die radius of the
/// highest z + r per cell. No measurable top surface (the tablet fell apart) is an unknown
/// height, NaN, not zero, so a porosity reads NaN rather than a false 0.
pub fn measured_top_height(
    pos: &[DVec3],
    radius: &[f64],
    base_z_m: f64,
    die_radius_m: f64,
    mean_diameter_m: f64,
) -> f64 {
    top_surface_height(
        pos,
        radius,
        DVec2::ZERO,
        HEIGHT_AXIS_FRACTION * die_radius_m,
        2.0 * mean_diameter_m,
        base_z_m,
    )
    .unwrap_or(f64::NAN)
}

/// Region of a volume: the fraction `f` of its radius and the middle fraction `f` of its
/// height.
fn stage_region(sim: &Simulation, radius: f64, height: f64, f: f64) -> Region {
    let base = sim.walls[LOWER_PUNCH].position_m;
    Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: f * radius,
        z0_m: base + 0.5 * (1.0 - f) * height,
        z1_m: base + (1.0 - 0.5 * (1.0 - f)) * height,
    }
}

/// Porosity of the whole volume of a definition, for the time series.
fn series_porosity(sim: &Simulation, die_radius_m: f64, definition: usize, voxel_m: f64) -> f64 {
    let p = &sim.particles;
    let (radius, height) = stage_volume(sim, die_radius_m, definition);
    let region = stage_region(sim, radius, height, 1.0);
    voxel_porosity(&p.pos, &p.radius, &region, voxel_m).porosity
}

/// Porosity of the whole volume and of its core for a volume definition (see
/// [`VOLUME_DEFINITIONS`]).
pub fn stage_porosity(
    sim: &Simulation,
    die_radius_m: f64,
    definition: usize,
    voxel_m: f64,
) -> StagePorosity {
    let p = &sim.particles;
    let (radius, height) = stage_volume(sim, die_radius_m, definition);
    let region = |f: f64| stage_region(sim, radius, height, f);
    StagePorosity {
        porosity: voxel_porosity(&p.pos, &p.radius, &region(1.0), voxel_m).porosity,
        core_porosity: voxel_porosity(&p.pos, &p.radius, &region(0.8), voxel_m).porosity,
        height_m: height,
        radius_m: radius,
        volume: [
            "between punches",
            "in die, measured top",
            "out of die, measured top and r99",
        ][definition]
            .to_string(),
        half_density: envelope_porosity(
            &p.pos,
            &p.radius,
            sim.walls[LOWER_PUNCH].position_m,
            voxel_m,
        ),
    }
}

/// Runs the compaction protocol on a loose packing.
pub fn compact(
    setup: &Setup,
    packing: Particles,
    device: &Device,
    show_progress: bool,
) -> Result<CompactionOutcome> {
    compact_resumable(
        setup,
        CompactionStart::Packing(Box::new(packing)),
        device,
        show_progress,
        &mut NoCheckpoints,
    )
}

/// Runs the compaction protocol from a packing or a checkpointed state, offering
/// `checkpoints` the state at every output.
pub fn compact_resumable(
    setup: &Setup,
    start: CompactionStart,
    device: &Device,
    show_progress: bool,
    checkpoints: &mut dyn Checkpoints<CompactionState>,
) -> Result<CompactionOutcome> {
    crate::stop::test_signal_at("compaction");
    match run_protocol(setup, start, device, show_progress, false, checkpoints)? {
        Ended::Ejected(o) => Ok(*o),
        Ended::AtPeak(_) => unreachable!("the full protocol ends after ejection"),
    }
}

/// Loads a loose packing until the punch reaches the target pressure and returns the
/// simulation at that moment (punch in contact, its speed set to zero): a dense in-die
/// state, e.g. for benchmarks.
pub fn load_to_target(
    setup: &Setup,
    packing: Particles,
    device: &Device,
    show_progress: bool,
) -> Result<Simulation> {
    let start = CompactionStart::Packing(Box::new(packing));
    match run_protocol(
        setup,
        start,
        device,
        show_progress,
        true,
        &mut NoCheckpoints,
    )? {
        Ended::AtPeak(mut sim) => {
            sim.walls[UPPER_PUNCH].velocity_m_per_s = 0.0;
            Ok(*sim)
        }
        Ended::Ejected(_) => unreachable!("stops at the peak"),
    }
}

/// Where the protocol stopped.
enum Ended {
    AtPeak(Box<Simulation>),
    Ejected(Box<CompactionOutcome>),
}

/// One tablet's compaction protocol as a state machine, so that one engine or a batch of
/// tablets in one GPU engine ([`compact_batch`]) drives it the same way: the host loop
/// advances the engine to the next output or event and hands the protocol the synced
/// state; the protocol says how the engine must react and records the time series.
struct Protocol<'s> {
    setup: &'s Setup,
    punch: PunchControl,
    output_every: u64,
    /// Steps between two checks of the ejection's end ([`EJECTION_CHECK_S`]).
    check_every: u64,
    series: Series,
    phase: Phase,
    ejection_start: f64,
    at_peak: Option<(f64, StagePorosity)>,
    after_unloading: Option<StagePorosity>,
    /// Whether the ejected tablet settled before the ejection's time was up.
    settled: bool,
    /// ParaView frames so far (with `output.vtu`).
    frames: Vec<ParticleFrame>,
    progress: Progress,
}

/// A compaction protocol's state at an output step: everything it needs to go on exactly
/// as it would have (`tabletdem resume`, [`crate::protocol::checkpoint`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompactionState {
    pub sim: SimState,
    pub control: ControlState,
    punch: PunchControl,
    rows: Vec<Vec<f64>>,
    phase: Phase,
    ejection_start: f64,
    at_peak: Option<(f64, StagePorosity)>,
    after_unloading: Option<StagePorosity>,
    settled: bool,
    frames: Vec<ParticleFrame>,
}

impl CompactionState {
    /// The time series so far.
    pub fn series(&self) -> Series {
        let mut s = Series::new(&COLUMNS);
        s.rows.clone_from(&self.rows);
        s
    }
}

/// Where a compaction starts: a loose packing, or a checkpointed state.
pub enum CompactionStart {
    Packing(Box<Particles>),
    Resume(Box<CompactionState>),
}

/// How the engine reacts to an event the protocol has seen.
struct Reaction {
    /// The control state to continue with (the event cleared).
    control: ControlState,
    /// Remove the upper punch and the die wall (ejection).
    eject: bool,
}

/// The walls after ejection: the upper punch and the die wall removed at once.
fn eject(w: &mut crate::engine::state::Walls) {
    w[UPPER_PUNCH].enabled = false;
    w[UPPER_PUNCH].velocity_m_per_s = 0.0;
    w[DIE_WALL].enabled = false;
}

impl<'s> Protocol<'s> {
    /// The protocol for `packing` and the simulation it starts from (upper punch on the
    /// packing's top, under force control).
    fn prepare(
        setup: &'s Setup,
        packing: Particles,
        show_progress: bool,
    ) -> Result<(Protocol<'s>, Simulation)> {
        let cfg = &setup.config;
        let die_r = cfg.die.radius_m;
        let area = PI * die_r * die_r;
        let dt = cfg.numerics.dt_s;
        let r_min = packing.radius.iter().copied().fold(f64::INFINITY, f64::min);
        let top = packing.top_m();
        // The planned stroke ends below the height of the sphere volume spread over the
        // die (overlaps let the punch pass it); the force control turns the punch before
        // the end.
        let stroke_end =
            cfg.compaction.stroke_end_over_dense_height * packing.sphere_volume_m3() / area;
        if top <= stroke_end {
            return Err(Error::Run(format!(
                "packing top {top:e} m is not above the planned stroke end {stroke_end:e} m"
            )));
        }
        let profile = PunchProfile {
            kind: cfg.compaction.profile,
            mean_speed_m_per_s: cfg.compaction.mean_speed_m_per_s,
            stroke_time_s: (top - stroke_end) / cfg.compaction.mean_speed_m_per_s,
        };
        let punch = PunchControl {
            profile,
            area_m2: area,
            target_pa: cfg.compaction.target_pressure_mpa * 1e6,
            stroke_end_m: stroke_end,
        };
        let mut walls = die_walls(die_r, top);
        walls[UPPER_PUNCH].enabled = true;
        let params = crate::protocol::sim_params(setup, r_min);
        walls[UPPER_PUNCH].velocity_m_per_s = ControlState::loading(0).punch_velocity(&punch, dt);
        let sim = Simulation::new(packing, walls, setup.pairs.clone(), params);
        let mut protocol = Protocol::new(setup, punch, show_progress);
        protocol.frame(&sim);
        Ok((protocol, sim))
    }

    /// The protocol of `punch` at the start of loading, nothing recorded yet.
    fn new(setup: &'s Setup, punch: PunchControl, show_progress: bool) -> Protocol<'s> {
        let cfg = &setup.config;
        let dt = cfg.numerics.dt_s;
        let estimate = (punch.profile.stroke_time_s * 1.3 / dt) as u64
            + (cfg.compaction.ejection_min_time_s / dt) as u64;
        Protocol {
            setup,
            punch,
            output_every: ((cfg.numerics.output_interval_s / dt).round() as u64).max(1),
            check_every: ((EJECTION_CHECK_S / dt).round() as u64).max(1),
            series: Series::new(&COLUMNS),
            phase: Phase::Loading,
            ejection_start: 0.0,
            at_peak: None,
            after_unloading: None,
            settled: false,
            frames: Vec::new(),
            progress: Progress::new("compaction", estimate, show_progress),
        }
    }

    /// The protocol of a checkpointed state, the simulation and the control state it
    /// continues from.
    fn resume(
        setup: &'s Setup,
        state: CompactionState,
        show_progress: bool,
    ) -> (Protocol<'s>, Simulation, ControlState) {
        let mut protocol = Protocol::new(setup, state.punch, show_progress);
        protocol.series.rows = state.rows;
        protocol.phase = state.phase;
        protocol.ejection_start = state.ejection_start;
        protocol.at_peak = state.at_peak;
        protocol.after_unloading = state.after_unloading;
        protocol.settled = state.settled;
        protocol.frames = state.frames;
        let sim = Simulation::from_state(state.sim, setup.pairs.clone());
        (protocol, sim, state.control)
    }

    /// The state to checkpoint, with the engine's `sim` and `control`.
    fn state(&self, sim: &Simulation, control: &ControlState) -> CompactionState {
        CompactionState {
            sim: sim.state(),
            control: *control,
            punch: self.punch,
            rows: self.series.rows.clone(),
            phase: self.phase,
            ejection_start: self.ejection_start,
            at_peak: self.at_peak.clone(),
            after_unloading: self.after_unloading.clone(),
            settled: self.settled,
            frames: self.frames.clone(),
        }
    }

    /// Keeps a ParaView frame of `sim` (with `output.vtu`; the particles are dry).
    fn frame(&mut self, sim: &Simulation) {
        if self.setup.config.output.vtu {
            self.frames.push(particle_frame(sim, sim.time_s, None));
        }
    }

    /// Steps to advance from step `step` to the next output or, in the ejection, the next
    /// check of its end, whichever comes first.
    fn steps_to_next(&self, step: u64) -> u64 {
        let to_output = self.output_every - step % self.output_every;
        if self.phase == Phase::Ejection {
            to_output.min(self.check_every - step % self.check_every)
        } else {
            to_output
        }
    }

    /// Whether the ejection's end is checked at `step` (every [`EJECTION_CHECK_S`] of
    /// simulated time from t = 0, whatever the output interval).
    fn is_check(&self, step: u64) -> bool {
        self.phase == Phase::Ejection && step.is_multiple_of(self.check_every)
    }

    /// Whether the ejected tablet of `sim` has settled (or the ejection's time is up): the
    /// protocol is over. Asked at the checks only ([`Protocol::is_check`]), so that where
    /// the ejection ends does not depend on the output interval.
    fn ejection_over(&mut self, sim: &Simulation) -> bool {
        let cfg = &self.setup.config;
        let t_ej = sim.time_s - self.ejection_start;
        self.settled = t_ej >= cfg.compaction.ejection_min_time_s
            && sim.diagnostics().p99_speed_m_per_s < cfg.compaction.settled_speed_m_per_s;
        self.settled || t_ej >= cfg.compaction.ejection_max_time_s
    }

    /// Whether `step` is an output step.
    fn is_output(&self, step: u64) -> bool {
        step.is_multiple_of(self.output_every)
    }

    /// Reacts to the event in `c`, raised at the step of `sim` (the step is recorded
    /// after). Loading that ends at the stroke end without the target is an error.
    fn on_event(&mut self, c: &ControlState, sim: &Simulation) -> Result<Reaction> {
        let cfg = &self.setup.config;
        let (die_r, voxel) = (cfg.die.radius_m, cfg.numerics.porosity_voxel_m);
        match c.event {
            Some(Event::TargetReached) => {
                self.at_peak = Some((sim.time_s, stage_porosity(sim, die_r, 0, voxel)));
                self.phase = Phase::Unloading;
                self.frame(sim);
                Ok(Reaction {
                    control: ControlState { event: None, ..*c },
                    eject: false,
                })
            }
            Some(Event::StrokeEnd) => Err(Error::Run(format!(
                "target pressure {} MPa not reached by the end of the planned stroke \
                 (compaction.stroke_end_over_dense_height = {}): {:.1} MPa there",
                cfg.compaction.target_pressure_mpa,
                cfg.compaction.stroke_end_over_dense_height,
                c.pressure_pa / 1e6
            ))),
            Some(Event::LostContact) => {
                crate::stop::test_signal_at("ejection");
                self.after_unloading = Some(stage_porosity(sim, die_r, 1, voxel));
                self.phase = Phase::Ejection;
                self.frame(sim);
                self.ejection_start = c.step as f64 * cfg.numerics.dt_s;
                Ok(Reaction {
                    control: ControlState {
                        event: None,
                        phase: control::Phase::Free,
                        phase_start: c.step,
                        ..*c
                    },
                    eject: true,
                })
            }
            None => Ok(Reaction {
                control: *c,
                eject: false,
            }),
        }
    }

    /// Records one row of the time series from `sim`.
    fn record(&mut self, sim: &Simulation) -> Result<()> {
        let cfg = &self.setup.config;
        let (die_r, voxel) = (cfg.die.radius_m, cfg.numerics.porosity_voxel_m);
        if let Some(why) = sim.blow_up(die_r) {
            return Err(Error::Run(format!(
                "blow-up at t = {:e} s (step {}, compaction {:?}): {why}",
                sim.time_s, sim.steps, self.phase
            )));
        }
        let d = sim.diagnostics();
        let w = &sim.wall_totals;
        let pressure = w.force[UPPER_PUNCH].z / self.punch.area_m2;
        let definition = match self.phase {
            Phase::Loading => 0,
            Phase::Unloading if w.contacts[UPPER_PUNCH] > 0 => 0,
            Phase::Unloading => 1,
            Phase::Ejection => 2,
        };
        let porosity = series_porosity(sim, die_r, definition, voxel);
        self.series.push(vec![
            sim.time_s,
            self.phase as u8 as f64,
            sim.walls[LOWER_PUNCH].position_m,
            sim.walls[UPPER_PUNCH].position_m,
            w.force[UPPER_PUNCH].z,
            -w.force[LOWER_PUNCH].z,
            w.die_radial_n,
            pressure / 1e6,
            porosity,
            definition as f64,
            d.coordination,
            d.mean_overlap_ratio,
            d.max_overlap_ratio,
            d.kinetic_energy_j,
            d.contacts as f64,
            w.contacts[UPPER_PUNCH] as f64,
        ]);
        let phase = self.phase;
        self.progress.update(sim.steps, || {
            format!(
                "{phase:?} t = {:.3e} s, {:.1} MPa, porosity {porosity:.3}",
                sim.time_s,
                pressure / 1e6
            )
        });
        Ok(())
    }

    /// The outcome from the final state; `peak_pressure_pa` from the control stage.
    fn finish(
        mut self,
        sim: Simulation,
        peak_pressure_pa: f64,
        device: &Device,
    ) -> CompactionOutcome {
        self.progress.finish();
        self.frame(&sim);
        let cfg = &self.setup.config;
        let after_ejection =
            stage_porosity(&sim, cfg.die.radius_m, 2, cfg.numerics.porosity_voxel_m);
        let (time_at_peak, at_peak) = self.at_peak.expect("loading ends at the peak");
        let summary = CompactionSummary {
            peak_pressure_mpa: peak_pressure_pa / 1e6,
            target_pressure_mpa: cfg.compaction.target_pressure_mpa,
            time_at_peak_s: time_at_peak,
            at_peak,
            after_unloading: self
                .after_unloading
                .expect("unloading ends before ejection"),
            tablet_height_m: after_ejection.height_m,
            tablet_radius_m: after_ejection.radius_m,
            dense_height_m: sim.particles.sphere_volume_m3()
                / (std::f64::consts::PI * cfg.die.radius_m.powi(2)),
            after_ejection,
            steps: sim.steps,
            neighbour_builds: sim.neighbours.builds,
            simulated_time_s: sim.time_s,
            dt_s: cfg.numerics.dt_s,
            mass_scaling: cfg.numerics.mass_scaling,
            time_scaling: cfg.numerics.time_scaling,
            punch_profile: cfg.compaction.profile,
            mean_punch_speed_m_per_s: cfg.compaction.mean_speed_m_per_s,
            ejection_settled: self.settled,
            backend: device.kind().to_string(),
            device: device.describe(),
        };
        CompactionOutcome {
            series: self.series,
            summary,
            sim,
            frames: self.frames,
        }
    }
}

/// The ejection's end (settled, or its time up) is checked every this much simulated time,
/// counted from t = 0 — the default output interval — whatever `numerics.output_interval_s`
/// is: the ejected tablet does not depend on how often the run writes a row.
pub const EJECTION_CHECK_S: f64 = 2e-5;

fn run_protocol(
    setup: &Setup,
    start: CompactionStart,
    device: &Device,
    show_progress: bool,
    stop_at_peak: bool,
    checkpoints: &mut dyn Checkpoints<CompactionState>,
) -> Result<Ended> {
    let (mut protocol, sim, control) = match start {
        CompactionStart::Packing(packing) => {
            let (p, s) = Protocol::prepare(setup, *packing, show_progress)?;
            (p, s, ControlState::loading(0))
        }
        CompactionStart::Resume(state) => Protocol::resume(setup, *state, show_progress),
    };
    let mut engine = Engine::new(device, sim, Some(protocol.punch), control)?;
    loop {
        let step = engine.control().step;
        engine.advance(protocol.steps_to_next(step))?;
        let c = *engine.control();
        let mut record = protocol.is_output(c.step);
        let check = protocol.is_check(c.step);
        if c.event.is_some() {
            if stop_at_peak && c.event == Some(Event::TargetReached) {
                protocol.progress.finish();
                let mut sim = engine.into_simulation()?;
                sim.walls[UPPER_PUNCH].velocity_m_per_s = 0.0;
                return Ok(Ended::AtPeak(Box::new(sim)));
            }
            let reaction = protocol.on_event(&c, engine.sync()?)?;
            if reaction.eject {
                engine.set_walls(eject)?;
            }
            engine.set_control(reaction.control);
            record = true;
        }
        if record {
            protocol.record(engine.sync()?)?;
        }
        if check && protocol.ejection_over(engine.sync()?) {
            if !record {
                // The ejection ends here: its last row, output time or not.
                protocol.record(engine.sync()?)?;
            }
            break;
        }
        if record && checkpoints.due() {
            let control = *engine.control();
            let state = protocol.state(engine.sync()?, &control);
            checkpoints.save(state)?;
        }
    }
    let peak_pressure_pa = engine.control().peak_pressure_pa;
    let sim = engine.into_simulation()?;
    Ok(Ended::Ejected(Box::new(protocol.finish(
        sim,
        peak_pressure_pa,
        device,
    ))))
}

/// Compacts several tablets (the same protocol, each with its own setup and packing):
/// on the CPU engine in parallel, one engine per tablet; on a GPU as one batch in one
/// engine (SPEC §11), each tablet with its own walls, parameters and outputs. The setups
/// must share every stage parameter but the contact parameters and the compaction
/// target (dt, mass scaling, damping, skin, output interval, …). A tablet whose
/// protocol fails (e.g. the target is not reached by the stroke end) gets its error; the
/// others go on. Each result equals the tablet compacted alone by [`compact`] — exactly
/// on the CPU, within the GPU engine's determinism on a GPU.
pub fn compact_batch(
    setups: &[&Setup],
    packings: Vec<Particles>,
    device: &Device,
) -> Result<Vec<Result<CompactionOutcome>>> {
    use rayon::prelude::*;
    if setups.len() != packings.len() {
        return Err(Error::Run(format!(
            "a batch of {} setups got {} packings",
            setups.len(),
            packings.len()
        )));
    }
    match device {
        Device::Cpu => Ok(setups
            .par_iter()
            .zip(packings)
            .map(|(s, p)| compact(s, p, device, false))
            .collect()),
        Device::Gpu(gpu) => compact_gpu_batch(gpu, setups, packings, device),
    }
}

/// The GPU batch of [`compact_batch`]: every tablet's protocol is driven from the one
/// host loop; an event of any tablet halts the batch at its step, so each protocol sees
/// its events exactly where it would alone.
fn compact_gpu_batch(
    gpu: &crate::engine::gpu::Gpu,
    setups: &[&Setup],
    packings: Vec<Particles>,
    device: &Device,
) -> Result<Vec<Result<CompactionOutcome>>> {
    use crate::engine::gpu::GpuSimulation;
    let n = setups.len();
    let mut results: Vec<Option<Result<CompactionOutcome>>> = (0..n).map(|_| None).collect();
    let mut protocols: Vec<Option<Protocol>> = Vec::with_capacity(n);
    let mut sims = Vec::with_capacity(n);
    let mut output_every = 0;
    let mut check_every = 1;
    for (t, (setup, packing)) in setups.iter().zip(packings).enumerate() {
        let (p, s) = Protocol::prepare(setup, packing, false)?;
        if t == 0 {
            output_every = p.output_every;
            check_every = p.check_every;
        } else if p.output_every != output_every || p.check_every != check_every {
            return Err(Error::Run(format!(
                "tablet {t} of a GPU batch records every {} steps, tablet 0 every \
                 {output_every}: batch members share dt and the output interval",
                p.output_every
            )));
        }
        protocols.push(Some(p));
        sims.push(s);
    }
    let punches: Vec<_> = protocols
        .iter()
        .map(|p| p.as_ref().map(|p| p.punch))
        .collect();
    let controls = vec![ControlState::loading(0); n];
    let mut engine = GpuSimulation::upload_batch(gpu, &sims, &punches, &controls)?;
    // A tablet that is done stays in the buffers (its particles keep moving, touching
    // nothing of the others) with its punch stopped.
    let stop = |engine: &mut GpuSimulation, t: usize| {
        let c = engine.tablet_control(t);
        engine.set_tablet_control(
            gpu,
            t,
            &ControlState {
                event: None,
                phase: control::Phase::Free,
                phase_start: c.step,
                ..c
            },
        );
    };
    while protocols.iter().any(Option::is_some) {
        let step = engine.tablet_control(0).step;
        let ejecting = protocols
            .iter()
            .flatten()
            .any(|p| p.phase == Phase::Ejection);
        let to_output = output_every - step % output_every;
        let to_next = if ejecting {
            to_output.min(check_every - step % check_every)
        } else {
            to_output
        };
        engine.advance(gpu, to_next)?;
        let step = engine.tablet_control(0).step;
        let output = step.is_multiple_of(output_every);
        let check = ejecting && step.is_multiple_of(check_every);
        let events: Vec<usize> = (0..n)
            .filter(|&t| protocols[t].is_some() && engine.tablet_control(t).event.is_some())
            .collect();
        if !output && !check && events.is_empty() {
            continue;
        }
        engine.download_tablets(gpu, &mut sims)?;
        for t in 0..n {
            let Some(protocol) = protocols[t].as_mut() else {
                continue;
            };
            let event = events.contains(&t);
            let checked = protocol.is_check(step);
            if !output && !event && !checked {
                continue;
            }
            let c = engine.tablet_control(t);
            let outcome = if event {
                protocol.on_event(&c, &sims[t]).map(|reaction| {
                    if reaction.eject {
                        eject(&mut sims[t].walls);
                        engine.set_tablet_walls(gpu, t, &sims[t].walls);
                    }
                    engine.set_tablet_control(gpu, t, &reaction.control);
                })
            } else {
                Ok(())
            };
            let over = outcome.and_then(|()| {
                let over = checked && protocol.ejection_over(&sims[t]);
                if output || event || over {
                    protocol.record(&sims[t])?;
                }
                Ok(over)
            });
            match over {
                Ok(false) => {}
                Ok(true) => {
                    let protocol = protocols[t].take().expect("present");
                    let peak = engine.tablet_control(t).peak_pressure_pa;
                    results[t] = Some(Ok(protocol.finish(sims[t].clone(), peak, device)));
                    stop(&mut engine, t);
                }
                Err(Error::Run(why)) => {
                    protocols[t] = None;
                    results[t] = Some(Err(Error::Run(why)));
                    stop(&mut engine, t);
                }
                Err(e) => return Err(e),
            }
        }
    }
    Ok(results
        .into_iter()
        .map(|r| r.expect("every tablet ends with a result"))
        .collect())
}
