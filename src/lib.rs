//! rotorwatch: vibration condition monitoring for rolling bearings.
//!
//! The crate is a library plus the `rotorwatch` binary ([`cli`]). It reads accelerometer
//! signals (recordings, or live streams over iceoryx2 shared memory), finds the
//! bearing-defect lines in the squared envelope spectrum, says which defect the evidence
//! supports, holds the verdict against fault signatures that a physical rotor model
//! generates, and raises alarms that survive a crash.
//!
//! # Data flow
//!
//! ```text
//! DAQ publisher ──iceoryx2 shared memory──> ingest thread (one per stream)
//!   frames: header + planar f32               │ validate, count rejects, seq gaps
//!                                             v
//!                            per-channel rings ──a hop gathered──> analysis pool (OS threads)
//!                                                                    │ dsp -> diagnosis
//!                                                                    │ -> signature match
//!                                                                    v
//!                                                             ChannelReport
//!                        ┌──────────────────────┬──────────────────┴──────┐
//!                        v                      v                         v
//!              latest-state store       Prometheus gauges      alarm engine (pure rules)
//!              (read by HTTP, viewer)                                     │ transitions
//!                                                                         v
//!                                              SQLite: alarm history + outbox (one transaction)
//!                                                                         v
//!                                                     notifier (tokio): webhooks, Alertmanager
//! ```
//!
//! The hot path (ingest and analysis) runs on dedicated OS threads, never on the tokio
//! runtime. It meets the async side through a bounded channel or an atomically swapped
//! snapshot; when the async side is slow, the hot path drops and counts, it never blocks.
//! [`monitor`] holds the threads and the windows, [`runtime`] wires them together and
//! shuts them down in order.
//!
//! # Core and edge
//!
//! The modules fall in two groups, and one rule joins them: **core modules never name
//! tokio, axum, iceoryx2, reqwest, prometheus or rusqlite** (`tests/architecture.rs`
//! checks it). Core code takes slices and returns values or fills buffers that the caller
//! owns; the caller logs, counts and does the I/O.
//!
//! Core (pure, synchronous, deterministic):
//! - [`bearing`]: geometry to defect frequencies (FTF, BSF, 2xBSF, BPFO, BPFI), the catalogue.
//! - [`dsp`]: planned FFTs, spectra, analytic signal, squared envelope spectrum, fast
//!   kurtogram, cepstrum pre-whitening, statistics, peak search, integration, resampling.
//! - [`diagnosis`]: defect-line indicators against the local floor, and the verdict.
//! - [`sim`]: the two-rotor / ball-bearing / gear-coupling model, solved by RK4.
//! - [`signatures`]: the fault-signature library built from `sim`, its file format, and
//!   matching a report against it.
//! - [`config`]: the daemon's TOML schema, defaults and validation (raw values read by
//!   serde, then checked into typed ones, every problem at its key path).
//! - [`alarms::rules`]: the alarm rules and their state machine.
//! - [`rng`]: the one seeded random generator (simulation noise, test signals, jitter).
//! - [`problems`]: the one collector of configuration problems, each at its key path.
//!
//! Edge (I/O):
//! - [`ingest`]: recording readers (MATLAB v5, WAV, CSV) and writers, the frame ABI and
//!   the iceoryx2 publisher and subscriber.
//! - [`monitor`]: per-stream ingest, window scheduling and the analysis pool.
//! - [`metrics`]: the Prometheus registry.
//! - [`http`]: the axum API and the spectrum viewer.
//! - [`alarms`] (`store`, `notify`, `engine`): SQLite history and outbox, webhooks and
//!   Alertmanager, the engine thread.
//! - [`history`]: the condition history in SQLite (trends, snapshots, retention) and its
//!   writer thread.
//! - [`runtime`]: wiring, the demo publisher, signals and shutdown.
//! - [`cli`]: the subcommands of the binary.
//!
//! `unsafe` appears only at the shared-memory boundary ([`ingest::shm`]).
//!
//! # The frame ABI
//!
//! A DAQ publishes each device as one iceoryx2 publish-subscribe service
//! `rotorwatch/<stream>`: a payload of `f32` samples, planar (all of channel 0, then
//! channel 1, …), behind the 56-byte `#[repr(C)]` user header
//! [`ingest::frame::FrameHeader`] (version, channel count, samples per channel, flags,
//! sample rate, sequence number, index of the first sample, timestamp, tachometer speed).
//! After each frame the publisher notifies the event service `rotorwatch/<stream>/ready`.
//! Every bad frame is rejected with a reason ([`ingest::frame::Reject`]) and counted, and
//! the stream goes on; sequence gaps, publisher restarts and stale streams are counted too.
//! `deploy/README.md` gives the layout byte by byte for publishers in other languages.
//!
//! # The analysis of one window
//!
//! Per channel: a window of `N` samples (a power of two, 65,536 by default) every hop
//! (`N/4`), the bearing the sensor watches, and the shaft speed (fixed, from the frame
//! header's tachometer, or estimated from the spectrum near a nominal speed). The steps,
//! in [`diagnosis`]:
//!
//! 1. time statistics (RMS, peak, crest factor, kurtosis, clipping, quantisation) and the
//!    velocity RMS over 10–1000 Hz, integrated in the frequency domain;
//! 2. cepstrum pre-whitening, so that shaft, gear and coupling lines no longer beat in the
//!    envelope;
//! 3. the fast kurtogram (Antoni 2007) for the demodulation band, refreshed every few
//!    windows;
//! 4. the squared envelope spectrum of three candidate bands;
//! 5. every line of every defect family, its harmonics and the sidebands the fault
//!    physics predicts, scored as evidence against its local floor
//!    ([`diagnosis::evidence`]);
//! 6. the verdict: the class whose family the evidence shows, or "abnormal, no defect
//!    family" with the unexplained lines named, or "no signal".
//!
//! The FFTs dominate a window's cost; plans and scratch are made once per analysis thread
//! and reused ([`dsp::fft::FftEngine`]).
//!
//! # Signatures
//!
//! `rotorwatch signatures build` runs [`sim`] for every bearing of the configuration over
//! a grid of speeds, healthy and with each defect class and size, through exactly the
//! analysis of live data, and stores each report's line evidence in the order domain as a
//! signature ([`signatures`]). Each live report is matched against the signatures at its
//! speed; the match (a similarity per class and the lines that agree or disagree) stands
//! beside the verdict and never changes it.
//!
//! # Alarms
//!
//! Rules ([`alarms::rules`]) turn reports into levels (ok, alert, danger, sensor fault)
//! with hysteresis, on- and off-delays and latching. The engine ([`alarms::engine`])
//! writes every transition, with the evidence that caused it, to SQLite in the same
//! transaction as its outbox rows ([`alarms::store`]); the notifier
//! ([`alarms::notify`]) delivers the outbox to signed webhooks and Alertmanager with
//! retries, so a restart loses and duplicates nothing.

#![warn(missing_docs)]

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
pub mod history;
pub mod http;
pub mod ingest;
pub mod metrics;
pub mod monitor;
pub mod problems;
pub mod rng;
pub mod runtime;
pub mod signatures;
pub mod sim;
