//! The signature library file and its in-memory index.
//!
//! # File format, version 2
//!
//! One JSON object (UTF-8), by default `rotorwatch-data/signatures.json`:
//!
//! ```text
//! {
//!   "format": "rotorwatch-signatures",     // what the file is
//!   "format_version": 2,                    // this layout; another number is refused
//!   "software_version": "0.1.0",            // rotorwatch that built it
//!   "chain_revision": "1",                  // the analysis-chain version (CHAIN_VERSION)
//!   "created_unix_s": 1765530000,
//!   "parameter_hash": "9f3c…",              // FNV-1a 64 of spec + model + analysis
//!   "spec": { … },                          // the [signatures] table it was built from
//!   "model_source": "built-in config/paper_rig.toml",
//!   "model_hash": "…",                      // FNV-1a 64 of the model parameter text
//!   "analysis": "Settings { … }",           // the analysis settings of every record
//!   "slots": ["BPFO", "2xBPFO", …],         // the layout of every vector (26 lines)
//!   "bearings": [ {
//!       "name": "cwru-6205", "designation": "…",
//!       "orders": [FTF, BSF, BPFO, BPFI],   // per shaft revolution
//!       "signatures": [ {
//!           "rpm": 1750.0, "class": "outer", "size_m": 0.0003,
//!           "key": "…",                     // hash of every input of this entry
//!           "evidence": [30000, …],         // evidence per slot, hundredths of −log10 p
//!           "line_threshold": 512,          // the record's significance threshold, same unit
//!           "verdict": "outer_race",        // what the analysis itself concluded
//!           "kurtosis": 7.3
//!       }, … ] } ],
//!   "checksum": "…"                         // FNV-1a 64 of the signatures' content
//! }
//! ```
//!
//! A library is refused on load when the file is missing, is not JSON of this shape, has
//! another `format_version`, a `parameter_hash` that does not follow from its own spec
//! and model hash, or a `checksum` that does not match its content (an edit or a torn
//! write). [`Library::check_parameters`] refuses one built for other parameters or by
//! another revision of the simulator and analysis chain ([`crate::CHAIN_VERSION`]).
//!
//! Version 1 had no `chain_revision`: a library built before the analysis changed was
//! reused as if it were current. Version 1 files are refused, with the advice to rebuild.

use super::spec::LibrarySpec;
use super::vector::{Evidence, SLOTS, Vector, profile, slot_labels};
use crate::bearing::BearingGeometry;
use crate::diagnosis::{FaultClass, Settings};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The layout version this build writes and reads.
pub const FORMAT_VERSION: u32 = 2;

/// The `format` value of a library file.
pub const FORMAT_NAME: &str = "rotorwatch-signatures";

/// Where the CLI keeps the library, relative to the working directory (the daemon uses
/// `<data_dir>/signatures.json`).
pub const DEFAULT_LIBRARY_PATH: &str = "rotorwatch-data/signatures.json";

/// The software version written into libraries and entry keys.
pub const SOFTWARE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The analysis-chain version ([`crate::CHAIN_VERSION`]) as libraries and entry keys write
/// it: between releases the crate version stays while the chain changes, and a signature
/// made by another chain than the one that matches against it would be stale without
/// saying so.
pub fn chain_revision() -> String {
    crate::CHAIN_VERSION.to_string()
}

/// The command that builds the library `path` for `bearings` with the default grid (the
/// library `analyze` reads): the hint printed where a library is missing or unusable.
pub fn build_command(path: &Path, bearings: &[&str]) -> String {
    let mut cmd = String::from("rotorwatch signatures build");
    for b in bearings {
        cmd.push_str(" --bearing ");
        cmd.push_str(b);
    }
    if path != Path::new(DEFAULT_LIBRARY_PATH) {
        cmd.push_str(" --library ");
        cmd.push_str(&path.display().to_string());
    }
    cmd
}

