//! Replay of a recorded run through the daemon's own path: each record is analysed as one
//! block by the monitor's [`WindowAnalysis`], its report goes through the alarm engine
//! ([`InlineEngine`]: the same rules, state machine, evidence and SQLite store), and the
//! record's own time is the clock, so that every transition carries the time it would
//! have had live. The records are read ahead on a thread of their own and the channels
//! of a record analysed in parallel; the engine takes them in record order, none dropped.
//!
//! Inputs ([`discover`]):
//! - a FEMTO / PRONOSTIA run folder: `acc_NNNNN.csv`, ordered by file number, each
//!   record's time from its first row (hour, minute, second, microsecond), the date from
//!   a `manifest.csv` beside the folder when it lists the run, else `--start`;
//! - an IMS test folder: one file per snapshot named by its time
//!   (`2004.02.12.10.32.39`), whitespace-separated columns, one per channel;
//! - a list of `.mat`, `.wav` or `.csv` files, one record each, `period` seconds apart
//!   from `start`.
//!
//! A record whose time goes backwards or jumps far from what its file number implies
//! (FEMTO Bearing1_1 `acc_02121.csv` carries a time six hours early) is dated by its
//! file number from the record before, and counted.

use crate::alarms::engine::{AlarmView, InlineEngine, Outlets};
use crate::alarms::rules::Level;
use crate::alarms::store::Store;
use crate::bearing::Catalogue;
use crate::config::ServeConfig;
use crate::ingest::file::{Recording, csv, read_recording};
use crate::ingest::stream::IngestStats;
use crate::monitor::{Block, Channel, LibrarySlot, WindowAnalysis, channels_of};
use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What kind of input a replay reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// A FEMTO / PRONOSTIA run folder.
    Femto,
    /// An IMS test folder.
    Ims,
    /// A list of recordings with a given period.
    Files,
}

/// One record of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordRef {
    /// The record's number in its run (the FEMTO file number; the position from 1
    /// otherwise).
    pub number: u64,
    /// The file.
    pub path: PathBuf,
    /// Its time, ms since the epoch.
    pub time_ms: i64,
}

/// A run found by [`discover`].
#[derive(Debug, Clone)]
pub struct Run {
    /// The input's kind.
    pub kind: InputKind,
    /// The run's name (the folder's or the first file's).
    pub name: String,
    /// The records, in order.
    pub records: Vec<RecordRef>,
    /// Records whose own time was inconsistent and was set from their number.
    pub clock_repairs: Vec<u64>,
}

/// How [`discover`] dates records that carry no date.
#[derive(Debug, Clone, Copy, Default)]
pub struct Dating {
    /// The first record's time, ms since the epoch, for a list of files, and the date
    /// (its day) of a FEMTO run without a manifest.
    pub start_ms: Option<i64>,
    /// Seconds between records of a list of files (required there), and the nominal
    /// spacing of a FEMTO run (10 s when absent).
    pub period_s: Option<f64>,
}

/// The FEMTO / PRONOSTIA record spacing (the challenge's description: one record every
/// 10 s).
pub const FEMTO_PERIOD_S: f64 = 10.0;

/// Days from 1970-01-01 to the civil date `y-m-d` (proleptic Gregorian; H. Hinnant's
/// algorithm).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = if y >= 0 { y } else { y - 399 } / 400;
    let yoe = y - era * 400;
    let m = i64::from(m);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Parses `YYYY-MM-DD`, `YYYY-MM-DDTHH:MM:SS[.fff]` (or with a space), as UTC, to ms
