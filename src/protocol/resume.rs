//! Checkpoints of a run (SPEC §12) and what `tabletdem resume` reads back.
//!
//! A run offers its state to a [`Checkpoints`] at every output of the compaction and of the
//! disintegration. The run's [`Checkpointer`] writes one when its wall-clock interval has
//! passed, every `output.checkpoint_every_outputs` outputs, and when SIGINT or SIGTERM
//! asked the run to stop (then it stops with [`Error::Interrupted`]). Each checkpoint is
//! the whole state: particles, the CSR neighbour list with its contact histories, wall
//! histories, walls, the protocol's phase, its records so far and the control stage's
//! state, the scalings (the config), the packing report and, in the disintegration, the
//! compaction's summary and the pore study so far. It goes through the container of
//! [`crate::io::checkpoint`] (versioned, checksummed, temp file + rename) into
//! `RUN/checkpoints/`, the newest two kept. Writing one also rewrites the running stage's
//! CSV with every row so far, atomically.
//!
//! The packing stage is not checkpointed: it runs before the output directory exists, and
//! a run stopped there has nothing to resume (rerun it: the packing is seeded).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::config::Setup;
use crate::error::{Error, Result};
use crate::io::checkpoint;
use crate::protocol::checkpoint::{stop_requested, Checkpoints};
use crate::protocol::compaction::{CompactionState, CompactionSummary};
use crate::protocol::disintegration::DisintegrationState;
use crate::protocol::packing::PackingReport;
use crate::protocol::summary::Stages;

/// Subdirectory of a run that holds its checkpoints.
pub const DIR: &str = "checkpoints";
/// Checkpoints kept.
pub const KEEP: usize = 2;

/// The running stage's state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Stage {
    Compaction(Box<CompactionState>),
    Disintegration(Box<DisintegrationState>),
}

/// A checkpoint file's content.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunCheckpoint {
    /// The tabletdem that wrote it; resume refuses another (the state layout and the
    /// numerics may differ).
    pub tabletdem_version: String,
    /// Number of the checkpoint in its run (1, 2, …).
    pub seq: u64,
    /// The run's config as TOML (the run's `config.toml`).
    pub config_toml: String,
    pub stages: Stages,
    pub packing: PackingReport,
    /// The compaction's summary once it is done (`None` while compacting, or in a
    /// `swell --from` run).
    pub compaction: Option<CompactionSummary>,
    pub stage: Stage,
}

impl RunCheckpoint {
    /// Simulated (compaction) or process (disintegration) time of the state (s).
    pub fn time_s(&self, setup: &Setup) -> f64 {
        match &self.stage {
            Stage::Compaction(c) => c.sim.time_s,
            Stage::Disintegration(d) => d.process_time_s(setup),
        }
    }