/// Why a library could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// No file at the path.
    #[error("no signature library at {}", path.display())]
    Missing {
        /// The path.
        path: PathBuf,
    },
    /// The file could not be read or written.
    #[error("signature library {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a library of this format, or its content does not check.
    #[error("signature library {path} is corrupt: {detail}")]
    Corrupt {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The file has another format version.
    #[error(
        "signature library {} has format version {found}, this rotorwatch reads version {expected}",
        path.display()
    )]
    OtherVersion {
        /// The path.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The library was built for other parameters than the ones in force.
    #[error(
        "signature library {} was built for other parameters ({detail})",
        path.display()
    )]
    OtherParameters {
        /// The path.
        path: PathBuf,
        /// What differs.
        detail: String,
    },
}

/// The fault classes a library holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SignatureClass {
    /// A healthy bearing (the model still shows its varying-compliance lines).
    Healthy,
    /// Outer-race defect.
    Outer,
    /// Inner-race defect.
    Inner,
    /// Ball defect.
    Ball,
}

impl SignatureClass {
    /// Every class, in the order they are built and reported.
    pub const ALL: [SignatureClass; 4] = [
        SignatureClass::Healthy,
        SignatureClass::Outer,
        SignatureClass::Inner,
        SignatureClass::Ball,
    ];

    /// The diagnosis class it stands for.
    pub fn fault_class(self) -> FaultClass {
        match self {
            SignatureClass::Healthy => FaultClass::Normal,
            SignatureClass::Outer => FaultClass::OuterRace,
            SignatureClass::Inner => FaultClass::InnerRace,
            SignatureClass::Ball => FaultClass::Ball,
        }
    }

    /// The simulator's defect kind (`none`, `outer`, `inner`, `ball`).
    pub fn sim_kind(self) -> &'static str {
        match self {
            SignatureClass::Healthy => "none",
            SignatureClass::Outer => "outer",
            SignatureClass::Inner => "inner",
            SignatureClass::Ball => "ball",
        }
    }
}

/// One signature: the indicator vector of one simulated record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Signature {
    /// Shaft speed, r/min.
    pub rpm: f64,
    /// Fault class.
    pub class: SignatureClass,
    /// Defect width, m (absent for healthy).
    pub size_m: Option<f64>,
    /// Hash of every input of this entry (parameters, bearing, speed, class, size,
    /// software and format version): an entry with the same key is reused by a rebuild.
    pub key: String,
    /// Evidence of each slot's line (−log10 p, see [`super::vector`]) in hundredths:
    /// integers, so that the file reads back bit for bit and its checksum holds.
    pub evidence: Vec<u16>,
    /// The record's single-line significance threshold, hundredths of evidence.
    pub line_threshold: u16,
    /// The class the analysis itself gave the simulated record (its `id`).
    pub verdict: String,
    /// Kurtosis of the simulated record, to three decimals.
    pub kurtosis: f64,
}

/// The signatures of one bearing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BearingSignatures {
    /// Catalogue name.
    pub name: String,
    /// Designation.
    pub designation: String,
    /// Defect orders FTF, BSF, BPFO, BPFI (multiples of the shaft speed).
    pub orders: [f64; 4],
    /// Every signature, by speed, class and size.
    pub signatures: Vec<Signature>,
}

/// The whole file (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LibraryFile {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`] for this build.
    pub format_version: u32,
    /// The rotorwatch that built it.
    pub software_version: String,
    /// [`chain_revision`] of the rotorwatch that built it.
    pub chain_revision: String,
    /// When it was built, UNIX seconds.
    pub created_unix_s: u64,
    /// Hash of the spec, the model and the analysis settings.
    pub parameter_hash: String,
    /// The spec it was built from.
    pub spec: LibrarySpec,
    /// Where the model parameters came from.
    pub model_source: String,
    /// Hash of the model parameter text.
    pub model_hash: String,
    /// The analysis settings, as text.
    pub analysis: String,
    /// Labels of the vector slots.
    pub slots: Vec<String>,
    /// The signatures, per bearing.
    pub bearings: Vec<BearingSignatures>,
    /// Hash of `bearings` as serialised.
    pub checksum: String,
}

