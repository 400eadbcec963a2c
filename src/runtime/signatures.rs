//! The daemon's signature library at start: when the library in the data directory is
//! missing, stale, or lacks a channel's bearing, the entries it lacks are simulated on
//! one background thread (entries whose inputs did not change are reused), the library
//! is saved and put in force, and every report is matched from then on. Until then the
//! verdicts stand on the evidence alone, and the report says the library is being built.
//! Progress goes to the log and to `rotorwatch_signature_build_*`.

use crate::bearing::Catalogue;
use crate::config::ServeConfig;
use crate::metrics::Metrics;
use crate::monitor::{LibrarySlot, library_model, library_path, load_library};
use crate::signatures::{BuildProgress, BuildRequest, Library, build};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// How often at most the progress is logged.
const LOG_EVERY: Duration = Duration::from_secs(15);

/// The distinct bearings of the configuration's channels, in order.
fn bearings_of(cfg: &ServeConfig) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in &cfg.channels {
        if !out.contains(&c.bearing) {
            out.push(c.bearing.clone());
        }
    }
    out
}

/// What a report says of the match while the library is being built. Reports are read
/// by anyone who reaches the API, so the path is named relative to `<data_dir>`.
fn building(path: &Path, data_dir: &Path, done: usize, total: usize) -> String {
    let shown = match path.strip_prefix(data_dir) {
        Ok(rest) if !data_dir.as_os_str().is_empty() => format!("<data_dir>/{}", rest.display()),
        _ => path
            .file_name()
            .map_or_else(|| "file".to_string(), |f| f.to_string_lossy().into_owned()),
    };
    format!(
        "the signature library {shown} is being built ({done} of {total} entries); the match starts when it is done"
    )
}

/// The command that builds the daemon's library beforehand, when the daemon was started
/// from a configuration file.
fn manual_command(cfg: &ServeConfig, config_path: Option<&Path>) -> Option<String> {
    let config = config_path?;
    let mut cmd = format!("rotorwatch signatures build --config {}", config.display());
    let path = library_path(cfg);
    // `--data-dir` may have moved the library away from the file's data_dir.
    let from_file = std::fs::read_to_string(config)
        .ok()
        .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
        .and_then(|t| {
            t.get("data_dir")?
                .as_str()
                .map(|d| Path::new(d).join("signatures.json"))
        });
    if from_file.as_deref() != Some(path.as_path()) {
        cmd.push_str(&format!(" --library {}", path.display()));
    }
    Some(cmd)
}

/// Checks the library in force and, when it does not serve every channel's bearing,
/// starts building what it lacks on a thread of its own (unless `build_missing` is
/// false).
/// `config_path` (the file the daemon was started with) names the command that would do
/// the same beforehand.
pub fn ensure(
    cfg: &ServeConfig,
    slot: &LibrarySlot,
    metrics: &Arc<Metrics>,
    config_path: Option<&Path>,
    build_missing: bool,
) {
    let bearings = bearings_of(cfg);
    let current = slot.current();
    let reason = match &*current {
        Ok(lib) => {
            let lacking: Vec<&str> = bearings
                .iter()
                .filter(|b| lib.bearing(b).is_none())
                .map(String::as_str)
                .collect();
            if lacking.is_empty() {
                info!(
                    library = %lib.path().display(),
                    bearings = %lib.bearing_names().join(", "),
                    "signature library loaded: every report is matched"
                );
                metrics.on_signature_build(0, 0);
                return;
            }
            format!("it has no signatures of {}", lacking.join(", "))
        }
        Err(reason) => reason.clone(),
    };
    let path = library_path(cfg);
    if !build_missing {
        let hint = manual_command(cfg, config_path)
            .map(|c| format!("; build it with `{c}`"))
            .unwrap_or_default();
        warn!("signature match unavailable for some channels: {reason}{hint}");
        if let Err(r) = &*current {
            slot.replace(Err(format!("{r}{hint}")));
        }
        return;
    }
    let beforehand = manual_command(cfg, config_path)
        .map(|c| format!(" (to build it beforehand: `{c}`)"))
        .unwrap_or_default();
    info!(
        library = %path.display(),
        bearings = %bearings.join(", "),
        "signature library: {reason}; building what it lacks in the background on one thread{beforehand}"
    );
    let waiting = current.is_err();
    drop(current);
    if waiting {
        slot.replace(Err(building(&path, &cfg.data_dir, 0, 0)));
    }
    let cfg = cfg.clone();
    let slot = slot.clone();
    let metrics = metrics.clone();
    let spawned = std::thread::Builder::new()
        .name("signatures".into())
        .spawn(move || {
            let t0 = Instant::now();
            let model = match library_model(&cfg) {
                Ok(m) => m,
                Err(e) => return warn!("the signature library cannot be built: {e}"),
            };
            // Whatever the file holds is reused entry by entry (an entry's key covers
            // every input it was made from).
            let previous = Library::load(&path).ok();
            let catalogue = Catalogue::builtin();
            let created = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            let model_source = match &cfg.signatures.model {
                Some(m) => m.display().to_string(),
                None => "built-in config/paper_rig.toml".into(),
            };
            let req = BuildRequest {
                spec: &cfg.signatures,
                model_toml: &model,
                model_source: &model_source,
                catalogue: &catalogue,
                bearings: &bearings,
                previous: previous.as_ref(),
                threads: 1,
                path: &path,
                created_unix_s: created,
            };
            let mut counted = 0;
            let mut logged = Instant::now();
            let result = build(&req, &mut |p: BuildProgress| {
                let simulated = p.done - p.reused;
                metrics.on_signature_build(p.total - p.done, simulated - counted);
                counted = simulated;
                if waiting {
                    slot.replace(Err(building(&path, &cfg.data_dir, p.done, p.total)));
                }
                if logged.elapsed() >= LOG_EVERY && p.done < p.total {
                    logged = Instant::now();
                    let rate = simulated as f64 / t0.elapsed().as_secs_f64().max(1e-3);
                    info!(
                        done = p.done,
                        total = p.total,
                        reused = p.reused,
                        eta_s = ((p.total - p.done) as f64 / rate.max(1e-6)).round(),
                        "signature library: {} of {} entries",
                        p.done,
                        p.total
                    );
                }
            });
            let built = match result {
                Ok(b) => b,
                Err(e) => {
                    warn!("the signature library could not be built: {e}");
                    if waiting {
                        slot.replace(Err(format!(
                            "the signature library could not be built: {e}"
                        )));
                    }
                    return;
                }
            };
            if let Err(e) = built.library.save(&path) {
                warn!("the signature library could not be saved: {e}");
                if waiting {
                    slot.replace(Err(e.to_string()));
                }
                return;
            }
            let loaded = load_library(&cfg);
            if let Err(e) = &loaded {
                warn!("the signature library just built does not load: {e}");
            }
            slot.replace(loaded);
            metrics.on_signature_build(0, 0);
            info!(
                library = %path.display(),
                simulated = built.simulated,
                reused = built.reused,
                seconds = format_args!("{:.1}", t0.elapsed().as_secs_f64()),
                "signature library built: every report is matched from now on"
            );
        });
    if let Err(e) = spawned {
        warn!("the signature library is not being built: cannot spawn its thread: {e}");
    }
}
