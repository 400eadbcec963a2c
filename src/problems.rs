//! The one collector of configuration problems, shared by the daemon configuration
//! ([`crate::config`]), the simulator parameters ([`crate::sim::params`]), the signature
//! library's grid ([`crate::signatures::LibrarySpec`]) and the alarm rules
//! ([`crate::alarms::rules`]): validation reads every raw value, records each problem
//! with its key path, and goes on, so that one run lists everything wrong with a file.
//!
//! Core module: pure and synchronous.

use std::fmt;

/// One problem, at a key path.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Problem {
    /// Where: `channels[1].speed.rpm`, `rotor.M_r[2]`.
    pub path: String,
    /// What is wrong and what would be right.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

/// The problems found so far, in the order found; displayed one per line.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Problems(pub Vec<Problem>);

impl fmt::Display for Problems {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{p}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Problems {}

impl Problems {
    /// No problems yet.
    pub fn new() -> Problems {
        Problems::default()
    }

    /// Records a problem at `path`.
    pub fn push(&mut self, path: impl Into<String>, message: String) {
        self.0.push(Problem {
            path: path.into(),
            message,
        });
    }

    /// True when nothing was found.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// How many were found.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// The problems, in the order found.
    pub fn into_vec(self) -> Vec<Problem> {
        self.0
    }

    /// `value` when nothing was found, else the problems.
    ///
    /// # Errors
    /// The problems found, when there are any.
    pub fn into_result<T>(self, value: T) -> Result<T, Problems> {
        if self.is_empty() {
            Ok(value)
        } else {
            Err(self)
        }
    }

    /// A problem unless `x` is finite.
    pub fn finite(&mut self, path: &str, x: f64) {
        if !x.is_finite() {
            self.push(path, format!("must be a finite number, got {x}"));
        }
    }

    /// A problem unless `x` is finite and above zero.
    pub fn positive(&mut self, path: &str, x: f64, what: &str) {
        if !(x > 0.0 && x.is_finite()) {
            self.push(path, format!("{what} must be positive, got {x}"));
        }
    }

    /// A problem unless `x` is finite and not below zero.
    pub fn non_negative(&mut self, path: &str, x: f64, what: &str) {
        if !(x >= 0.0 && x.is_finite()) {
            self.push(path, format!("{what} must be zero or positive, got {x}"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_problem_is_kept_with_its_path_in_order() {
        let mut p = Problems::new();
        p.positive("rotor.M_r[2]", -3.0, "mass");
        p.finite("dt", f64::NAN);
        p.non_negative("damping", 0.0, "damping");
        p.push("channels[1].stream", "names no stream".into());
        assert_eq!(p.len(), 3);
        assert_eq!(
            p.to_string(),
            "rotor.M_r[2]: mass must be positive, got -3\ndt: must be a finite number, got NaN\n\
             channels[1].stream: names no stream"
        );
        assert_eq!(p.clone().into_result(()), Err(p));
        assert_eq!(Problems::new().into_result(7), Ok(7));
    }
}
