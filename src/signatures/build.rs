//! Building a library: one simulated record per bearing, grid speed, class and size, each
//! passed through the analysis chain of live data, in parallel on std threads. An entry
//! whose inputs did not change (same key, see [`entry_key`]) is taken from the previous
//! library instead of being simulated again.

use super::library::{
    BearingSignatures, FORMAT_VERSION, Fnv, Library, SOFTWARE_VERSION, Signature, SignatureClass,
    analysis_settings, chain_revision, orders_of, quantize,
};
use super::spec::LibrarySpec;
use super::vector::evidence_of;
use crate::bearing::{BearingGeometry, Catalogue};
use crate::diagnosis::{Analyzer, Window};
use crate::problems::Problems;
use crate::sim::params::RawParams;
use crate::sim::{self, Params, ParamsError};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

/// What to build.
#[derive(Debug, Clone, Copy)]
pub struct BuildRequest<'a> {
    /// The `[signatures]` table.
    pub spec: &'a LibrarySpec,
    /// The rotor model's parameter text (the format of `config/paper_rig.toml`).
    pub model_toml: &'a str,
    /// Where that text came from, for the provenance.
    pub model_source: &'a str,
    /// Where the bearing names resolve.
    pub catalogue: &'a Catalogue,
    /// The bearings to build, by catalogue name.
    pub bearings: &'a [String],
    /// A previous library whose unchanged entries are reused.
    pub previous: Option<&'a Library>,
    /// Worker threads (at least 1).
    pub threads: usize,
    /// Where the library will be saved (it names the library in later errors).
    pub path: &'a Path,
    /// Creation time written into the file, UNIX seconds.
    pub created_unix_s: u64,
}

/// Progress of a build, reported after every entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildProgress {
    /// Entries finished (simulated or reused).
    pub done: usize,
    /// Entries in all.
    pub total: usize,
    /// Of the finished, how many were reused.
    pub reused: usize,
}

/// A built library and what it took.
#[derive(Debug, Clone)]
pub struct Built {
    /// The library (not yet saved).
    pub library: Library,
    /// Entries simulated.
    pub simulated: usize,
    /// Entries reused from the previous library.
    pub reused: usize,
}

/// The problems one per line, each line but the first indented as the error lists them.
fn indented(p: &Problems) -> String {
    p.0.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("\n  ")
}

/// The problems of an entry's parameters, each at its parameter path (`sim.dt`); a
/// problem of no single parameter has an empty path.
fn param_problems(e: ParamsError) -> Problems {
    match e {
        ParamsError::Invalid(list) => list,
        other => {
            let mut p = Problems::new();
            p.push("", other.to_string());
            p
        }
    }
}

/// A parameter path under the entry it belongs to: `paper at 600 r/min, …: sim.dt`.
fn under_entry(entry: &str, path: &str) -> String {
    if path.is_empty() {
        entry.to_string()
    } else {
        format!("{entry}: {path}")
    }
}

/// Why a build did not finish.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The spec, the model or a bearing is invalid; every problem is listed.
    #[error("cannot build the signature library, {} problem(s):\n  {}", .0.len(), indented(.0))]
    Invalid(Problems),
    /// A simulation failed (static solve, step too large for a bearing).
    #[error("simulating {entry}: {detail}")]
    Simulation {
        /// Which entry.
        entry: String,
        /// What failed.
        detail: String,
    },
}

/// One entry to produce.
#[derive(Debug, Clone)]
struct Job {
    bearing: usize,
    rpm: f64,
    class: SignatureClass,
    size_m: Option<f64>,
    key: String,
    seed: u64,
}

impl Job {
    fn describe(&self, bearings: &[String]) -> String {
        format!(
            "{} at {} r/min, {}{}",
            bearings[self.bearing],
            self.rpm,
            self.class.sim_kind(),
            self.size_m
                .map_or(String::new(), |s| format!(" {:.3} mm", s * 1e3))
        )
    }
}