    /// Checks that the state is one tabletdem can step: consistent array lengths, a
    /// well-formed neighbour list, materials in range, finite numbers. A checkpoint that
    /// decodes but fails this was written by something else, or corrupted in a way the
    /// checksum was recomputed over.
    pub fn check(&self, setup: &Setup, origin: &str) -> Result<()> {
        let bad = |message: String| Error::Checkpoint {
            path: origin.to_string(),
            message,
        };
        let sim = match &self.stage {
            Stage::Compaction(c) => &c.sim,
            Stage::Disintegration(d) => &d.sim,
        };
        let p = &sim.particles;
        let n = p.pos.len();
        if n != self.packing.particles {
            return Err(bad(format!(
                "{n} particles, the run's packing has {}",
                self.packing.particles
            )));
        }
        let lengths = [
            ("id", p.id.len()),
            ("vel", p.vel.len()),
            ("omega", p.omega.len()),
            ("radius", p.radius.len()),
            ("radius_dry", p.radius_dry.len()),
            ("mass", p.mass.len()),
            ("inertia", p.inertia.len()),
            ("material", p.material.len()),
            ("wetted", p.wetted.len()),
            ("wall_history", sim.wall_history.len()),
            ("neighbour ref_pos", sim.neighbours.ref_pos.len()),
            ("neighbour ref_radius", sim.neighbours.ref_radius.len()),
        ];
        if let Some((name, len)) = lengths.iter().find(|(_, len)| *len != n) {
            return Err(bad(format!("{name} has {len} entries for {n} particles")));
        }
        if let Some(i) = (0..n).find(|&i| p.id[i] as usize != i) {
            return Err(bad(format!("particle {i} has id {}", p.id[i])));
        }
        let materials = setup.materials.len();
        if let Some(i) = (0..n).find(|&i| p.material[i] as usize >= materials) {
            return Err(bad(format!(
                "particle {i} has material {}; the config has {materials}",
                p.material[i]
            )));
        }
        let finite = |i: usize| {
            p.pos[i].is_finite()
                && p.vel[i].is_finite()
                && p.omega[i].is_finite()
                && p.radius[i].is_finite()
                && p.radius[i] > 0.0
                && p.mass[i].is_finite()
                && p.mass[i] > 0.0
        };
        if let Some(i) = (0..n).find(|&i| !finite(i)) {
            return Err(bad(format!(
                "particle {i} has a non-finite or non-positive state"
            )));
        }
        let nl = &sim.neighbours;
        let offsets_ok = nl.offsets.len() == n + 1
            && nl.offsets.first() == Some(&0)
            && nl.offsets.windows(2).all(|w| w[0] <= w[1])
            && nl.offsets.last().map(|&o| o as usize) == Some(nl.entries.len());
        if !offsets_ok {
            return Err(bad(format!(
                "the neighbour list's {} offsets do not index its {} entries for {n} particles",
                nl.offsets.len(),
                nl.entries.len()
            )));
        }
        if let Some(e) = nl.entries.iter().find(|e| e.partner as usize >= n) {
            return Err(bad(format!(
                "a neighbour entry names particle {} of {n}",
                e.partner
            )));
        }
        if !(sim.params.dt_s.is_finite() && sim.params.dt_s > 0.0 && sim.time_s.is_finite()) {
            return Err(bad(format!(
                "time step {:e} s at t = {:e} s",
                sim.params.dt_s, sim.time_s
            )));
        }
        Ok(())
    }
}

/// The run-level part of every checkpoint.
#[derive(Debug, Clone)]
pub struct RunBase {
    pub config_toml: String,
    pub stages: Stages,
    pub packing: PackingReport,
    pub compaction: Option<CompactionSummary>,
}

/// Writes a run's checkpoints (see the module docs).
pub struct Checkpointer<'s> {
    setup: &'s Setup,
    run_dir: PathBuf,
    pub base: RunBase,
    interval: Option<Duration>,
    every_outputs: u64,
    last: Instant,
    outputs: u64,
    seq: u64,
}

impl<'s> Checkpointer<'s> {
    /// The checkpointer of a run writing into `run_dir`; `seq` is the number of the last
    /// checkpoint written (0 for a new run).
    pub fn new(setup: &'s Setup, run_dir: &Path, base: RunBase, seq: u64) -> Self {
        let o = &setup.config.output;
        Checkpointer {
            setup,
            run_dir: run_dir.to_path_buf(),
            base,
            interval: (o.checkpoint_interval_s > 0.0)
                .then(|| Duration::from_secs_f64(o.checkpoint_interval_s)),
            every_outputs: o.checkpoint_every_outputs,
            last: Instant::now(),
            outputs: 0,
            seq,
        }
    }
}