/// since the epoch.
pub fn parse_time(s: &str) -> Option<i64> {
    let s = s.trim().trim_end_matches('Z');
    let (date, time) = match s.split_once(['T', ' ']) {
        Some((d, t)) => (d, Some(t)),
        None => (s, None),
    };
    let mut d = date.split('-');
    let y: i64 = d.next()?.parse().ok()?;
    let m: u32 = d.next()?.parse().ok()?;
    let day: u32 = d.next()?.parse().ok()?;
    if d.next().is_some() || !(1..=12).contains(&m) || !(1..=31).contains(&day) {
        return None;
    }
    let mut ms = days_from_civil(y, m, day) * 86_400_000;
    if let Some(t) = time {
        let mut p = t.split(':');
        let h: i64 = p.next()?.parse().ok()?;
        let mi: i64 = p.next()?.parse().ok()?;
        let sec: f64 = p.next().unwrap_or("0").parse().ok()?;
        if !(0..24).contains(&h) || !(0..60).contains(&mi) || !(0.0..61.0).contains(&sec) {
            return None;
        }
        ms += h * 3_600_000 + mi * 60_000 + (sec * 1e3).round() as i64;
    }
    Some(ms)
}

/// Formats ms since the epoch as `YYYY-MM-DDTHH:MM:SS.fffZ`.
pub fn format_time(ms: i64) -> String {
    let days = ms.div_euclid(86_400_000);
    let rest = ms.rem_euclid(86_400_000);
    // Inverse of days_from_civil (H. Hinnant).
    let z = days + 719_468;
    let era = if z >= 0 { z } else { z - 146_096 } / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rest / 3_600_000,
        rest / 60_000 % 60,
        rest / 1000 % 60,
        rest % 1000
    )
}

/// The FEMTO file number of `acc_NNNNN.csv`.
fn femto_number(p: &Path) -> Option<u64> {
    let name = p.file_name()?.to_str()?;
    name.strip_prefix("acc_")?
        .strip_suffix(".csv")?
        .parse()
        .ok()
}

/// The time of an IMS snapshot named `YYYY.MM.DD.HH.MM.SS`.
fn ims_time(p: &Path) -> Option<i64> {
    let name = p.file_name()?.to_str()?;
    let f: Vec<&str> = name.split('.').collect();
    if f.len() != 6
        || f.iter()
            .any(|x| x.is_empty() || !x.bytes().all(|b| b.is_ascii_digit()))
    {
        return None;
    }
    parse_time(&format!(
        "{}-{}-{}T{}:{}:{}",
        f[0], f[1], f[2], f[3], f[4], f[5]
    ))
}

/// Seconds since midnight of a FEMTO record, from its first row.
fn femto_time_of_day(p: &Path) -> Result<f64> {
    use std::io::BufRead;
    let f = std::fs::File::open(p).with_context(|| format!("opening {}", p.display()))?;
    let mut line = String::new();
    std::io::BufReader::new(f)
        .take(4096)
        .read_line(&mut line)
        .with_context(|| format!("reading {}", p.display()))?;
    let cells: Vec<f64> = line
        .trim()
        .split(',')
        .take(4)
        .map(|c| c.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            anyhow!(
                "{}: the first row holds no hour, minute, second, microsecond",
                p.display()
            )
        })?;
    if cells.len() < 4 {
        bail!(
            "{}: the first row holds fewer than four time columns",
            p.display()
        );
    }
    Ok(cells[0] * 3600.0 + cells[1] * 60.0 + cells[2] + cells[3] * 1e-6)
}

use std::io::Read as _;

/// The date (midnight, ms) of the FEMTO run `dir` from a `manifest.csv` beside it that
/// lists `<run>/acc_NNNNN.csv` with an ISO timestamp in a column named `timestamp`.
fn femto_manifest_date(dir: &Path, first: &Path) -> Option<i64> {
    let run = dir.file_name()?.to_str()?;
    let file = first.file_name()?.to_str()?;
    let text = std::fs::read_to_string(dir.parent()?.join("manifest.csv")).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let ts = header.iter().position(|h| *h == "timestamp")?;
    let key = format!("{run}/{file}");
    for l in lines {
        if l.starts_with(&key) {
            // The channels column is quoted and holds commas: count from the end.
            let cells: Vec<&str> = l.split(',').collect();
            let from_end = header.len() - ts;
            let cell = cells.get(cells.len().checked_sub(from_end)?)?;
            let t = parse_time(cell)?;
            return Some(t - t.rem_euclid(86_400_000));
        }
    }
    None
}

