//! Reader for csv recordings (being written).

use super::{ReadError, ReadErrorKind, Recording};
use std::path::Path;

/// Reads a csv recording.
///
/// # Errors
/// Always, until the reader is written.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    Err(ReadError::new(path, ReadErrorKind::Unsupported("reader not written yet".into())))
}
