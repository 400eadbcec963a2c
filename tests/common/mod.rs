//! What the integration tests share: where the real recordings are.

use std::path::{Path, PathBuf};

/// `sub` (a file or folder) under the data directory — `$ROTORWATCH_DATA`, else
/// `../shared/data` next to the crate — or `None`, after saying why, when it is absent.
/// With `ROTORWATCH_REQUIRE_DATA=1` an absent path fails the test instead.
pub fn data(sub: &str) -> Option<PathBuf> {
    let root = std::env::var_os("ROTORWATCH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let path = root.join(sub);
    if path.exists() {
        return Some(path);
    }
    let why = format!(
        "{} not found (set ROTORWATCH_DATA to the shared data directory)",
        path.display()
    );
    if std::env::var("ROTORWATCH_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("{why}; ROTORWATCH_REQUIRE_DATA=1 requires it");
    }
    eprintln!("skipping: {why}");
    None
}
