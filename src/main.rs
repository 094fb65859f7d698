//! `tabletdem` command line: parse, call the library, print. The command line's grammar and
//! one function per subcommand live in [`cli`]; this file starts the process and turns the
//! outcome into an exit status.

use std::process::ExitCode;

use clap::Parser;

mod cli;

use tabletdem::Error;

/// Exit status of a run stopped by a signal (128 + SIGTERM, the shells' convention for a
/// terminated process).
const EXIT_INTERRUPTED: u8 = 143;

/// SIGINT and SIGTERM ask a checkpointing run to write a checkpoint and stop at its next
/// output; anything else, or a second signal, ends the process at once.
fn install_signal_handler() {
    // ctrlc reports SIGINT, SIGTERM and SIGHUP alike.
    let _ = ctrlc::set_handler(|| {
        if !tabletdem::protocol::checkpoint::request_stop(1) {
            eprintln!("stopped without a checkpoint");
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("signal received: checkpointing at the next output (again to stop at once)");
    });
}

fn main() -> ExitCode {
    install_signal_handler();
    match cli::execute(cli::args::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ Error::Interrupted { .. }) => {
            eprintln!("{e}");
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(e) => {
            eprintln!("error: {}", cli::values::describe(&e));
            ExitCode::from(2)
        }
    }
}