/// Times in order: a time that goes backwards or departs from the file numbers' spacing
/// by more than a minute and half the gap is replaced by the previous time plus the gap
/// the numbers imply (trying a day later first, for a run past midnight).
fn repair_clock(records: &mut [RecordRef], period_s: f64) -> Vec<u64> {
    let mut repaired = Vec::new();
    for i in 1..records.len() {
        let (prev, prev_n) = (records[i - 1].time_ms, records[i - 1].number);
        let gap = (records[i].number.saturating_sub(prev_n)) as f64 * period_s * 1e3;
        let expected = prev + gap as i64;
        let tol = (60_000.0f64).max(0.5 * gap) as i64;
        let t = records[i].time_ms;
        let best = [t, t + 86_400_000]
            .into_iter()
            .min_by_key(|c| (c - expected).abs())
            .unwrap_or(t);
        if (best - expected).abs() <= tol && best > prev {
            records[i].time_ms = best;
        } else {
            records[i].time_ms = expected;
            repaired.push(records[i].number);
        }
    }
    repaired
}

/// Finds the records of `inputs`: one folder (FEMTO or IMS, told apart by the file
/// names) or a list of recordings.
///
/// # Errors
/// No input, an empty or unrecognised folder, a list without a period, or a FEMTO
/// record whose first row holds no time.
pub fn discover(inputs: &[PathBuf], dating: Dating) -> Result<Run> {
    let [first, ..] = inputs else {
        bail!("no input: name a FEMTO or IMS run folder, or recordings with --period");
    };
    if inputs.len() == 1 && first.is_dir() {
        let dir = first;
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("listing {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        let name = dir
            .file_name()
            .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
        let femto: Vec<(u64, PathBuf)> = files
            .iter()
            .filter_map(|p| femto_number(p).map(|n| (n, p.clone())))
            .collect();
        if !femto.is_empty() {
            let mut femto = femto;
            femto.sort_by_key(|r| r.0);
            let date = femto_manifest_date(dir, &femto[0].1)
                .or_else(|| dating.start_ms.map(|s| s - s.rem_euclid(86_400_000)))
                .unwrap_or(0);
            let mut records = Vec::with_capacity(femto.len());
            for (n, p) in femto {
                let tod = femto_time_of_day(&p)?;
                records.push(RecordRef {
                    number: n,
                    path: p,
                    time_ms: date + (tod * 1e3).round() as i64,
                });
            }
            let repairs = repair_clock(&mut records, dating.period_s.unwrap_or(FEMTO_PERIOD_S));
            return Ok(Run {
                kind: InputKind::Femto,
                name,
                records,
                clock_repairs: repairs,
            });
        }
        let mut ims: Vec<(i64, PathBuf)> = files
            .iter()
            .filter_map(|p| ims_time(p).map(|t| (t, p.clone())))
            .collect();
        if !ims.is_empty() {
            ims.sort_by_key(|r| r.0);
            let records = ims
                .into_iter()
                .enumerate()
                .map(|(i, (t, p))| RecordRef {
                    number: i as u64 + 1,
                    path: p,
                    time_ms: t,
                })
                .collect();
            return Ok(Run {
                kind: InputKind::Ims,
                name,
                records,
                clock_repairs: Vec::new(),
            });
        }
        bail!(
            "{}: neither a FEMTO run (acc_NNNNN.csv) nor an IMS test (files named YYYY.MM.DD.HH.MM.SS); \
             to replay other recordings name them with --period",
            dir.display()
        );
    }
    let Some(period) = dating.period_s.filter(|p| p.is_finite() && *p > 0.0) else {
        bail!("a list of recordings needs --period (seconds between records)");
    };
    let start = dating.start_ms.unwrap_or(0);
    let records = inputs
        .iter()
        .enumerate()
        .map(|(i, p)| RecordRef {
            number: i as u64 + 1,
            path: p.clone(),
            time_ms: start + (i as f64 * period * 1e3).round() as i64,
        })
        .collect();
    Ok(Run {
        kind: InputKind::Files,
        name: first
            .file_stem()
            .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned()),
        records,
        clock_repairs: Vec::new(),
    })
}