impl Checkpointer<'_> {
    /// Whether a checkpoint is due at this output (see the module docs).
    fn due_now(&mut self) -> bool {
        self.outputs += 1;
        stop_requested().is_some()
            || (self.every_outputs > 0 && self.outputs.is_multiple_of(self.every_outputs))
            || self.interval.is_some_and(|i| self.last.elapsed() >= i)
    }

    /// Writes a checkpoint of the running stage.
    fn save_stage(&mut self, stage: Stage) -> Result<()> {
        let setup = self.setup;
        match &stage {
            Stage::Compaction(c) => {
                crate::protocol::writers::write_compaction_csv(setup, &c.series(), &self.run_dir)?
            }
            Stage::Disintegration(d) => {
                let (h0, d_main) = d.scales();
                crate::protocol::writers::write_swelling_csv(
                    setup,
                    &d.series(),
                    h0,
                    d_main,
                    &self.run_dir,
                )?
            }
        }
        self.seq += 1;
        let ck = RunCheckpoint {
            tabletdem_version: env!("CARGO_PKG_VERSION").to_string(),
            seq: self.seq,
            config_toml: self.base.config_toml.clone(),
            stages: self.base.stages,
            packing: self.base.packing.clone(),
            compaction: self.base.compaction.clone(),
            stage,
        };
        let bytes = checkpoint::encode(&ck)?;
        let path = checkpoint::write_rotating(&self.run_dir.join(DIR), self.seq, &bytes, KEEP)?;
        self.last = Instant::now();
        if let Some(signal) = stop_requested() {
            return Err(Error::Interrupted {
                signal,
                time_s: ck.time_s(setup),
                checkpoint: path,
            });
        }
        Ok(())
    }
}

impl Checkpoints<CompactionState> for Checkpointer<'_> {
    fn due(&mut self) -> bool {
        self.due_now()
    }

    fn save(&mut self, state: CompactionState) -> Result<()> {
        self.save_stage(Stage::Compaction(Box::new(state)))
    }
}

impl Checkpoints<DisintegrationState> for Checkpointer<'_> {
    fn due(&mut self) -> bool {
        self.due_now()
    }

    fn save(&mut self, state: DisintegrationState) -> Result<()> {
        self.save_stage(Stage::Disintegration(Box::new(state)))
    }
}

/// The newest checkpoint that reads back, from a checkpoint file, a run directory or its
/// `checkpoints/` directory. In a directory, a newest checkpoint that fails to read (cut
/// off by a kill mid-write cannot happen — it is renamed into place — but a disk can
/// corrupt it) is reported on stderr and the one before it is used. Returns the
/// checkpoint, its path and the run directory it belongs to.
pub fn find(path: &Path) -> Result<(RunCheckpoint, PathBuf, PathBuf)> {
    let run_dir_of = |file: &Path| -> PathBuf {
        let dir = file.parent().unwrap_or(Path::new("."));
        match dir.file_name() {
            Some(n) if n == DIR => dir.parent().unwrap_or(Path::new(".")).to_path_buf(),
            _ => dir.to_path_buf(),
        }
    };
    if path.is_file() {
        let ck: RunCheckpoint = checkpoint::read(path)?;
        return Ok((ck, path.to_path_buf(), run_dir_of(path)));
    }
    if !path.is_dir() {
        let found = if path.exists() {
            "that is neither a file nor a directory"
        } else {
            "there is nothing at that path"
        };
        return Err(Error::invalid(
            "CHECKPOINT",
            path.display(),
            format!("a checkpoint file, a run directory or its checkpoints/ directory; {found}"),
        ));
    }
    let dir = if path.join(DIR).is_dir() {
        path.join(DIR)
    } else {
        path.to_path_buf()
    };
    let found = checkpoint::list(&dir)?;
    if found.is_empty() {
        return Err(Error::invalid(
            "CHECKPOINT",
            path.display(),
            "a directory with checkpoint-NNNNNN.tdck files, and it has none",
        ));
    }
    let mut first_error = None;
    for (_, file) in &found {
        match checkpoint::read::<RunCheckpoint>(file) {
            Ok(ck) => {
                if let Some(e) = &first_error {
                    eprintln!("warning: {e}; using the older {}", file.display());
                }
                return Ok((ck, file.clone(), run_dir_of(file)));
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    Err(first_error.expect("at least one checkpoint was tried"))
}
