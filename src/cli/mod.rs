//! The command line of the `rotorwatch` binary: one subcommand per job. Raw flags are
//! parsed first; heavy objects are built only once parsing succeeded. `main` prints the
//! whole error chain and picks the exit code (0 ok, 1 failure, 2 usage or invalid input).

pub mod analyze;
pub mod notifications;
pub mod plot;
pub mod publish;
pub mod replay;
pub mod serve;
pub mod signatures;
pub mod simulate;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// rotorwatch: vibration condition monitoring for rolling bearings.
#[derive(Debug, Parser)]
#[command(name = "rotorwatch", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Analyse recordings: statistics, envelope spectrum, defect lines and a verdict.
    Analyze(analyze::AnalyzeArgs),
    /// Run the two-rotor / ball-bearing / gear-coupling model and write the sensor signal.
    Simulate(simulate::SimulateArgs),
    /// Publish a recording or the simulator as a shared-memory stream (frame ABI v1).
    Publish(publish::PublishArgs),
    /// Subscribe to a shared-memory stream, validate and count its frames (DAQ check).
    IngestCheck(publish::IngestCheckArgs),
    /// Run the daemon: ingest, sliding-window analysis of every channel, HTTP API, metrics.
    Serve(serve::ServeArgs),
    /// Check a daemon configuration file: every problem with its key path.
    CheckConfig(serve::CheckConfigArgs),
    /// Replay a recorded run (FEMTO, IMS, or recordings with a period) through the
    /// daemon's analysis and alarms on the recording's own clock; print the timeline.
    Replay(replay::ReplayArgs),
    /// Build, list and show the fault-signature library that the rotor model generates.
    Signatures(signatures::SignaturesArgs),
    /// Show the notification sinks, and resume one that HTTP 410 Gone paused.
    Notifications(notifications::NotificationsArgs),
}

/// An error that carries its own exit code (2 for bad input, 1 otherwise).
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct UsageError {
    /// What the user must change.
    pub message: String,
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Analyze(args) => analyze::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Publish(args) => publish::run(args),
        Command::IngestCheck(args) => publish::check(args),
        Command::Serve(args) => serve::run(args),
        Command::CheckConfig(args) => serve::check(args),
        Command::Signatures(args) => signatures::run(args),
        Command::Notifications(args) => notifications::run(args),
        Command::Replay(args) => replay::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("rotorwatch: error: {err:#}");
            if err.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
