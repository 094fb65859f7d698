//! The checkpoint hook of the stages (SPEC §12) and the stop request of a signal.
//!
//! A stage offers its state to a [`Checkpoints`] at every output; what is written, where and
//! when is the run's business (`protocol::resume`: the run's `Checkpointer`, the checkpoint
//! file and `tabletdem resume`). SIGINT and SIGTERM ask a checkpointing run to stop at its
//! next output ([`request_stop`]).

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

use crate::error::Result;

/// What a stage does with the states it is offered at its outputs (`S`: the stage's state,
/// e.g. [`crate::protocol::compaction::CompactionState`]).
pub trait Checkpoints<S> {
    /// Called at every output of a stage: whether to checkpoint the state now.
    fn due(&mut self) -> bool;
    /// Writes a checkpoint of `state`; an [`crate::error::Error::Interrupted`] when a stop was asked for.
    fn save(&mut self, state: S) -> Result<()>;
}

/// No checkpoints (library runs: calibration, benchmarks).
pub struct NoCheckpoints;

impl<S> Checkpoints<S> for NoCheckpoints {
    fn due(&mut self) -> bool {
        false
    }

    fn save(&mut self, _state: S) -> Result<()> {
        Ok(())
    }
}

/// 0 while running; 1 once SIGINT or SIGTERM asked to stop (the handler cannot tell
/// which), else the signal's number.
static STOP: AtomicU8 = AtomicU8::new(0);
/// Whether a checkpointing run is in progress (else a signal ends the process at once).
static CHECKPOINTING: AtomicBool = AtomicBool::new(false);

/// Asks the running stage to checkpoint and stop at its next output (the signal handler
/// of the CLI). Returns false when no checkpointing run is in progress, or when this is
/// the second request: the caller should then exit at once.
pub fn request_stop(signal: u8) -> bool {
    let first = STOP.swap(signal, Ordering::SeqCst) == 0;
    first && CHECKPOINTING.load(Ordering::SeqCst)
}

/// The signal that asked to stop, if any.
pub fn stop_requested() -> Option<&'static str> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        1 => Some("SIGINT/SIGTERM"),
        2 => Some("SIGINT"),
        15 => Some("SIGTERM"),
        _ => Some("a signal"),
    }
}

/// Marks a checkpointing run as in progress while the guard lives.
pub struct CheckpointingGuard(());

impl CheckpointingGuard {
    pub fn new() -> Self {
        CHECKPOINTING.store(true, Ordering::SeqCst);
        CheckpointingGuard(())
    }
}

impl Default for CheckpointingGuard {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for CheckpointingGuard {
    fn drop(&mut self) {
        CHECKPOINTING.store(false, Ordering::SeqCst);
    }
}
