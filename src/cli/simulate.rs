//! `rotorwatch simulate` (being written).

use std::process::ExitCode;

/// Arguments of `rotorwatch simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {}

/// Runs `rotorwatch simulate`.
///
/// # Errors
/// Any failure, with its context.
pub fn run(_args: &SimulateArgs) -> anyhow::Result<ExitCode> {
    Ok(ExitCode::SUCCESS)
}
