//! The stop request of a signal, below every layer (the engine's step loop, the packing,
//! the pore analysis and the protocol all ask it): SIGINT and SIGTERM ask the running
//! command to stop ([`request_stop`]); a run checkpoints at its next output if one comes
//! within [`GRACE`], and every long loop gives up once the grace has passed
//! ([`check_stop`]), keeping the checkpoints already written — so a command ends within
//! about a second of the signal, whatever stage it is in.

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};

/// 0 while running, else the number of the signal that asked to stop.
static STOP: AtomicU8 = AtomicU8::new(0);
/// When the stop was asked for.
static ASKED: OnceLock<Instant> = OnceLock::new();
/// Whether a command that stops by itself is running (else a signal ends the process at
/// once).
static CHECKPOINTING: AtomicBool = AtomicBool::new(false);

/// How long after a signal a run may go on to reach an output and checkpoint there; past
/// it the loops stop without a new checkpoint ([`check_stop`]).
pub const GRACE: Duration = Duration::from_millis(1000);

/// Asks the running command to stop (the signal handler of the CLI; `signal` is its
/// number). Returns false when no command that stops by itself is running, or when this is
/// the second request: the caller should then exit at once.
pub fn request_stop(signal: u8) -> bool {
    // The time first, so that a loop that sees the request also sees when it came.
    let _ = ASKED.set(Instant::now());
    let first = STOP
        .compare_exchange(0, signal.max(1), Ordering::SeqCst, Ordering::SeqCst)
        .is_ok();
    first && CHECKPOINTING.load(Ordering::SeqCst)
}

/// The signal that asked to stop, if any.
pub fn stop_requested() -> Option<&'static str> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        1 => Some("SIGHUP"),
        2 => Some("SIGINT"),
        15 => Some("SIGTERM"),
        _ => Some("a signal"),
    }
}

/// The exit status of a command stopped by the signal that asked (128 + its number: 130
/// for SIGINT, 143 for SIGTERM), if one asked.
pub fn stop_exit_status() -> Option<u8> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        n => Some(128u8.saturating_add(n)),
    }
}

/// [`Error::Stopped`] once a stop was asked for more than [`GRACE`] ago: what every long
/// loop calls between two pieces of work.
pub fn check_stop() -> Result<()> {
    match stop_requested() {
        Some(signal) if stop_due() => Err(Error::Stopped {
            signal,
            checkpoint: None,
        }),
        _ => Ok(()),
    }
}

/// Whether a stop was asked for more than [`GRACE`] ago.
pub fn stop_due() -> bool {
    stop_requested().is_some() && ASKED.get().is_some_and(|t| t.elapsed() >= GRACE)
}

/// [`Error::Stopped`] as soon as a stop was asked for: for work that has no output to
/// reach (the packing, the pore analysis).
pub fn check_stop_now() -> Result<()> {
    match stop_requested() {
        None => Ok(()),
        Some(signal) => Err(Error::Stopped {
            signal,
            checkpoint: None,
        }),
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

/// How long ago the stop was asked for, if it was.
pub fn since_asked() -> Option<Duration> {
    ASKED.get().map(Instant::elapsed)
}

/// The test hook of the per-stage signal tests: where `TABLETDEM_TEST_SIGNAL_AT` names
/// `stage` (`packing`, `compaction`, `ejection`, `disintegration`, `analysis`), the process
/// sends itself SIGTERM as the stage starts, once.
pub fn test_signal_at(stage: &str) {
    static SENT: AtomicBool = AtomicBool::new(false);
    let wanted = std::env::var("TABLETDEM_TEST_SIGNAL_AT").is_ok_and(|v| v == stage);
    if !wanted || SENT.swap(true, Ordering::SeqCst) {
        return;
    }
    #[cfg(unix)]
    {
        let _ = signal_hook::low_level::raise(signal_hook::consts::SIGTERM);
        // The handler thread takes the signal from its pipe: wait until it has asked.
        let start = Instant::now();
        while stop_requested().is_none() && start.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    #[cfg(not(unix))]
    {
        request_stop(15);
    }
}
