//! The checkpoint hook of the stages (SPEC §12) and the stop request of a signal.
//!
//! A stage offers its state to a [`Checkpoints`] at every output; what is written, where and
//! when is the run's business (`protocol::resume`: the run's `Checkpointer`, the checkpoint
//! file and `tabletdem resume`). SIGINT and SIGTERM ask the running command to stop
//! ([`request_stop`]): a run checkpoints at its next output if one comes within
//! [`GRACE`], and every long loop (the engine's steps, the packing's insertion, the pore
//! analysis) gives up once the grace has passed ([`check_stop`]), keeping the checkpoints
//! already written — so a command ends within about a second of the signal, whatever stage
//! it is in.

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

pub use crate::stop::{
    check_stop, check_stop_now, request_stop, stop_exit_status, stop_requested, CheckpointingGuard,
    GRACE,
};