/// The key of an entry: a hash of everything its record depends on — the model text,
/// the simulation part of the spec (not the grid or the list of sizes, so a wider grid
/// reuses the speeds it already has), the analysis settings, the bearing's geometry, the
/// speed, class and size, the software and format versions, and the revision of the
/// simulator and analysis chain.
pub fn entry_key(
    spec: &LibrarySpec,
    model_toml: &str,
    g: &BearingGeometry,
    rpm: f64,
    class: SignatureClass,
    size_m: Option<f64>,
) -> String {
    Fnv::default()
        .str(SOFTWARE_VERSION)
        .str(&chain_revision())
        .bytes(&FORMAT_VERSION.to_le_bytes())
        .str(model_toml)
        .f64(spec.record_seconds)
        .f64(spec.transient_periods)
        .f64(spec.rate_hz)
        .f64(spec.noise_rms)
        .f64(spec.slip_rms)
        .bytes(&spec.seed.to_le_bytes())
        .str(&format!("{:?}", analysis_settings()))
        .str(&g.name)
        .f64(g.ball_diameter_m)
        .f64(g.pitch_diameter_m)
        .bytes(&g.n_elements.to_le_bytes())
        .bytes(&g.rows.to_le_bytes())
        .f64(g.contact_angle_rad)
        .f64(rpm)
        .str(class.sim_kind())
        .f64(size_m.unwrap_or(0.0))
        .hex()
}

/// The seed of an entry's slip and noise generators: the spec's base seed with the
/// bearing, speed, class and size, and nothing else. The entry's key also holds the
/// software version and the chain revision, so that a new revision rebuilds the library;
/// the seed does not, so that a revision which changes no result (a comment, a test, a
/// refactor) rebuilds the same library, and a figure measured on it stays comparable
/// across revisions.
pub fn record_seed(
    base: u64,
    bearing: &str,
    rpm: f64,
    class: SignatureClass,
    size_m: Option<f64>,
) -> u64 {
    Fnv::default()
        .bytes(&base.to_le_bytes())
        .str(bearing)
        .f64(rpm)
        .str(class.sim_kind())
        .f64(size_m.unwrap_or(0.0))
        .value()
}

/// The simulator parameters of one entry: the model text with the bearing, speed, fault
/// and sensor of the entry.
fn entry_params(
    base: &RawParams,
    spec: &LibrarySpec,
    catalogue: &Catalogue,
    bearing: &str,
    job: &Job,
) -> Result<Params, ParamsError> {
    let mut raw = base.clone();
    raw.bearing.name = Some(bearing.to_string());
    raw.bearing.Z = None;
    raw.bearing.d_ball = None;
    raw.bearing.D_pitch = None;
    raw.bearing.alpha = None;
    raw.bearing.slip_rms = spec.slip_rms;
    raw.bearing.slip_seed = job.seed;
    raw.defect.kind = job.class.sim_kind().into();
    raw.defect.enabled = None;
    raw.defect.bearing = 1;
    if let Some(s) = job.size_m {
        raw.defect.width = s;
    }
    raw.sim.rpm = job.rpm;
    raw.sim.record_seconds = spec.record_seconds;
    raw.sim.transient_periods = spec.transient_periods;
    // The sensor on the faulty bearing, vertical, as an accelerometer sees it.
    raw.output.node = "r1".into();
    raw.output.direction = "y".into();
    raw.output.quantity = "acceleration".into();
    raw.output.rate_hz = spec.rate_hz;
    raw.sensor.enabled = true;
    raw.sensor.noise_rms = spec.noise_rms;
    raw.sensor.seed = job.seed.wrapping_add(0x5eed);
    Params::from_raw(&raw, catalogue)
}

/// One record as the library simulates it: the model of `model_toml` with `bearing` of
/// `catalogue`, at `rpm`, with `class` of width `size_m` (ignored for healthy), the
/// sensor noise and slip of `spec`, and `seed` for both. Returns the samples (m/s²) and
/// their rate. Tests use it to make records the library has not seen (other speeds,
/// sizes and seeds).
///
/// # Errors
/// [`BuildError::Invalid`] for parameters the simulator refuses,
/// [`BuildError::Simulation`] when the simulation fails.
#[allow(clippy::too_many_arguments)]
pub fn simulate_record(
    spec: &LibrarySpec,
    model_toml: &str,
    catalogue: &Catalogue,
    bearing: &str,
    rpm: f64,
    class: SignatureClass,
    size_m: f64,
    seed: u64,
) -> Result<(Vec<f32>, f64), BuildError> {
    let base: RawParams = toml::from_str(model_toml).map_err(|e| {
        let mut p = Problems::new();
        p.push("model parameters", e.to_string());
        BuildError::Invalid(p)
    })?;
    let job = Job {
        bearing: 0,
        rpm,
        class,
        size_m: (class != SignatureClass::Healthy).then_some(size_m),
        key: String::new(),
        seed,
    };
    let params = entry_params(&base, spec, catalogue, bearing, &job).map_err(|e| {
        let entry = job.describe(&[bearing.to_string()]);
        let mut p = Problems::new();
        for found in param_problems(e).into_vec() {
            p.push(under_entry(&entry, &found.path), found.message);
        }
        BuildError::Invalid(p)
    })?;
    let entry = || job.describe(&[bearing.to_string()]);
    record(&params).map_err(|detail| BuildError::Simulation {
        entry: entry(),
        detail,
    })
}

