//! rotorwatch: vibration condition monitoring for rolling bearings.
//!
//! The crate is a library plus the `rotorwatch` binary. Its modules fall in two groups, and
//! one rule joins them: **core modules never name tokio, axum, iceoryx2, reqwest,
//! prometheus or rusqlite**. Core code takes slices and returns values or fills buffers that
//! the caller owns; the caller logs, counts and does the I/O.
//!
//! Core (pure, synchronous, deterministic):
//! - [`bearing`]: geometry to defect frequencies (FTF, BSF, 2xBSF, BPFO, BPFI), the catalogue.
//! - [`dsp`]: planned FFTs, spectra, analytic signal, squared envelope spectrum, fast
//!   kurtogram, cepstrum pre-whitening, statistics, peak search, integration, resampling.
//! - [`diagnosis`]: defect-line indicators against the local floor, and the verdict.
//! - [`sim`]: the two-rotor / ball-bearing / gear-coupling model, solved by RK4.
//! - [`signatures`]: the fault-signature library built from `sim`, its file format, and
//!   matching a report against it.
//! - [`config`]: the daemon's TOML schema, defaults and validation.
//! - [`alarms::rules`]: the alarm rules and their state machine.
//!
//! Edge (I/O):
//! - [`ingest`]: recording readers (MATLAB v5, WAV, CSV) and writers.
//! - [`monitor`]: per-stream ingest, window scheduling and the analysis pool.
//! - [`metrics`]: the Prometheus registry.
//! - [`http`]: the axum API and the spectrum viewer.
//! - [`alarms`] (`store`, `notify`, `engine`): SQLite history and outbox, webhooks and
//!   Alertmanager, the engine thread.
//! - [`runtime`]: wiring, the demo publisher, signals and shutdown.
//! - [`cli`]: the subcommands of the binary.

/// The version of the analysis chain: the simulator, the bearing kinematics, the signal
/// processing, the diagnosis and the signature vector. Bumped by hand whenever a change
/// moves a result (a verdict, a score, a signature); `tests/chain_version.rs` pins the
/// results of fixed inputs with it and fails when they change without a bump. A
/// signature library built by another version is rebuilt, one built by this version is
/// reused whatever else changed (a comment, a refactor, a test).
pub const CHAIN_VERSION: u32 = 1;

pub mod alarms;
pub mod bearing;
pub mod cli;
pub mod config;
pub mod diagnosis;
pub mod dsp;
pub mod http;
pub mod ingest;
pub mod metrics;
pub mod monitor;
pub mod runtime;
pub mod signatures;
pub mod sim;
