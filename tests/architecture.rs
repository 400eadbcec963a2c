//! The one dependency rule of the crate (see the crate documentation): core modules never name an
//! I/O crate nor an edge module of the crate. This test reads the sources of every core
//! module and fails on a `use` or a path that names tokio, axum, iceoryx2, reqwest,
//! prometheus, rusqlite or hyper, or the crate's daemon, HTTP, metrics, monitor, ingest,
//! command-line or alarm-delivery modules.

use std::path::{Path, PathBuf};

const CORE: [&str; 9] = [
    "src/bearing",
    "src/dsp",
    "src/diagnosis",
    "src/sim",
    "src/signatures",
    "src/config",
    "src/alarms/rules",
    "src/rng",
    "src/problems",
];
const EDGE_CRATES: [&str; 7] = [
    "tokio",
    "axum",
    "iceoryx2",
    "reqwest",
    "prometheus",
    "rusqlite",
    "hyper",
];

/// The crate's edge modules, as a core source would name them.
const EDGE_MODULES: [&str; 9] = [
    "http",
    "runtime",
    "metrics",
    "monitor",
    "ingest",
    "cli",
    "alarms::engine",
    "alarms::notify",
    "alarms::store",
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The edge crates a source text names, ignoring comments.
fn named_edge_crates(text: &str) -> Vec<&'static str> {
    let code: String = text
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    EDGE_CRATES
        .iter()
        .copied()
        .filter(|c| {
            code.contains(&format!("{c}::"))
                || code.contains(&format!("use {c}"))
                || code.contains(&format!("extern crate {c}"))
        })
        .collect()
}

/// The edge modules of the crate a source text names, ignoring comments: as
/// `crate::module`, `rotorwatch::module`, or (inside `alarms`) `super::module`.
fn named_edge_modules(text: &str) -> Vec<&'static str> {
    let code = without_comments(text);
    EDGE_MODULES
        .iter()
        .copied()
        .filter(|m| {
            let sibling = m.strip_prefix("alarms::").map(|s| format!("super::{s}"));
            ["crate::", "rotorwatch::"]
                .iter()
                .any(|root| contains_path(&code, &format!("{root}{m}")))
                || sibling.is_some_and(|s| contains_path(&code, &s))
        })
        .collect()
}

/// Whether `path` occurs in `code` as a whole path segment (so `crate::cli` is not found
/// in `crate::client`).
fn contains_path(code: &str, path: &str) -> bool {
    code.match_indices(path).any(|(at, _)| {
        !code[at + path.len()..]
            .chars()
            .next()
            .is_some_and(|c| c.is_alphanumeric() || c == '_')
    })
}

fn without_comments(text: &str) -> String {
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn core_modules_name_no_io_crate() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in CORE {
        let p = root.join(dir);
        if p.is_dir() {
            rust_files(&p, &mut files);
        } else if p.with_extension("rs").is_file() {
            files.push(p.with_extension("rs"));
        }
    }
    assert!(
        files.len() >= 10,
        "expected the core sources, found {files:?}"
    );
    let mut offences = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for c in named_edge_crates(&text) {
            offences.push(format!(
                "{} names {c}",
                f.strip_prefix(root).unwrap().display()
            ));
        }
        for m in named_edge_modules(&text) {
            offences.push(format!(
                "{} names the edge module {m}",
                f.strip_prefix(root).unwrap().display()
            ));
        }
    }
    assert!(
        offences.is_empty(),
        "core modules must stay pure:\n{}",
        offences.join("\n")
    );
}

#[test]
fn the_check_itself_catches_an_offence() {
    assert_eq!(named_edge_crates("use tokio::sync::mpsc;"), ["tokio"]);
    assert_eq!(
        named_edge_crates("let r = rusqlite::Connection::open(p);"),
        ["rusqlite"]
    );
    assert!(named_edge_crates("// tokio:: is not used here\nfn f() {}").is_empty());
    assert_eq!(
        named_edge_modules("use crate::monitor::report::family_id;"),
        ["monitor"]
    );
    assert_eq!(
        named_edge_modules("use super::store::Store;"),
        ["alarms::store"]
    );
    assert!(named_edge_modules("use crate::client::X; // crate::http").is_empty());
}
