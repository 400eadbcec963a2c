//! What a signature library is built from: the speed grid, the defect sizes, and how each
//! record is simulated. The daemon's configuration embeds a [`LibrarySpec`] as its
//! `[signatures]` table; `rotorwatch signatures build --config FILE` reads the same table.

use crate::problems::Problems;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The `[signatures]` table: how the library is built. Every field has a default, so an
/// empty table is a valid (if generic) library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LibrarySpec {
    /// Lowest grid speed, r/min.
    pub rpm_from: f64,
    /// Highest grid speed, r/min (included when the step lands on it).
    pub rpm_to: f64,
    /// Grid step, r/min.
    pub rpm_step: f64,
    /// Defect (groove) widths simulated for every fault class, m. Two or more, so that a
    /// signature is not the picture of one defect only.
    pub sizes_m: Vec<f64>,
    /// Seconds recorded per signature after the transient.
    pub record_seconds: f64,
    /// Shaft periods of transient discarded before recording (the model starts from its
    /// static equilibrium, so a few dozen suffice).
    pub transient_periods: f64,
    /// Sample rate of the simulated sensor, Hz.
    pub rate_hz: f64,
    /// Sensor background noise, RMS m/s² (the sensor model's `noise_rms`). The default,
    /// 0.2 m/s² (about 20 mg), is a running machine's background; with it the model's
    /// healthy bearing reads normal to the analysis, whereas at 0.05 m/s² its
    /// varying-compliance line (at BPFO) stands out as an outer-race fault would.
    pub noise_rms: f64,
    /// Random cage slip, RMS fraction of the cage speed. Without it a purely periodic
    /// race defect is removed by cepstrum pre-whitening as if it were a gear tone.
    pub slip_rms: f64,
    /// Base seed of the slip and noise generators; each signature derives its own from it.
    pub seed: u64,
    /// The rotor model's parameter file (the format of `config/paper_rig.toml`); absent:
    /// the shipped paper rig. Its `[bearing]` geometry is replaced by each library
    /// bearing's, and its `[defect]`, `[sim]`, `[output]` and `[sensor]` speed, fault and
    /// sensor keys by this table's.
    pub model: Option<PathBuf>,
}

impl Default for LibrarySpec {
    fn default() -> Self {
        LibrarySpec {
            rpm_from: 600.0,
            rpm_to: 1800.0,
            rpm_step: 60.0,
            sizes_m: vec![0.3e-3, 0.6e-3],
            record_seconds: 2.0,
            transient_periods: 50.0,
            rate_hz: 25_600.0,
            noise_rms: 0.2,
            slip_rms: 0.01,
            seed: 1,
            model: None,
        }
    }
}

/// Most grid speeds a library may have (a guard against a step typed in the wrong unit).
pub const MAX_SPEEDS: usize = 400;

impl LibrarySpec {
    /// The grid speeds, r/min, ascending: `rpm_from`, `rpm_from + rpm_step`, … up to
    /// `rpm_to` (within a millionth of a step). Empty when the spec is invalid.
    pub fn speeds_rpm(&self) -> Vec<f64> {
        if !self.validate("").is_empty() {
            return Vec::new();
        }
        let n = ((self.rpm_to - self.rpm_from) / self.rpm_step + 1e-6).floor() as usize + 1;
        (0..n)
            .map(|i| self.rpm_from + i as f64 * self.rpm_step)
            .collect()
    }