/// FNV-1a, 64 bits: a small, stable, dependency-free hash for keys and checksums (not a
/// defence against tampering, only against accidents).
#[derive(Debug, Clone, Copy)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    /// Adds bytes.
    pub fn bytes(mut self, b: &[u8]) -> Self {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }

    /// Adds a string, length-prefixed so that concatenations differ.
    pub fn str(self, s: &str) -> Self {
        self.bytes(&(s.len() as u64).to_le_bytes())
            .bytes(s.as_bytes())
    }

    /// Adds a number by its bits.
    pub fn f64(self, v: f64) -> Self {
        self.bytes(&v.to_bits().to_le_bytes())
    }

    /// The hash as 16 hex digits.
    pub fn hex(self) -> String {
        format!("{:016x}", self.0)
    }

    /// The hash.
    pub fn value(self) -> u64 {
        self.0
    }
}

/// The analysis settings every signature is made with (those of live data).
pub fn analysis_settings() -> Settings {
    Settings::default()
}

/// The parameter hash of a library: its spec, its model text's hash, the analysis
/// settings and the format version.
pub fn parameter_hash(spec: &LibrarySpec, model_hash: &str) -> String {
    let spec_json = serde_json::to_string(spec).unwrap_or_default();
    Fnv::default()
        .str(&spec_json)
        .str(model_hash)
        .str(&format!("{:?}", analysis_settings()))
        .bytes(&FORMAT_VERSION.to_le_bytes())
        .hex()
}

/// Hash of a model parameter text.
pub fn model_hash(model_toml: &str) -> String {
    Fnv::default().str(model_toml).hex()
}

/// A bearing's geometry as library orders.
pub fn orders_of(g: &BearingGeometry) -> [f64; 4] {
    let o = g.orders();
    [o.ftf, o.bsf, o.bpfo, o.bpfi]
}

/// The signatures of one bearing, arranged for matching: per class and size, one vector
/// per grid speed.
#[derive(Debug, Clone)]
pub(crate) struct BearingIndex {
    pub(crate) name: String,
    pub(crate) orders: [f64; 4],
    pub(crate) speeds: Vec<f64>,
    /// (class, size, vector per speed); a missing speed is `None`.
    pub(crate) tracks: Vec<(SignatureClass, Option<f64>, Vec<Option<Vector>>)>,
}

/// A loaded, checked signature library.
#[derive(Debug, Clone)]
pub struct Library {
    file: LibraryFile,
    path: PathBuf,
    pub(crate) index: Vec<BearingIndex>,
    pub(crate) labels: Vec<String>,
}

