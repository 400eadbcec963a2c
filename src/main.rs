//! The `rotorwatch` binary: parses the command line and runs a subcommand.

use std::process::ExitCode;

fn main() -> ExitCode {
    rotorwatch::cli::main()
}
