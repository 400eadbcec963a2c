//! Fault signatures: what the physics of the machine says each fault looks like, and how
//! well a live report fits it.
//!
//! The library is built by running the rotor model of [`crate::sim`] with each bearing of
//! the configuration, over a grid of shaft speeds, healthy and with outer-race,
//! inner-race and ball defects of several sizes, with the sensor model's slip and noise,
//! and passing every record through exactly the analysis chain of live data
//! ([`crate::diagnosis::Analyzer`]). A signature is the report's indicator vector in the
//! order domain ([`vector`]): one slot per tested line, named by family and harmonic, not
//! by frequency. Matching ([`Library::match_report`]) interpolates the signatures between
//! the two grid speeds around the observed one and reports a similarity in [0, 1] per
//! class, the best class and the lines that agree or disagree. The match stands beside
//! the evidence-based verdict; it never changes it.
//!
//! Core module: pure and synchronous. Depends on `sim`, `diagnosis`, `bearing`, serde,
//! serde_json and thiserror. It reads and writes the one library file it is given
//! ([`Library::load`], [`Library::save`]); building runs on std threads.
//!
//! - [`spec`]: the `[signatures]` table ([`LibrarySpec`]) and its validation.
//! - [`vector`]: the indicator vector of a report.
//! - [`library`]: the file format, loading with its checks, the in-memory index.
//! - [`build`](mod@build): the parallel build with reuse of unchanged entries.
//! - [`matching`]: matching a report, with the lines that agree or disagree.

pub mod build;
pub mod library;
pub mod matching;
pub mod spec;
pub mod vector;

pub use build::{BuildError, BuildProgress, BuildRequest, Built, build, simulate_record};
pub use library::{
    DEFAULT_LIBRARY_PATH, FORMAT_VERSION, Library, LibraryError, Signature, SignatureClass,
    build_command,
};
pub use matching::{ClassSimilarity, Match, MatchUnavailable};
pub use spec::LibrarySpec;