/// Runs the simulator of `params` and applies its sensor model.
fn record(params: &Params) -> Result<(Vec<f32>, f64), String> {
    let run = sim::run(params, &[params.output], &mut |_, _| {}).map_err(|e| e.to_string())?;
    let mut out = run
        .signals
        .into_iter()
        .next()
        .ok_or("the simulation recorded no signal")?;
    if let Some(sensor) = &params.sensor {
        sim::output::apply_sensor(sensor, &mut out.samples, out.rate_hz);
    }
    Ok((out.samples.iter().map(|&v| v as f32).collect(), out.rate_hz))
}

/// Simulates and analyses one entry.
fn run_job(
    params: &Params,
    geometry: &BearingGeometry,
    analyzer: &mut Analyzer,
    job: &Job,
) -> Result<Signature, String> {
    let (x, rate_hz) = record(params)?;
    let report = analyzer.analyze(Window::new(&x, rate_hz, job.rpm / 60.0, geometry));
    let (evidence, threshold) = evidence_of(&report);
    Ok(Signature {
        rpm: job.rpm,
        class: job.class,
        size_m: job.size_m,
        key: job.key.clone(),
        evidence: evidence.iter().map(|&e| quantize(f64::from(e))).collect(),
        line_threshold: quantize(threshold),
        verdict: report.verdict.class.id().into(),
        kurtosis: (report.stats.kurtosis * 1e3).round() / 1e3,
    })
}

