//! The README as a user reads it: small enough to read, self-contained, and its
//! walk-through runs as written. The steps that need no daemon are run here with the
//! binary cargo built (the first step's commands, and the walk-through's configuration
//! through `check-config`); the daemon steps are covered by `tests/serve.rs` and
//! `tests/alarms.rs`.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

/// The README's size limit, bytes.
const MAX_README_BYTES: usize = 20_000;

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md"))
        .expect("README.md")
}

/// The text between two headings of the README.
fn section<'a>(text: &'a str, from: &str, to: &str) -> &'a str {
    let start = text
        .find(from)
        .unwrap_or_else(|| panic!("no {from:?} in README.md"));
    let end = text[start..]
        .find(to)
        .unwrap_or_else(|| panic!("no {to:?} after {from:?} in README.md"));
    &text[start..start + end]
}

/// The fenced code blocks of `text`: (language, body).
fn code_blocks(text: &str) -> Vec<(String, String)> {
    let mut blocks = Vec::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let Some(lang) = line.strip_prefix("```") else {
            continue;
        };
        let body: Vec<&str> = lines.by_ref().take_while(|l| *l != "```").collect();
        blocks.push((lang.to_string(), body.join("\n") + "\n"));
    }
    blocks
}

fn walk_through() -> Vec<(String, String)> {
    let text = readme();
    code_blocks(section(
        &text,
        "## A ten-minute walk-through",
        "## Configuration in short",
    ))
}

#[test]
fn the_readme_is_short_and_refers_to_nothing_outside_the_repository() {
    let text = readme();
    assert!(
        text.len() <= MAX_README_BYTES,
        "README.md is {} bytes, more than {MAX_README_BYTES}",
        text.len()
    );
    // A link out of the clone, or to a design note a user of the repository does not have.
    for outside in ["](../", "](/", "DESIGN.md"] {
        assert!(!text.contains(outside), "README.md refers to {outside:?}");
    }
}

#[test]
fn the_walk_through_configuration_passes_check_config() {
    let blocks = walk_through();
    let (_, config) = blocks
        .iter()
        .find(|(lang, _)| lang == "toml")
        .expect("a TOML block in the walk-through");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("walk.toml");
    std::fs::write(&path, config).unwrap();
    let out = Command::new(BIN)
        .arg("check-config")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check-config of the walk-through's walk.toml: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_first_walk_through_step_prints_the_verdict_the_readme_shows() {
    let blocks = walk_through();
    let (_, commands) = &blocks[0];
    let (lang, shown) = &blocks[1];
    assert_eq!(
        lang, "text",
        "the first commands are followed by their output"
    );
    let dir = tempfile::tempdir().unwrap();
    let mut last = String::new();
    for line in commands.lines().filter(|l| !l.trim().is_empty()) {
        let words: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(
            words[0], "rotorwatch",
            "a plain rotorwatch command: {line:?}"
        );
        let out = Command::new(BIN)
            .args(&words[1..])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{line}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        last = String::from_utf8_lossy(&out.stdout).into_owned();
    }
    for expected in shown.lines().filter(|l| !l.trim().is_empty()) {
        assert!(
            last.lines().any(|l| l.trim_end() == expected.trim_end()),
            "the README shows {expected:?}; the command printed:\n{last}"
        );
    }
}
