//! Typed errors. Every user-facing error names the field (or file), the offending value and
//! what is allowed, on one line.

use std::path::PathBuf;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in tabletdem, from bad input to a failed run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value outside its allowed range.
    #[error("config error: {field} = {value}: {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    /// A run option — what a caller sets beside the config (the engine, the tablet file,
    /// a benchmark's sizes, a calibration's targets) — outside what is allowed. `option` is
    /// its name (the command line's flag without its dashes, `backend`, `from`, …).
    #[error("option error: {option} = {value}: {allowed}")]
    Option {
        option: &'static str,
        value: String,
        allowed: String,
    },
    /// The TOML text could not be parsed into a configuration.
    #[error("config error in {path}{location}: {message}")]
    Parse {
        path: String,
        location: String,
        message: String,
    },
    /// A packing file that is malformed.
    #[error("packing error in {path}: {message}")]
    Packing { path: String, message: String },
    /// A file could not be read or written.
    #[error("cannot {action} {path}: {source}")]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An output directory that would be overwritten.
    #[error("output directory {0} exists and is not empty")]
    OutputExists(PathBuf),
    /// An output file that would be overwritten.
    #[error("output file {0} exists")]
    OutputFileExists(PathBuf),
    /// A run that failed physically (blow-up, particle escape, …).
    #[error("run failed: {0}")]
    Run(String),
    /// The GPU reported an error or was lost (driver reset, device removed, out of memory).
    #[error("GPU device failed: {0}; the run stopped, its checkpoints are kept")]
    Device(String),
    /// A checkpoint file that is truncated, corrupted, of another format version or of
    /// another run.
    #[error("checkpoint error in {path}: {message}")]
    Checkpoint { path: String, message: String },
    /// The run stopped on a signal after writing a checkpoint.
    #[error(
        "stopped by {signal} at t = {time_s:e} s: checkpoint written to {checkpoint}; \
         continue with `tabletdem resume {checkpoint}`"
    )]
    Interrupted {
        signal: &'static str,
        time_s: f64,
        checkpoint: PathBuf,
    },
    /// The command stopped on a signal without a new checkpoint (none could be written in
    /// the grace time): `checkpoint` is the newest one the run has, if any.
    #[error("stopped by {signal}: {}", match checkpoint {
        Some(c) => format!(
            "the newest checkpoint is {}; continue with `tabletdem resume {}`",
            c.display(),
            c.display()
        ),
        None => "no checkpoint to continue from (nothing was kept; run it again)".to_string(),
    })]
    Stopped {
        signal: &'static str,
        checkpoint: Option<PathBuf>,
    },
}

impl Error {
    /// Shorthand for [`Error::Option`].
    pub fn option(
        option: &'static str,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Error::Option {
            option,
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            action,
            path: path.into(),
            source,
        }
    }
}

/// A number as a reader wants it in a message: plain between 10⁻⁴ and 10⁶ (`0.25`,
/// `105`), with an exponent outside (`1e8`, `1e300`, `2.5e-7`), never a hundred digits.
pub fn number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::number;

    #[test]
    fn numbers_are_short() {
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(105.0), "105");
        assert_eq!(number(1e8), "1e8");
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(-2.5e-7), "-2.5e-7");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
    }
}
