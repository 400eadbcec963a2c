//! `rotorwatch analyze` (being written).

use std::process::ExitCode;

/// Arguments of `rotorwatch analyze`.
#[derive(Debug, clap::Args)]
pub struct AnalyzeArgs {}

/// Runs `rotorwatch analyze`.
///
/// # Errors
/// Any failure, with its context.
pub fn run(_args: &AnalyzeArgs) -> anyhow::Result<ExitCode> {
    Ok(ExitCode::SUCCESS)
}