/// Reads one record (an IMS snapshot has no extension: it is read as text).
///
/// # Errors
/// The reader's error, naming the file.
pub fn read_record(kind: InputKind, path: &Path) -> Result<Recording> {
    Ok(match kind {
        InputKind::Ims => csv::read(path)?,
        _ => read_recording(path)?,
    })
}

/// The FEMTO operating condition of a run named `BearingC_k`: shaft speed, r/min (the
/// challenge's description, section 3.2).
pub fn femto_rpm(run_name: &str) -> Option<f64> {
    let c = run_name.strip_prefix("Bearing")?.split('_').next()?;
    match c {
        "1" => Some(1800.0),
        "2" => Some(1650.0),
        "3" => Some(1500.0),
        _ => None,
    }
}

/// One alarm transition of a replay, placed in the run.
#[derive(Debug, Clone, Serialize)]
pub struct Event {
    /// Channel.
    pub channel: String,
    /// Rule.
    pub rule: String,
    /// Level before.
    pub from: Level,
    /// Level after.
    pub to: Level,
    /// The record's number in its run.
    pub record: u64,
    /// Its position in the replay, from 0.
    pub position: usize,
    /// Its time, ms since the epoch.
    pub time_ms: i64,
    /// The same, ISO 8601.
    pub time: String,
    /// Hours before the run's last record.
    pub hours_before_end: f64,
    /// The transition's message.
    pub message: String,
}

/// The indicators of one channel's record, as plotted and summarised.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Point {
    /// Position of the record in the replay.
    pub position: usize,
    /// Its time, ms since the epoch.
    pub time_ms: i64,
    /// RMS, m/s².
    pub rms_mps2: f64,
    /// Kurtosis.
    pub kurtosis: f64,
    /// Spectral kurtosis of the chosen band's envelope.
    pub band_kurtosis: f64,
    /// The verdict's evidence score.
    pub evidence: f64,
    /// Velocity RMS, mm/s.
    pub velocity_rms_mm_s: f64,
    /// Crest factor.
    pub crest_factor: f64,
}

impl Point {
    /// Names of the indicators a plot may show.
    pub const NAMES: [&'static str; 6] = [
        "rms_mps2",
        "kurtosis",
        "band_kurtosis",
        "evidence",
        "velocity_rms_mm_s",
        "crest_factor",
    ];

    /// The indicator named `name` (one of [`Point::NAMES`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "rms_mps2" => self.rms_mps2,
            "kurtosis" => self.kurtosis,
            "band_kurtosis" => self.band_kurtosis,
            "evidence" => self.evidence,
            "velocity_rms_mm_s" => self.velocity_rms_mm_s,
            "crest_factor" => self.crest_factor,
            _ => return None,
        })
    }
}

/// Called after each record with (done, total).
pub type Progress = Arc<dyn Fn(usize, usize) + Send + Sync>;

/// Where a replay writes.
#[derive(Clone)]
pub struct ReplayOptions {
    /// The configuration (validated): channels, bearings, rules.
    pub config: ServeConfig,
    /// The alarm database to write.
    pub alarms_db: PathBuf,
    /// The condition history database to write, if any.
    pub history_db: Option<PathBuf>,
    /// Threads for the channels of a record (0: one per core).
    pub threads: usize,
    /// Called after each record with (done, total).
    pub progress: Option<Progress>,
}

