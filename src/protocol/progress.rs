//! Progress bar for long runs: simulated time, steps per second and ETA (SPEC §12). Hidden
//! when stderr is not a terminal.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress display over an estimated number of steps.
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A bar for `label`, expecting about `steps` steps; `enabled = false` shows nothing.
    pub fn new(label: &str, steps: u64, enabled: bool) -> Self {
        if !enabled {
            return Progress { bar: None };
        }
        let bar = ProgressBar::new(steps.max(1));
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>10} [{bar:30}] {pos}/{len} steps {per_sec} ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        Progress { bar: Some(bar) }
    }

    /// Updates the position and the simulated-time message.
    pub fn update(&self, steps: u64, message: impl FnOnce() -> String) {
        if let Some(b) = &self.bar {
            if steps > b.length().unwrap_or(0) {
                b.set_length(steps + steps / 10);
            }
            b.set_position(steps);
            b.set_message(message());
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
