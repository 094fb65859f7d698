//! The command line, kept at the edge of the program: the grammar ([`args`], clap), the
//! flags' own value types and argument syntaxes ([`values`]), and one function per
//! subcommand ([`run`]: run, swell, compact, resume, pack; [`study`]: sweep, calibrate,
//! reproduce, analyze; [`tools`]: bench, devices, validate). The library below it knows no
//! flag: its errors name config fields and run options, and [`values::describe`] turns
//! them back into the flags a user typed.

use std::path::{Path, PathBuf};

use tabletdem::config::{Config, Setup};
use tabletdem::protocol::run::dt_warning;
use tabletdem::{Error, Result};

pub mod args;
pub mod run;
pub mod study;
pub mod tools;
pub mod values;

use args::{Cli, Command};

/// Runs the subcommand `cli` names.
pub fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run::run(a),
        Command::Swell(a) => run::swell(a),
        Command::Resume(a) => run::resume(a),
        Command::Compact(a) => run::compact(a),
        Command::Pack(a) => run::pack(a),
        Command::Sweep(a) => study::sweep(a),
        Command::Calibrate(a) => study::calibrate(a),
        Command::Reproduce(a) => study::reproduce(a),
        Command::Analyze(a) => study::analyze(a),
        Command::Bench(a) => tools::bench(a),
        Command::Devices => tools::devices(),
        Command::Validate(a) => tools::validate(a),
    }
}

/// The config at `config` (or the embedded quick-start), with `seed` over its own, validated;
/// a step close to the stability limit is warned about on stderr.
fn load(config: Option<&Path>, seed: Option<u64>) -> Result<Setup> {
    let mut cfg = match config {
        Some(p) => Config::from_file(p)?,
        None => Config::quickstart(),
    };
    if let Some(s) = seed {
        cfg.numerics.seed = s;
    }
    let setup = cfg.validate()?;
    if let Some(w) = dt_warning(&setup) {
        eprintln!("{w}");
    }
    Ok(setup)
}

/// `--threads`: the size of the global worker pool.
fn threads(n: Option<usize>) -> Result<()> {
    if let Some(n) = n {
        if n == 0 {
            return Err(Error::option("threads", 0, "must be at least 1"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| Error::Run(e.to_string()))?;
    }
    Ok(())
}

/// `runs/NAME-UNIXTIME`: an output directory that no earlier run has.
fn default_output(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{name}-{secs}"))
}