impl std::fmt::Debug for ReplayOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplayOptions")
            .field("alarms_db", &self.alarms_db)
            .field("history_db", &self.history_db)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// Every transition, in order.
    pub events: Vec<Event>,
    /// Per channel id, its points.
    pub series: Vec<(String, Vec<Point>)>,
    /// Records replayed.
    pub records: usize,
    /// Records that could not be read or analysed (each named in `errors`).
    pub errors: Vec<String>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// The alarms at the end.
    pub alarms: Vec<AlarmView>,
}

/// The samples of the configured channels of `rec`, in m/s², with its sample rate.
fn channel_blocks(
    cfg: &ServeConfig,
    channels: &[Arc<Channel>],
    rec: &Recording,
) -> Result<(f64, Vec<Vec<f32>>)> {
    let mut out = Vec::with_capacity(channels.len());
    let mut fs = None;
    for (c, cc) in channels.iter().zip(&cfg.channels) {
        let stream = cfg
            .stream(&cc.stream)
            .ok_or_else(|| anyhow!("channel {} names no stream", c.id))?;
        let rate = rec
            .sample_rate_hz
            .as_ref()
            .map(|s| s.value)
            .or(stream.sample_rate_hz)
            .ok_or_else(|| {
                anyhow!(
                    "{}: the file carries no sample rate; set the stream's sample_rate_hz",
                    rec.path.display()
                )
            })?;
        fs.get_or_insert(rate);
        let ch = rec.channels.get(c.index).ok_or_else(|| {
            anyhow!(
                "{}: channel {} takes column {} but the file has {} ({})",
                rec.path.display(),
                c.id,
                c.index,
                rec.channels.len(),
                rec.channel_names().join(", ")
            )
        })?;
        let k = cc.scale_to_mps2() as f32;
        out.push(ch.samples.iter().map(|x| x * k).collect());
    }
    Ok((fs.unwrap_or(0.0), out))
}

