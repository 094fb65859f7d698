//! `tabletdem` command line: parse, call the library, print. The command line's grammar and
//! one function per subcommand live in [`cli`]; this file starts the process and turns the
//! outcome into an exit status.

use std::process::ExitCode;

use clap::Parser;

mod cli;

use tabletdem::Error;

/// Exit status of a run stopped by a signal whose number is unknown (Ctrl-C elsewhere
/// than on Unix): 128 + SIGTERM, the shells' convention for a terminated process.
const EXIT_INTERRUPTED: u8 = 143;

/// SIGINT, SIGTERM and SIGHUP ask the running command to stop: a run checkpoints at its
/// next output if it comes within a second, else stops keeping its checkpoints (exit
/// 128 + the signal's number); a second signal ends the process at once.
#[cfg(unix)]
fn install_signal_handler() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        eprintln!("warning: signals cannot be caught: a signal ends the process at once");
        return;
    };
    std::thread::spawn(move || {
        for signal in signals.forever() {
            let n = u8::try_from(signal).unwrap_or(15);
            on_signal(n, 128u8.saturating_add(n));
        }
    });
}

/// Ctrl-C (and the termination signals ctrlc reports alike) where there is no Unix.
#[cfg(not(unix))]
fn install_signal_handler() {
    let _ = ctrlc::set_handler(|| on_signal(15, EXIT_INTERRUPTED));
}

fn on_signal(signal: u8, status: u8) {
    if !tabletdem::protocol::checkpoint::request_stop(signal) {
        eprintln!("stopped at once (signal {signal})");
        std::process::exit(i32::from(status));
    }
    eprintln!(
        "signal {signal} received: stopping within a second, at the next output's checkpoint \
         if it comes sooner (again to stop at once)"
    );
}

fn main() -> ExitCode {
    install_signal_handler();
    let _stoppable = tabletdem::protocol::checkpoint::CheckpointingGuard::new();
    match cli::execute(cli::args::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ (Error::Interrupted { .. } | Error::Stopped { .. })) => {
            let after = tabletdem::stop::since_asked().map_or(String::new(), |d| {
                format!(" ({:.2} s after the signal)", d.as_secs_f64())
            });
            eprintln!("{e}{after}");
            ExitCode::from(
                tabletdem::protocol::checkpoint::stop_exit_status().unwrap_or(EXIT_INTERRUPTED),
            )
        }
        Err(e) => {
            eprintln!("error: {}", cli::values::describe(&e));
            ExitCode::from(2)
        }
    }
}