impl Library {
    /// Loads and checks the library at `path`.
    ///
    /// # Errors
    /// [`LibraryError::Missing`], [`LibraryError::Io`], [`LibraryError::Corrupt`] (not
    /// JSON, not this format, content that does not match its checksum or parameter
    /// hash), [`LibraryError::OtherVersion`].
    pub fn load(path: &Path) -> Result<Library, LibraryError> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(LibraryError::Missing {
                    path: path.to_path_buf(),
                });
            }
            Err(source) => {
                return Err(LibraryError::Io {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        Library::from_bytes(&bytes, path)
    }

    /// Parses and checks a library from its bytes; `path` names it in errors.
    ///
    /// # Errors
    /// As [`Library::load`], except the I/O errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Library, LibraryError> {
        let corrupt = |detail: String| LibraryError::Corrupt {
            path: path.to_path_buf(),
            detail,
        };
        // The version first, so that a file of another layout says so rather than
        // failing on a field it does not have.
        #[derive(Deserialize)]
        struct Probe {
            format: Option<String>,
            format_version: Option<u32>,
        }
        let probe: Probe = serde_json::from_slice(bytes)
            .map_err(|e| corrupt(format!("not a JSON object ({e})")))?;
        if probe.format.as_deref() != Some(FORMAT_NAME) {
            return Err(corrupt(format!(
                "\"format\" is {:?}, expected {FORMAT_NAME:?}",
                probe.format.unwrap_or_default()
            )));
        }
        match probe.format_version {
            Some(FORMAT_VERSION) => {}
            Some(found) => {
                return Err(LibraryError::OtherVersion {
                    path: path.to_path_buf(),
                    found,
                    expected: FORMAT_VERSION,
                });
            }
            None => return Err(corrupt("no \"format_version\"".into())),
        }
        let file: LibraryFile = serde_json::from_slice(bytes).map_err(|e| {
            corrupt(format!(
                "does not fit format version {FORMAT_VERSION} ({e})"
            ))
        })?;
        let sum = checksum(&file.bearings);
        if sum != file.checksum {
            return Err(corrupt(format!(
                "checksum {} does not match the content ({sum}): the file was edited or cut short",
                file.checksum
            )));
        }
        let expected = parameter_hash(&file.spec, &file.model_hash);
        if expected != file.parameter_hash {
            return Err(corrupt(format!(
                "parameter hash {} does not follow from its spec and model ({expected})",
                file.parameter_hash
            )));
        }
        let problems = file.spec.validate("spec.");
        if !problems.is_empty() {
            let listed: Vec<String> = problems.0.iter().map(ToString::to_string).collect();
            return Err(corrupt(listed.join("; ")));
        }
        if file.slots != slot_labels() {
            return Err(corrupt(format!(
                "its {} vector slots are not the {SLOTS} lines this rotorwatch tests",
                file.slots.len()
            )));
        }
        Library::from_file(file, path).map_err(corrupt)
    }

    /// Indexes a file's content; the error says what is inconsistent.
    pub(crate) fn from_file(file: LibraryFile, path: &Path) -> Result<Library, String> {
        let mut index = Vec::with_capacity(file.bearings.len());
        for (bi, b) in file.bearings.iter().enumerate() {
            if !b.orders.iter().all(|o| o.is_finite() && *o > 0.0) {
                return Err(format!("bearings[{bi}].orders: not positive numbers"));
            }
            let mut speeds: Vec<f64> = b.signatures.iter().map(|s| s.rpm).collect();
            if speeds.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
                return Err(format!("bearings[{bi}]: a signature speed is not positive"));
            }
            speeds.sort_by(f64::total_cmp);
            speeds.dedup();
            let mut tracks: Vec<(SignatureClass, Option<f64>, Vec<Option<Vector>>)> = Vec::new();
            for (si, s) in b.signatures.iter().enumerate() {
                if s.evidence.len() != SLOTS {
                    return Err(format!(
                        "bearings[{bi}].signatures[{si}].evidence: needs {SLOTS} values, has {}",
                        s.evidence.len()
                    ));
                }
                let v = profile(&s.evidence_values(), s.threshold());
                let at = speeds
                    .iter()
                    .position(|&r| r == s.rpm)
                    .expect("speed listed above");
                let track = match tracks
                    .iter_mut()
                    .position(|t| t.0 == s.class && t.1 == s.size_m)
                {
                    Some(i) => &mut tracks[i],
                    None => {
                        tracks.push((s.class, s.size_m, vec![None; speeds.len()]));
                        tracks.last_mut().expect("just pushed")
                    }
                };
                if track.2[at].is_some() {
                    return Err(format!(
                        "bearings[{bi}].signatures[{si}]: a second {:?} signature at {} r/min",
                        s.class, s.rpm
                    ));
                }
                track.2[at] = Some(v);
            }
            tracks.sort_by(|a, b| {
                a.0.cmp(&b.0)
                    .then(a.1.unwrap_or(0.0).total_cmp(&b.1.unwrap_or(0.0)))
            });
            index.push(BearingIndex {
                name: b.name.clone(),
                orders: b.orders,
                speeds,
                tracks,
            });
        }
        Ok(Library {
            labels: file.slots.clone(),
            file,
            path: path.to_path_buf(),
            index,
        })
    }

    /// Writes the library to `path` (creating its folder), through a temporary file
    /// renamed into place so that a reader never sees half a library.
    ///
    /// # Errors
    /// [`LibraryError::Io`] when the folder or the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), LibraryError> {
        let io = |source| LibraryError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let text = serde_json::to_vec(&self.file).map_err(|e| io(std::io::Error::other(e)))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Refuses a library built for other parameters than `spec` with `model_toml`.
    ///
    /// # Errors
    /// [`LibraryError::OtherParameters`] naming what differs.
    pub fn check_parameters(
        &self,
        spec: &LibrarySpec,
        model_toml: &str,
    ) -> Result<(), LibraryError> {
        let other = |detail: String| LibraryError::OtherParameters {
            path: self.path.clone(),
            detail,
        };
        if self.file.chain_revision != chain_revision() {
            return Err(other(format!(
                "another revision of the simulator or the analysis chain: {}, this rotorwatch {}",
                self.file.chain_revision,
                chain_revision()
            )));
        }
        if self.file.model_hash != model_hash(model_toml) {
            return Err(other("another rotor model".into()));
        }
        if &self.file.spec != spec {
            let a = serde_json::to_value(&self.file.spec).unwrap_or_default();
            let b = serde_json::to_value(spec).unwrap_or_default();
            let keys: Vec<String> = match (a, b) {
                (serde_json::Value::Object(a), serde_json::Value::Object(b)) => a
                    .iter()
                    .filter(|(k, v)| b.get(*k) != Some(v))
                    .map(|(k, _)| format!("signatures.{k}"))
                    .collect(),
                _ => Vec::new(),
            };
            return Err(other(format!("{} differ", keys.join(", "))));
        }
        if self.file.parameter_hash != parameter_hash(spec, &model_hash(model_toml)) {
            return Err(other("other analysis settings".into()));
        }
        Ok(())
    }

    /// The file content (provenance, spec, every signature).
    pub fn file(&self) -> &LibraryFile {
        &self.file
    }

    /// Where it was loaded from (or is to be saved).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The signatures of `bearing`, if the library has it.
    pub fn bearing(&self, bearing: &str) -> Option<&BearingSignatures> {
        self.file.bearings.iter().find(|b| b.name == bearing)
    }

    /// Names of the bearings in the library.
    pub fn bearing_names(&self) -> Vec<&str> {
        self.file.bearings.iter().map(|b| b.name.as_str()).collect()
    }

    /// Builds a library from its parts (used by the builder), with its hashes.
    pub(crate) fn assemble(
        spec: &LibrarySpec,
        model_source: &str,
        model_toml: &str,
        bearings: Vec<BearingSignatures>,
        created_unix_s: u64,
        path: &Path,
    ) -> Library {
        let mh = model_hash(model_toml);
        let file = LibraryFile {
            format: FORMAT_NAME.into(),
            format_version: FORMAT_VERSION,
            software_version: SOFTWARE_VERSION.into(),
            chain_revision: chain_revision(),
            created_unix_s,
            parameter_hash: parameter_hash(spec, &mh),
            spec: spec.clone(),
            model_source: model_source.into(),
            model_hash: mh,
            analysis: format!("{:?}", analysis_settings()),
            slots: slot_labels(),
            checksum: checksum(&bearings),
            bearings,
        };
        Library::from_file(file, path).expect("the builder writes a consistent library")
    }
}