/// Builds the library of `req`, calling `progress` on the calling thread after every
/// entry.
///
/// # Errors
/// [`BuildError::Invalid`] with every problem of the spec, the bearings and the model
/// parameters of every entry (found before anything runs); [`BuildError::Simulation`]
/// for the first entry whose simulation failed.
pub fn build(
    req: &BuildRequest<'_>,
    progress: &mut dyn FnMut(BuildProgress),
) -> Result<Built, BuildError> {
    let spec = req.spec;
    let mut problems = spec.validate("signatures.");
    let base: Option<RawParams> = match toml::from_str(req.model_toml) {
        Ok(r) => Some(r),
        Err(e) => {
            problems.push(req.model_source, e.to_string());
            None
        }
    };
    if req.bearings.is_empty() {
        problems.push(
            "bearings",
            "no bearing to build (channels[].bearing or --bearing)".into(),
        );
    }
    let mut geometries = Vec::new();
    for (i, name) in req.bearings.iter().enumerate() {
        match req.catalogue.get(name) {
            Some(g) => geometries.push(g.clone()),
            None => problems.push(
                format!("bearings[{i}]"),
                format!(
                    "unknown bearing {name:?} (the catalogue has {})",
                    req.catalogue.names().join(", ")
                ),
            ),
        }
        if req.bearings[..i].contains(name) {
            problems.push(
                format!("bearings[{i}]"),
                format!("{name:?} is listed twice"),
            );
        }
    }
    if !problems.is_empty() {
        return Err(BuildError::Invalid(problems));
    }
    let base = base.expect("parsed above");
    let speeds = spec.speeds_rpm();
    let mut jobs = Vec::new();
    for (bi, g) in geometries.iter().enumerate() {
        for &rpm in &speeds {
            for class in SignatureClass::ALL {
                let sizes: Vec<Option<f64>> = if class == SignatureClass::Healthy {
                    vec![None]
                } else {
                    spec.sizes_m.iter().copied().map(Some).collect()
                };
                for size_m in sizes {
                    let key = entry_key(spec, req.model_toml, g, rpm, class, size_m);
                    let seed = record_seed(spec.seed, &g.name, rpm, class, size_m);
                    jobs.push(Job {
                        bearing: bi,
                        rpm,
                        class,
                        size_m,
                        key,
                        seed,
                    });
                }
            }
        }
    }
    // Reuse: an entry of the previous library with the same key and bearing.
    let mut results: Vec<Option<Signature>> = jobs
        .iter()
        .map(|j| {
            req.previous
                .and_then(|lib| lib.bearing(&req.bearings[j.bearing]))
                .and_then(|b| b.signatures.iter().find(|s| s.key == j.key).cloned())
        })
        .collect();
    let reused = results.iter().filter(|r| r.is_some()).count();
    let todo: Vec<usize> = (0..jobs.len()).filter(|&i| results[i].is_none()).collect();
    // Every entry's parameters are checked before anything runs.
    let mut params: Vec<Option<Params>> = vec![None; jobs.len()];
    // A parameter problem shared by many entries (every speed of a bearing, say) is
    // named once, with the first entry that has it.
    let mut seen = std::collections::BTreeSet::new();
    for &i in &todo {
        let j = &jobs[i];
        match entry_params(&base, spec, req.catalogue, &req.bearings[j.bearing], j) {
            Ok(p) => params[i] = Some(p),
            Err(e) => {
                let entry = j.describe(req.bearings);
                for p in param_problems(e).into_vec() {
                    if seen.insert((p.path.clone(), p.message.clone())) {
                        problems.push(under_entry(&entry, &p.path), p.message);
                    }
                }
            }
        }
    }
    if !problems.is_empty() {
        return Err(BuildError::Invalid(problems));
    }
    let total = jobs.len();
    let mut done = reused;
    progress(BuildProgress {
        done,
        total,
        reused,
    });
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let threads = req.threads.clamp(1, todo.len().max(1));
    let mut failure: Option<BuildError> = None;
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::channel::<(usize, Result<Signature, String>)>();
        for _ in 0..threads {
            let tx = tx.clone();
            let (next, stop, todo, jobs, params, geometries) =
                (&next, &stop, &todo, &jobs, &params, &geometries);
            s.spawn(move || {
                let mut analyzer = Analyzer::new(analysis_settings());
                while !stop.load(Ordering::Relaxed) {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&i) = todo.get(k) else { break };
                    let j = &jobs[i];
                    let p = params[i].as_ref().expect("checked above");
                    let r = run_job(p, &geometries[j.bearing], &mut analyzer, j);
                    if tx.send((i, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, r) in rx {
            match r {
                Ok(sig) => results[i] = Some(sig),
                Err(detail) => {
                    stop.store(true, Ordering::Relaxed);
                    if failure.is_none() {
                        failure = Some(BuildError::Simulation {
                            entry: jobs[i].describe(req.bearings),
                            detail,
                        });
                    }
                }
            }
            done += 1;
            progress(BuildProgress {
                done,
                total,
                reused,
            });
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let mut bearings: Vec<BearingSignatures> = geometries
        .iter()
        .map(|g| BearingSignatures {
            name: g.name.clone(),
            designation: g.designation.clone(),
            orders: orders_of(g),
            signatures: Vec::new(),
        })
        .collect();
    for (j, r) in jobs.iter().zip(results) {
        let sig = r.expect("every entry simulated or reused");
        bearings[j.bearing].signatures.push(sig);
    }
    let library = Library::assemble(
        spec,
        req.model_source,
        req.model_toml,
        bearings,
        req.created_unix_s,
        req.path,
    );
    Ok(Built {
        library,
        simulated: todo.len(),
        reused,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::params::PAPER_RIG;

    #[test]
    fn an_entry_key_changes_with_every_input_and_not_with_the_grid() {
        let cat = Catalogue::builtin();
        let g = cat.get("cwru-6205").unwrap();
        let spec = LibrarySpec::default();
        let key = |spec: &LibrarySpec, g: &BearingGeometry, rpm, class, size| {
            entry_key(spec, PAPER_RIG, g, rpm, class, size)
        };
        let base = key(&spec, g, 1200.0, SignatureClass::Inner, Some(3e-4));
        assert_eq!(
            base,
            key(&spec, g, 1200.0, SignatureClass::Inner, Some(3e-4))
        );
        let wider = LibrarySpec {
            rpm_to: 2400.0,
            sizes_m: vec![3e-4, 6e-4, 9e-4],
            ..spec.clone()
        };
        assert_eq!(
            base,
            key(&wider, g, 1200.0, SignatureClass::Inner, Some(3e-4))
        );
        let noisier = LibrarySpec {
            noise_rms: 0.3,
            ..spec.clone()
        };
        for other in [
            key(&noisier, g, 1200.0, SignatureClass::Inner, Some(3e-4)),
            key(
                &spec,
                cat.get("mfpt").unwrap(),
                1200.0,
                SignatureClass::Inner,
                Some(3e-4),
            ),
            key(&spec, g, 1260.0, SignatureClass::Inner, Some(3e-4)),
            key(&spec, g, 1200.0, SignatureClass::Outer, Some(3e-4)),
            key(&spec, g, 1200.0, SignatureClass::Inner, Some(6e-4)),
            entry_key(
                &spec,
                "other model",
                g,
                1200.0,
                SignatureClass::Inner,
                Some(3e-4),
            ),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn a_record_seed_depends_on_the_record_alone_and_never_on_the_revision() {
        let seed = |base, bearing, rpm, class, size| record_seed(base, bearing, rpm, class, size);
        let base = seed(1, "cwru-6205", 1200.0, SignatureClass::Inner, Some(3e-4));
        // A fixed value: a revision of the code (which changes every entry key) must not
        // change it, or each revision would draw other noise and move every figure.
        assert_eq!(base, 1_262_368_054_575_030_410);
        for other in [
            seed(2, "cwru-6205", 1200.0, SignatureClass::Inner, Some(3e-4)),
            seed(1, "mfpt", 1200.0, SignatureClass::Inner, Some(3e-4)),
            seed(1, "cwru-6205", 1250.0, SignatureClass::Inner, Some(3e-4)),
            seed(1, "cwru-6205", 1200.0, SignatureClass::Ball, Some(3e-4)),
            seed(1, "cwru-6205", 1200.0, SignatureClass::Inner, Some(6e-4)),
            seed(1, "cwru-6205", 1200.0, SignatureClass::Healthy, None),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn a_build_lists_every_problem_before_anything_runs() {
        let cat = Catalogue::builtin();
        let spec = LibrarySpec {
            rpm_step: -1.0,
            ..LibrarySpec::default()
        };
        let bearings = vec!["cwru-6025".to_string(), "paper".into(), "paper".into()];
        let req = BuildRequest {
            spec: &spec,
            model_toml: PAPER_RIG,
            model_source: "built-in",
            catalogue: &cat,
            bearings: &bearings,
            previous: None,
            threads: 1,
            path: Path::new("x.json"),
            created_unix_s: 0,
        };
        let mut calls = 0;
        let Err(BuildError::Invalid(p)) = build(&req, &mut |_| calls += 1) else {
            panic!("an invalid request built");
        };
        assert_eq!(calls, 0);
        let paths: Vec<&str> = p.0.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            ["signatures.rpm_step", "bearings[0]", "bearings[2]"],
            "{p}"
        );
        assert!(
            p.0[1].message.contains("unknown bearing \"cwru-6025\""),
            "{p}"
        );
        assert!(p.0[2].message.contains("\"paper\" is listed twice"), "{p}");
        // A defect too narrow for the step: named with the entry it belongs to.
        let spec = LibrarySpec {
            sizes_m: vec![1e-6],
            rpm_from: 600.0,
            rpm_to: 600.0,
            ..LibrarySpec::default()
        };
        let bearings = vec!["paper".to_string()];
        let Err(BuildError::Invalid(p)) = build(
            &BuildRequest {
                spec: &spec,
                bearings: &bearings,
                ..req
            },
            &mut |_| {},
        ) else {
            panic!("a 1 um defect built");
        };
        assert!(!p.is_empty());
        assert!(
            p.0.iter()
                .all(|m| m.path.starts_with("paper at 600 r/min, ") && m.path.ends_with(": sim.dt")),
            "{p}"
        );
    }
}
