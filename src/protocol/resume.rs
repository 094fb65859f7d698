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

/// The file in a run directory that says which run it is ([`RunIdentity`]).
pub const IDENTITY: &str = "run.json";

/// What makes a checkpoint belong to a run directory: written into `RUN/run.json` when the
/// run starts (with `RUN/config.toml`), compared with every checkpoint `resume` is given.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunIdentity {
    /// FNV-1a (64 bits, hex) of the run's config as TOML.
    pub config_hash: String,
    pub seed: u64,
    pub particles: usize,
    pub stages: Stages,
}

impl RunIdentity {
    /// The identity of a run of `config_toml` (seed `seed`) on `particles` spheres.
    pub fn new(config_toml: &str, seed: u64, particles: usize, stages: Stages) -> Self {
        RunIdentity {
            config_hash: format!("{:016x}", checkpoint::fnv1a64(config_toml.as_bytes())),
            seed,
            particles,
            stages,
        }
    }

    /// The identity of the run that wrote `ck`.
    pub fn of(ck: &RunCheckpoint, seed: u64) -> Self {
        RunIdentity::new(&ck.config_toml, seed, ck.packing.particles, ck.stages)
    }
}

/// Refuses a checkpoint that is not of the run in `run_dir` (another config, seed, sphere
/// count or command copied in), naming what differs; the run directory's config keys that
/// differ are listed from its `config.toml`.
pub fn check_belongs(ck: &RunCheckpoint, seed: u64, run_dir: &Path, origin: &str) -> Result<()> {
    let bad = |message: String| Error::Checkpoint {
        path: origin.to_string(),
        message,
    };
    let id_path = run_dir.join(IDENTITY);
    let text = match std::fs::read_to_string(&id_path) {
        Ok(t) => t,
        Err(e) => {
            return Err(bad(format!(
                "{} cannot be read ({e}): a checkpoint is resumed only in the run directory \
                 that wrote it",
                id_path.display()
            )))
        }
    };
    let run: RunIdentity = serde_json::from_str(&text)
        .map_err(|e| bad(format!("{} is not a run identity: {e}", id_path.display())))?;
    let mine = RunIdentity::of(ck, seed);
    if run == mine {
        return Ok(());
    }
    let mut differs = Vec::new();
    if run.particles != mine.particles {
        differs.push(format!(
            "{} particles (the run directory's: {})",
            mine.particles, run.particles
        ));
    }
    if run.seed != mine.seed {
        differs.push(format!(
            "seed {} (the run directory's: {})",
            mine.seed, run.seed
        ));
    }
    if run.stages != mine.stages {
        differs.push(format!(
            "stages {:?} (the run directory's: {:?})",
            mine.stages, run.stages
        ));
    }
    if run.config_hash != mine.config_hash {
        let keys = std::fs::read_to_string(run_dir.join("config.toml"))
            .ok()
            .map(|theirs| differing_keys(&ck.config_toml, &theirs))
            .filter(|k| !k.is_empty());
        differs.push(match keys {
            Some(k) => format!("config ({})", k.join(", ")),
            None => "config".to_string(),
        });
    }
    Err(bad(format!(
        "is of another run than {}: {}; resume it in its own run directory",
        run_dir.display(),
        differs.join("; ")
    )))
}

/// Dotted keys whose values differ between two TOML texts (at most eight, then "…").
fn differing_keys(a: &str, b: &str) -> Vec<String> {
    fn flat(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&key, v, out);
                }
            }
            other => out.push((prefix.to_string(), other.to_string())),
        }
    }
    let parse = |t: &str| -> Vec<(String, String)> {
        let mut out = Vec::new();
        if let Ok(v) = t.parse::<toml::Table>() {
            flat("", &toml::Value::Table(v), &mut out);
        }
        out
    };
    let (a, b) = (parse(a), parse(b));
    let mut keys: Vec<String> = a
        .iter()
        .filter(|(k, v)| b.iter().find(|(kb, _)| kb == k).map(|(_, vb)| vb) != Some(v))
        .map(|(k, _)| k.clone())
        .chain(
            b.iter()
                .filter(|(k, _)| !a.iter().any(|(ka, _)| ka == k))
                .map(|(k, _)| k.clone()),
        )
        .collect();
    keys.sort();
    keys.dedup();
    if keys.len() > 8 {
        keys.truncate(8);
        keys.push("…".to_string());
    }
    keys
}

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
        // A disintegration that carries eroded spheres off holds that many fewer.
        let carried = match &self.stage {
            Stage::Compaction(_) => 0,
            Stage::Disintegration(d) => d.carried_off().count,
        };
        if n + carried != self.packing.particles {
            return Err(bad(format!(
                "{n} particles{}, the run's packing has {}",
                if carried > 0 {
                    format!(" and {carried} carried off")
                } else {
                    String::new()
                },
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
    // From the canonical path: `resume .` inside checkpoints/, or a bare file name, still
    // finds the run directory above.
    let run_dir_of = |file: &Path| -> PathBuf {
        let file = std::fs::canonicalize(file).unwrap_or_else(|_| file.to_path_buf());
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
    let mut errors = Vec::new();
    for (_, file) in &found {
        match checkpoint::read::<RunCheckpoint>(file) {
            Ok(ck) => {
                for e in &errors {
                    eprintln!("warning: {e}; using the older {}", file.display());
                }
                return Ok((ck, file.clone(), run_dir_of(file)));
            }
            Err(e) => errors.push(e),
        }
    }
    if errors.len() == 1 {
        return Err(errors.remove(0));
    }
    Err(Error::Checkpoint {
        path: dir.display().to_string(),
        message: format!(
            "none of its {} checkpoints reads: {}",
            errors.len(),
            errors
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        ),
    })
}