    /// Every problem of the spec, each at its key path with `prefix` (e.g. `signatures.`)
    /// before it. Empty when the spec is valid.
    pub fn validate(&self, prefix: &str) -> Problems {
        let mut out = Problems::new();
        let mut bad = |key: &str, msg: String| out.push(format!("{prefix}{key}"), msg);
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.rpm_from) {
            bad(
                "rpm_from",
                format!("must be a positive speed in r/min, got {}", self.rpm_from),
            );
        }
        if !positive(self.rpm_to) {
            bad(
                "rpm_to",
                format!("must be a positive speed in r/min, got {}", self.rpm_to),
            );
        } else if positive(self.rpm_from) && self.rpm_to < self.rpm_from {
            bad(
                "rpm_to",
                format!(
                    "must not be below rpm_from ({}), got {}",
                    self.rpm_from, self.rpm_to
                ),
            );
        }
        if !positive(self.rpm_step) {
            bad(
                "rpm_step",
                format!("must be a positive step in r/min, got {}", self.rpm_step),
            );
        } else if positive(self.rpm_from) && positive(self.rpm_to) {
            let n = (self.rpm_to - self.rpm_from) / self.rpm_step + 1.0;
            if n > MAX_SPEEDS as f64 {
                bad(
                    "rpm_step",
                    format!(
                        "gives {} grid speeds from {} to {} r/min; at most {MAX_SPEEDS}",
                        n.floor(),
                        self.rpm_from,
                        self.rpm_to
                    ),
                );
            }
        }
        if self.sizes_m.is_empty() {
            bad("sizes_m", "needs at least one defect width, m".into());
        }
        for (i, s) in self.sizes_m.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0 && *s < 0.01) {
                bad(
                    &format!("sizes_m[{i}]"),
                    format!("must be a defect width in metres in (0, 0.01), got {s}"),
                );
            }
        }
        for (i, s) in self.sizes_m.iter().enumerate() {
            if self.sizes_m[..i].contains(s) {
                bad(&format!("sizes_m[{i}]"), format!("{s} is listed twice"));
            }
        }
        if !(self.record_seconds.is_finite() && (0.2..=60.0).contains(&self.record_seconds)) {
            bad(
                "record_seconds",
                format!(
                    "must be between 0.2 and 60 s (the envelope spectrum needs some tenths of a second), got {}",
                    self.record_seconds
                ),
            );
        }
        if !(self.transient_periods.is_finite() && self.transient_periods >= 0.0) {
            bad(
                "transient_periods",
                format!(
                    "must be a non-negative number of shaft periods, got {}",
                    self.transient_periods
                ),
            );
        }
        if !(self.rate_hz.is_finite() && self.rate_hz >= 1000.0) {
            bad(
                "rate_hz",
                format!("must be at least 1000 Hz, got {}", self.rate_hz),
            );
        }
        if !(self.noise_rms.is_finite() && self.noise_rms >= 0.0) {
            bad(
                "noise_rms",
                format!("must be a non-negative RMS in m/s², got {}", self.noise_rms),
            );
        }
        if !(self.slip_rms.is_finite() && (0.0..0.2).contains(&self.slip_rms)) {
            bad(
                "slip_rms",
                format!(
                    "must be in [0, 0.2) (a fraction of the cage speed), got {}",
                    self.slip_rms
                ),
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid_and_its_grid_has_21_speeds() {
        let s = LibrarySpec::default();
        assert!(s.validate("signatures.").is_empty());
        let g = s.speeds_rpm();
        assert_eq!(g.len(), 21);
        assert_eq!(g[0], 600.0);
        assert_eq!(*g.last().unwrap(), 1800.0);
    }

    #[test]
    fn every_problem_is_reported_with_its_key_path() {
        let s = LibrarySpec {
            rpm_from: -1.0,
            rpm_step: 0.0,
            sizes_m: vec![0.5e-3, 0.5e-3, -2.0],
            record_seconds: 0.0,
            slip_rms: 0.5,
            ..LibrarySpec::default()
        };
        let p = s.validate("signatures.");
        let keys: Vec<&str> = p.0.iter().map(|m| m.path.as_str()).collect();
        assert_eq!(
            keys,
            [
                "signatures.rpm_from",
                "signatures.rpm_step",
                "signatures.sizes_m[2]",
                "signatures.sizes_m[1]",
                "signatures.record_seconds",
                "signatures.slip_rms"
            ],
            "{p:#?}"
        );
        assert!(s.speeds_rpm().is_empty());
    }

    #[test]
    fn unknown_keys_are_refused_and_missing_ones_default() {
        let s: LibrarySpec = toml::from_str("rpm_from = 1000.0\nrpm_to = 1200.0").unwrap();
        assert_eq!(s.rpm_step, 60.0);
        assert_eq!(s.speeds_rpm(), [1000.0, 1060.0, 1120.0, 1180.0]);
        let e = toml::from_str::<LibrarySpec>("rpm_form = 1000.0").unwrap_err();
        assert!(e.to_string().contains("rpm_form"), "{e}");
    }
}