/// Replays `run`.
///
/// # Errors
/// The alarm database cannot be opened or written, or no record can be read.
pub fn replay(run: &Run, opts: &ReplayOptions) -> Result<ReplayOutcome> {
    let cfg = &opts.config;
    let catalogue = Catalogue::builtin();
    let channels = Arc::new(channels_of(cfg, &catalogue).context("building the channels")?);
    let Some(last) = run.records.last() else {
        bail!("the run holds no record");
    };
    let (first_ms, last_ms) = (run.records[0].time_ms, last.time_ms);
    let store = Store::open(&opts.alarms_db)
        .with_context(|| format!("opening the alarm database {}", opts.alarms_db.display()))?;
    let position = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let seen: Arc<Mutex<Vec<(usize, AlarmView)>>> = Arc::default();
    let hook = {
        let (seen, position) = (seen.clone(), position.clone());
        Arc::new(move |v: &AlarmView, transition: bool| {
            if transition {
                let p = position.load(std::sync::atomic::Ordering::Relaxed);
                seen.lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push((p, v.clone()));
            }
        })
    };
    // The clock of the engine is the replay's position: the record being replayed.
    let clock_ms = Arc::new(std::sync::atomic::AtomicI64::new(first_ms));
    let clock = {
        let c = clock_ms.clone();
        Arc::new(move || c.load(std::sync::atomic::Ordering::Relaxed))
    };
    let streams: Vec<Arc<IngestStats>> = cfg
        .streams
        .iter()
        .map(|_| Arc::new(IngestStats::default()))
        .collect();
    let mut engine = InlineEngine::new(
        store,
        cfg.alarms
            .rules()
            .context("the alarm rules are invalid (rotorwatch check-config names each problem)")?,
        channels.clone(),
        streams,
        Outlets {
            sinks: Vec::new(),
            alertmanager_lease: None,
            wake: Arc::new(tokio::sync::Notify::new()),
            retention: crate::alarms::store::Retention {
                max_age: std::time::Duration::from_secs(
                    cfg.alarms.retain_days.saturating_mul(86_400),
                ),
                transitions: cfg.alarms.retain_transitions,
                notifications: cfg.alarms.retain_notifications,
            },
        },
        hook,
        clock,
    )
    .context("starting the alarm engine")?;
    let library = LibrarySlot::new(crate::monitor::load_library(cfg));
    let mut analyses: Vec<WindowAnalysis> = channels
        .iter()
        .map(|_| WindowAnalysis::new(cfg, library.clone()))
        .collect();
    let threads = match opts.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .min(channels.len().max(1));

    let t0 = Instant::now();
    let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, Result<Recording>)>(8);
    let kind = run.kind;
    let paths: Vec<PathBuf> = run.records.iter().map(|r| r.path.clone()).collect();
    let reader = std::thread::Builder::new()
        .name("replay-reader".into())
        .spawn(move || {
            for (i, p) in paths.iter().enumerate() {
                if tx.send((i, read_record(kind, p))).is_err() {
                    return;
                }
            }
        })
        .context("spawning the reader")?;
    let history = match &opts.history_db {
        Some(p) => Some(
            crate::history::History::open(
                p,
                crate::history::HistoryOptions::from_config(&cfg.history),
            )
            .with_context(|| format!("opening the history database {}", p.display()))?,
        ),
        None => None,
    };
    let writer = history.as_ref().and_then(|h| h.blocking_writer());
    let mut fft = crate::dsp::FftEngine::new();
    let mut levels: std::collections::HashMap<(String, String), Level> = Default::default();
    let mut series: Vec<(String, Vec<Point>)> = channels
        .iter()
        .map(|c| (c.id.clone(), Vec::with_capacity(run.records.len())))
        .collect();
    let mut errors = Vec::new();
    let mut sample_index = vec![0u64; channels.len()];
    for (i, rec) in rx {
        let r = &run.records[i];
        if let Some(p) = &opts.progress {
            p(i, run.records.len());
        }
        let rec = match rec {
            Ok(rec) => rec,
            Err(e) => {
                errors.push(format!("record {}: {e:#}", r.number));
                continue;
            }
        };
        let (fs, mut blocks) = match channel_blocks(cfg, &channels, &rec) {
            Ok(b) => b,
            Err(e) => {
                errors.push(format!("record {}: {e:#}", r.number));
                continue;
            }
        };
        let time = u64::try_from(r.time_ms).unwrap_or(0);
        // The analysis uses its buffer as scratch: the snapshots take the samples as read.
        let originals = writer.as_ref().map(|_| blocks.clone());
        let analyse = |a: &mut WindowAnalysis, c: &Channel, buf: &mut Vec<f32>, first: u64| {
            let block = Block {
                sample_rate_hz: fs,
                first_sample_index: first,
                time_unix_ms: time,
                shaft_speed_hz: None,
                arrived_ns: None,
                started: Instant::now(),
            };
            a.analyse(c, buf, &block)
        };
        let results: Vec<_> = if threads > 1 {
            std::thread::scope(|s| {
                let handles: Vec<_> = analyses
                    .iter_mut()
                    .zip(blocks.iter_mut())
                    .zip(channels.iter().zip(&sample_index))
                    .map(|((a, b), (c, &first))| s.spawn(move || analyse(a, c, b, first)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().map_err(|_| crate::monitor::Skip::NoRate))
                    .map(|r| r.and_then(|x| x))
                    .collect()
            })
        } else {
            analyses
                .iter_mut()
                .zip(blocks.iter_mut())
                .zip(channels.iter().zip(&sample_index))
                .map(|((a, b), (c, &first))| analyse(a, c, b, first))
                .collect()
        };
        position.store(i, std::sync::atomic::Ordering::Relaxed);
        clock_ms.store(r.time_ms, std::sync::atomic::Ordering::Relaxed);
        for (ci, res) in results.into_iter().enumerate() {
            sample_index[ci] += rec.len() as u64;
            match res {
                Ok(latest) => {
                    let rp = &latest.report;
                    series[ci].1.push(Point {
                        position: i,
                        time_ms: r.time_ms,
                        rms_mps2: rp.stats.rms_mps2,
                        kurtosis: rp.stats.kurtosis,
                        band_kurtosis: rp.band.as_ref().map_or(f64::NAN, |b| b.spectral_kurtosis),
                        evidence: rp.verdict.score,
                        velocity_rms_mm_s: rp.stats.velocity_rms_mm_s,
                        crest_factor: rp.stats.crest_factor,
                    });
                    let before = seen.lock().map_or(0, |s| s.len());
                    engine.report(&latest);
                    if let (Some(w), Some(orig)) = (&writer, &originals) {
                        let mut reasons = Vec::new();
                        if let Some(reason) = w.report(rp, r.time_ms) {
                            reasons.push(reason);
                        }
                        let new: Vec<AlarmView> = seen
                            .lock()
                            .map(|s| s[before..].iter().map(|x| x.1.clone()).collect())
                            .unwrap_or_default();
                        for v in new {
                            let key = (v.channel.clone(), v.rule.clone());
                            let from = levels.insert(key, v.level).unwrap_or_default();
                            w.transition(
                                &v.channel,
                                &v.rule,
                                from.name(),
                                v.level.name(),
                                v.since_ms,
                            );
                            reasons.push(crate::history::SnapshotReason::Transition {
                                rule: v.rule.clone(),
                                level: v.level.name().into(),
                            });
                        }
                        for reason in reasons {
                            w.snapshot(crate::history::Snapshot::of_window(
                                rp,
                                latest.envelope.as_ref(),
                                &orig[ci],
                                rp.first_sample_index,
                                r.time_ms,
                                reason,
                                &w.limits(),
                                &mut fft,
                            ));
                        }
                    }
                }
                Err(why) => errors.push(format!(
                    "record {} channel {}: not analysed ({})",
                    r.number,
                    channels[ci].id,
                    why.name()
                )),
            }
        }
        engine.flush();
    }
    let _ = reader.join();
    engine.flush();
    drop(writer);
    if let Some(h) = history {
        let stats = h.stats();
        if !h.flush(std::time::Duration::from_secs(60)) {
            bail!("the history database did not take every row within a minute");
        }
        h.close();
        let dropped = stats.dropped.load(std::sync::atomic::Ordering::Relaxed);
        if dropped > 0 {
            errors.push(format!("{dropped} history rows dropped"));
        }
    }
    if engine.pending() > 0 {
        bail!(
            "{} alarm transitions could not be stored in {}",
            engine.pending(),
            opts.alarms_db.display()
        );
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let seen = std::mem::take(&mut *seen.lock().unwrap_or_else(|p| p.into_inner()));
    // The from-level of each transition: the alarm's level before it.
    let mut level: std::collections::HashMap<(String, String), Level> = Default::default();
    let events = seen
        .into_iter()
        .map(|(p, v)| {
            let r = &run.records[p];
            let key = (v.channel.clone(), v.rule.clone());
            let from = level.insert(key, v.level).unwrap_or_default();
            Event {
                channel: v.channel.clone(),
                rule: v.rule.clone(),
                from,
                to: v.level,
                record: r.number,
                position: p,
                time_ms: v.since_ms,
                time: format_time(v.since_ms),
                hours_before_end: (last_ms - v.since_ms) as f64 / 3.6e6,
                message: v.message.clone(),
            }
        })
        .collect();
    Ok(ReplayOutcome {
        events,
        series,
        records: run.records.len(),
        errors,
        wall_s,
        alarms: engine.alarms(),
    })
}

/// The first alert and first danger of a rule (or of all rules), and its episodes.
#[derive(Debug, Clone, Serialize)]
pub struct RuleTimeline {
    /// Rule name (`overall` for every rule but the sensor's).
    pub rule: String,
    /// The first rise to alert or above.
    pub first_alert: Option<Event>,
    /// The first rise to danger.
    pub first_danger: Option<Event>,
    /// Alert episodes (from a rise above ok to the return to ok, or the end), over its
    /// channels.
    pub episodes: usize,
    /// Episodes that cleared before the final one (flapping).
    pub flapping: usize,
    /// Rises above ok within the baseline records.
    pub alerts_in_baseline: usize,
}

/// The timeline of a replay: per rule and overall.
#[derive(Debug, Clone, Serialize)]
pub struct Timeline {
    /// Per rule, in configuration order.
    pub rules: Vec<RuleTimeline>,
    /// Every rule but the sensor's together.
    pub overall: RuleTimeline,
}

/// The timeline of `events` (in order), counting rises within the first `baseline`
/// records; `overall` leaves out the sensor rule and the rules named in `reference`
/// (a rule run only to compare with).
pub fn timeline(
    events: &[Event],
    rule_names: &[String],
    baseline: usize,
    reference: &[&str],
) -> Timeline {
    let of = |name: &str, evs: Vec<&Event>| {
        let rise =
            |e: &&Event| e.from == Level::Ok && e.to >= Level::Alert && e.to != Level::SensorFault;
        let first_alert = evs
            .iter()
            .find(|e| e.to >= Level::Alert && e.to != Level::SensorFault)
            .map(|e| (*e).clone());
        let first_danger = evs
            .iter()
            .find(|e| e.to == Level::Danger)
            .map(|e| (*e).clone());
        // Episodes per channel and rule, then summed.
        let mut keys: Vec<(&str, &str)> = evs
            .iter()
            .map(|e| (e.channel.as_str(), e.rule.as_str()))
            .collect();
        keys.sort();
        keys.dedup();
        let mut episodes = 0;
        let mut flapping = 0;
        for k in &keys {
            let mine: Vec<&&Event> = evs
                .iter()
                .filter(|e| (e.channel.as_str(), e.rule.as_str()) == *k)
                .collect();
            let n = mine.iter().filter(|e| rise(e)).count();
            episodes += n;
            flapping += n.saturating_sub(1);
        }
        let alerts_in_baseline = evs
            .iter()
            .filter(|e| rise(e) && e.position < baseline)
            .count();
        RuleTimeline {
            rule: name.into(),
            first_alert,
            first_danger,
            episodes,
            flapping,
            alerts_in_baseline,
        }
    };
    let rules = rule_names
        .iter()
        .map(|n| of(n, events.iter().filter(|e| &e.rule == n).collect()))
        .collect();
    // Overall: an alarm of any rule but the sensor's; its episodes are the periods in
    // which at least one such alarm is up.
    let non_sensor: Vec<&Event> = events
        .iter()
        .filter(|e| {
            e.to != Level::SensorFault
                && e.from != Level::SensorFault
                && e.rule != "sensor"
                && !reference.contains(&e.rule.as_str())
        })
        .collect();
    let mut overall = of("overall", non_sensor.clone());
    let mut up: std::collections::HashSet<(&str, &str)> = Default::default();
    let (mut ep, mut ends) = (0usize, 0usize);
    for e in &non_sensor {
        let k = (e.channel.as_str(), e.rule.as_str());
        let was = !up.is_empty();
        if e.to >= Level::Alert {
            up.insert(k);
        } else {
            up.remove(&k);
        }
        match (was, !up.is_empty()) {
            (false, true) => ep += 1,
            (true, false) => ends += 1,
            _ => {}
        }
    }
    overall.episodes = ep;
    overall.flapping = if up.is_empty() {
        ends.saturating_sub(1)
    } else {
        ends
    };
    Timeline { rules, overall }
}