/// Evidence is stored in hundredths.
pub const EVIDENCE_SCALE: f32 = 100.0;

/// Evidence as stored: hundredths, saturating at 655.35 (the analysis caps it at 300).
pub fn quantize(e: f64) -> u16 {
    (e.max(0.0) * f64::from(EVIDENCE_SCALE))
        .round()
        .min(f64::from(u16::MAX)) as u16
}

impl Signature {
    /// The evidence per slot.
    pub fn evidence_values(&self) -> Evidence {
        let mut e = [0f32; SLOTS];
        for (o, &q) in e.iter_mut().zip(&self.evidence) {
            *o = f32::from(q) / EVIDENCE_SCALE;
        }
        e
    }

    /// The single-line threshold of the record.
    pub fn threshold(&self) -> f64 {
        f64::from(self.line_threshold) / f64::from(EVIDENCE_SCALE)
    }

    /// The indicator vector (strength per slot).
    pub fn vector(&self) -> Vector {
        profile(&self.evidence_values(), self.threshold())
    }
}

/// The checksum of the signatures. It hashes a canonical text, not the JSON as parsed,
/// because a JSON reader may return a decimal one unit in the last place away from the
/// number written; every number hashed here is an integer, or a decimal written with far
/// fewer digits than the precision it is hashed at.
fn checksum(bearings: &[BearingSignatures]) -> String {
    let mut h = Fnv::default();
    for b in bearings {
        h = h.str(&b.name).str(&b.designation);
        for o in b.orders {
            h = h.str(&format!("{o:.9}"));
        }
        for s in &b.signatures {
            h = h
                .str(&format!("{:.6}", s.rpm))
                .str(s.class.sim_kind())
                .str(&s.size_m.map_or("-".into(), |v| format!("{v:.9}")))
                .str(&s.key)
                .str(&s.verdict)
                .str(&format!("{:.6}", s.kurtosis));
            h = h.bytes(&s.line_threshold.to_le_bytes());
            for &v in &s.evidence {
                h = h.bytes(&v.to_le_bytes());
            }
        }
    }
    h.hex()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Library {
        let sig = |rpm: f64, class, size_m, s: f64| Signature {
            rpm,
            class,
            size_m,
            key: format!("{rpm}"),
            evidence: vec![quantize(s); SLOTS],
            line_threshold: 500,
            verdict: "normal".into(),
            kurtosis: 3.0,
        };
        let b = BearingSignatures {
            name: "paper".into(),
            designation: "test".into(),
            orders: [0.42, 3.17, 7.19, 9.81],
            signatures: vec![
                sig(600.0, SignatureClass::Healthy, None, 1.0),
                sig(700.0, SignatureClass::Healthy, None, 2.0),
                sig(600.0, SignatureClass::Outer, Some(3e-4), 90.0),
            ],
        };
        Library::assemble(
            &LibrarySpec::default(),
            "test",
            "model",
            vec![b],
            0,
            Path::new("x.json"),
        )
    }

    #[test]
    fn a_library_survives_its_own_round_trip() {
        let lib = tiny();
        let bytes = serde_json::to_vec(lib.file()).unwrap();
        let back = Library::from_bytes(&bytes, Path::new("x.json")).unwrap();
        assert_eq!(back.file(), lib.file());
        assert_eq!(back.index[0].speeds, [600.0, 700.0]);
        assert_eq!(back.index[0].tracks.len(), 2);
        assert!(back.index[0].tracks[1].2[1].is_none(), "no outer at 700");
    }

    #[test]
    fn corruption_and_other_versions_are_told_apart() {
        let lib = tiny();
        let text = serde_json::to_string(lib.file()).unwrap();
        let p = Path::new("x.json");
        let e = Library::from_bytes(&text.as_bytes()[..text.len() / 2], p).unwrap_err();
        assert!(matches!(e, LibraryError::Corrupt { .. }), "{e}");
        let edited = text.replacen("9000", "8000", 1);
        assert_ne!(edited, text);
        let e = Library::from_bytes(edited.as_bytes(), p).unwrap_err();
        assert!(e.to_string().contains("checksum"), "{e}");
        let v1 = text.replacen("\"format_version\":2", "\"format_version\":1", 1);
        assert_ne!(v1, text);
        let e = Library::from_bytes(v1.as_bytes(), p).unwrap_err();
        assert!(
            matches!(e, LibraryError::OtherVersion { found: 1, .. }),
            "{e}"
        );
        let spec = text.replacen("\"seed\":1", "\"seed\":2", 1);
        let e = Library::from_bytes(spec.as_bytes(), p).unwrap_err();
        assert!(e.to_string().contains("parameter hash"), "{e}");
        let e = Library::from_bytes(b"{\"format\":\"other\"}", p).unwrap_err();
        assert!(
            e.to_string().contains("expected \"rotorwatch-signatures\""),
            "{e}"
        );
    }

    #[test]
    fn other_parameters_are_named() {
        let lib = tiny();
        assert!(
            lib.check_parameters(&LibrarySpec::default(), "model")
                .is_ok()
        );
        let spec = LibrarySpec {
            rpm_to: 1500.0,
            ..LibrarySpec::default()
        };
        let e = lib
            .check_parameters(&spec, "model")
            .unwrap_err()
            .to_string();
        assert!(e.contains("signatures.rpm_to differ"), "{e}");
        let e = lib
            .check_parameters(&LibrarySpec::default(), "other model")
            .unwrap_err()
            .to_string();
        assert!(e.contains("another rotor model"), "{e}");
        let mut stale = lib.clone();
        stale.file.chain_revision = "0000000000000000".into();
        let e = stale
            .check_parameters(&LibrarySpec::default(), "model")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("another revision of the simulator or the analysis chain"),
            "{e}"
        );
    }
}
