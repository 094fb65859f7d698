//! The equilibrium coupling of the disintegration (SPEC §9.1): water uptake takes seconds,
//! the tablet's mechanical response microseconds, so between two swelling updates the
//! tablet is, physically, at rest. After each update the engine steps until the force
//! balance says so: Σ|net force| / Σ|contact force| (the unbalanced-force ratio,
//! [`ForceBalance::ratio`](crate::engine::state::ForceBalance::ratio)) at or below the threshold, checked every `check_steps` steps,
//! for at most `max_steps` steps (the cap is reported, never hidden).

use serde::{Deserialize, Serialize};

use crate::config::Relaxation;
use crate::engine::Engine;
use crate::error::{Error, Result};

/// How one relaxation ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Relaxed {
    /// Steps it took.
    pub steps: u64,
    /// The unbalanced-force ratio at its end.
    pub unbalanced_force: f64,
    /// Whether it stopped at the step cap rather than at the threshold.
    pub capped: bool,
}

/// Steps `engine` until its force balance holds (see the module's doc).
pub fn relax(engine: &mut Engine<'_>, r: &Relaxation) -> Result<Relaxed> {
    let mut steps = 0;
    loop {
        let n = r.check_steps.min(r.max_steps - steps);
        advance_exactly(engine, n)?;
        steps += n;
        let balance = engine.force_balance()?;
        let unbalanced_force = balance.ratio();
        let relaxed = unbalanced_force <= r.unbalanced_force
            && r.max_speed_m_per_s
                .is_none_or(|v| balance.max_speed_m_per_s <= v);
        if relaxed || steps >= r.max_steps {
            return Ok(Relaxed {
                steps,
                unbalanced_force,
                capped: !relaxed,
            });
        }
    }
}

/// Runs exactly `steps` steps (no control stage runs in the disintegration, so nothing may
/// stop the engine early).
pub fn advance_exactly(engine: &mut Engine<'_>, steps: u64) -> Result<()> {
    let done = engine.advance(steps)?;
    if done != steps {
        return Err(Error::Run(format!(
            "the engine stopped after {done} of {steps} steps"
        )));
    }
    Ok(())
}
