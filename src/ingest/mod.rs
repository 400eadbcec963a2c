//! Where samples come from: recordings on disk (MATLAB v5 `.mat`, WAV, CSV), and live
//! streams over iceoryx2 shared memory (the frame ABI v1, [`frame`]).
//!
//! Edge module: may do I/O and name iceoryx2.
//! - [`file`](mod@file): recording readers and writers.
//! - [`frame`]: the `#[repr(C)]` frame header, validation, sequence tracking, ring buffers
//!   (pure).
//! - [`shm`]: the iceoryx2 publisher and subscriber of a stream.
//! - [`stream`]: the ingest thread of one stream, with its counters.

pub mod file;
pub mod frame;
pub mod shm;
pub mod stream;
