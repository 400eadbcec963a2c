//! The history's SQLite file: schema, the writer's batched commits, retention
//! (downsampling, age, size) and the reads of the API.
//!
//! Layout: a trend row is the channel's number, the time and the indicators as one blob
//! of little-endian `f32` ([`N_INDICATORS`] of them), in a `WITHOUT ROWID` table keyed by
//! (channel, time), so that a channel's range is one contiguous scan. A downsampled row
//! holds (min, mean, max) of each indicator over its bucket and the number of rows it
//! folds. A snapshot is a row of JSON metadata and one blob of its spectra and waveform.

use super::{HistoryOptions, N_INDICATORS, Snapshot, SnapshotReason, Spectrum, TrendRow};
use rusqlite::{Connection, OpenFlags, OptionalExtension, params};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

/// The schema version this build writes.
pub const SCHEMA_VERSION: i64 = 1;

const SCHEMA: &str = r#"
CREATE TABLE channels (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE
);
CREATE TABLE trend (
    channel INTEGER NOT NULL,
    time_ms INTEGER NOT NULL,
    v BLOB NOT NULL,
    PRIMARY KEY (channel, time_ms)
) WITHOUT ROWID;
CREATE TABLE trend_agg (
    channel INTEGER NOT NULL,
    time_ms INTEGER NOT NULL,
    n INTEGER NOT NULL,
    v BLOB NOT NULL,
    PRIMARY KEY (channel, time_ms)
) WITHOUT ROWID;
CREATE TABLE snapshots (
    id INTEGER PRIMARY KEY,
    channel INTEGER NOT NULL,
    time_ms INTEGER NOT NULL,
    meta TEXT NOT NULL,
    data BLOB NOT NULL
);
CREATE INDEX snapshots_by_channel ON snapshots (channel, time_ms);
CREATE TABLE transitions (
    id INTEGER PRIMARY KEY,
    channel INTEGER NOT NULL,
    time_ms INTEGER NOT NULL,
    rule TEXT NOT NULL,
    from_level TEXT NOT NULL,
    to_level TEXT NOT NULL
);
CREATE INDEX transitions_by_channel ON transitions (channel, time_ms);
CREATE TABLE clock (
    id INTEGER PRIMARY KEY CHECK (id = 0),
    newest_ms INTEGER NOT NULL
);
"#;

/// A history store failure.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    /// SQLite refused.
    #[error("history database {path}: {source}")]
    Sqlite {
        /// The database file.
        path: String,
        /// The failure.
        source: rusqlite::Error,
    },
    /// The file was written by a newer rotorwatch.
    #[error(
        "history database {path} has schema version {found}; this rotorwatch knows up to {SCHEMA_VERSION}: upgrade rotorwatch or point [history] database elsewhere"
    )]
    TooNew {
        /// The database file.
        path: String,
        /// Its version.
        found: i64,
    },
    /// A file or thread could not be created.
    #[error("cannot create {path}: {source}")]
    Io {
        /// What.
        path: String,
        /// The failure.
        source: std::io::Error,
    },
    /// A stored row could not be decoded.
    #[error("history database {path}: corrupt row: {what}")]
    Corrupt {
        /// The database file.
        path: String,
        /// Which row.
        what: String,
    },
}

/// An alarm transition as the history keeps it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionRow {
    /// Channel id.
    pub channel: String,
    /// ms since the epoch.
    pub time_ms: i64,
    /// Rule.
    pub rule: String,
    /// Level before.
    pub from: String,
    /// Level after.
    pub to: String,
}

/// Rows the writer commits in one transaction.
#[derive(Debug, Default)]
pub(super) struct Batch {
    pub trend: Vec<TrendRow>,
    pub snapshots: Vec<Snapshot>,
    pub transitions: Vec<TransitionRow>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.trend.len() + self.snapshots.len() + self.transitions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What a retention pass did.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct RetentionOutcome {
    /// Rows deleted or folded.
    pub deleted: u64,
    /// Live bytes of the file after it.
    pub live_bytes: u64,
}

fn sq(path: &Path) -> impl Fn(rusqlite::Error) -> HistoryError + '_ {
    move |source| HistoryError::Sqlite {
        path: path.display().to_string(),
        source,
    }
}

/// The writer's connection.
pub(super) struct WriteDb {
    conn: Connection,
    path: std::path::PathBuf,
    ids: HashMap<String, i64>,
}

fn encode_values(v: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 4);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

fn decode_values(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// The snapshot blob: each spectrum as (u32 n, n f32 frequencies, n f32 values), then the
/// waveform as (u32 n, f32 scale, n i16), value = i16 · scale.
fn encode_snapshot(s: &Snapshot) -> Vec<u8> {
    let mut out = Vec::new();
    for sp in [&s.raw, &s.envelope] {
        match sp {
            Some(sp) => {
                out.extend_from_slice(&(sp.values.len() as u32).to_le_bytes());
                out.extend_from_slice(&encode_values(&sp.frequency_hz));
                out.extend_from_slice(&encode_values(&sp.values));
            }
            None => out.extend_from_slice(&0u32.to_le_bytes()),
        }
    }
    let peak = s.waveform.iter().fold(0f32, |m, x| m.max(x.abs()));
    let scale = if peak > 0.0 { peak / 32767.0 } else { 1.0 };
    out.extend_from_slice(&(s.waveform.len() as u32).to_le_bytes());
    out.extend_from_slice(&scale.to_le_bytes());
    for x in &s.waveform {
        out.extend_from_slice(&((x / scale).round().clamp(-32767.0, 32767.0) as i16).to_le_bytes());
    }
    out
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        if self.0.len() < n {
            return None;
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Some(a)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        self.take(n.checked_mul(4)?).map(decode_values)
    }
}

/// Spectra and waveform of a snapshot blob.
type Decoded = (
    Option<(Vec<f32>, Vec<f32>)>,
    Option<(Vec<f32>, Vec<f32>)>,
    Vec<f32>,
);

fn decode_snapshot(b: &[u8]) -> Option<Decoded> {
    let mut r = Reader(b);
    let spectrum = |r: &mut Reader| -> Option<Option<(Vec<f32>, Vec<f32>)>> {
        let n = r.u32()? as usize;
        if n == 0 {
            return Some(None);
        }
        Some(Some((r.f32s(n)?, r.f32s(n)?)))
    };
    let raw = spectrum(&mut r)?;
    let env = spectrum(&mut r)?;
    let n = r.u32()? as usize;
    let scale = f32::from_bits(r.u32()?);
    let w = r
        .take(n.checked_mul(2)?)?
        .chunks_exact(2)
        .map(|c| f32::from(i16::from_le_bytes([c[0], c[1]])) * scale)
        .collect();
    Some((raw, env, w))
}

/// The metadata of a snapshot, as stored.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Meta {
    reason: serde_json::Value,
    sample_rate_hz: f64,
    first_sample_index: u64,
    shaft_hz: f64,
    verdict: String,
    raw: Option<SpectrumMeta>,
    envelope: Option<SpectrumMeta>,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct SpectrumMeta {
    unit: String,
    resolution_hz: f64,
    band_hz: Option<[f64; 2]>,
}

fn spectrum_meta(s: &Option<Spectrum>) -> Option<SpectrumMeta> {
    s.as_ref().map(|s| SpectrumMeta {
        unit: s.unit.clone(),
        resolution_hz: s.resolution_hz,
        band_hz: s.band_hz,
    })
}

fn configure(conn: &Connection, path: &Path) -> Result<(), HistoryError> {
    conn.busy_timeout(Duration::from_secs(5))
        .map_err(sq(path))?;
    Ok(())
}

impl WriteDb {
    /// Opens or creates the file and brings its schema up to date.
    pub fn open(path: &Path) -> Result<WriteDb, HistoryError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| HistoryError::Io {
                path: dir.display().to_string(),
                source: e,
            })?;
        }
        let conn = Connection::open(path).map_err(sq(path))?;
        configure(&conn, path)?;
        let version: i64 = conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(sq(path))?;
        if version > SCHEMA_VERSION {
            return Err(HistoryError::TooNew {
                path: path.display().to_string(),
                found: version,
            });
        }
        if version == 0 {
            // Set before the first table: freed pages can then be given back to the file
            // system after a retention pass.
            conn.execute_batch("PRAGMA auto_vacuum = INCREMENTAL;")
                .map_err(sq(path))?;
            conn.execute_batch(&format!(
                "BEGIN; {SCHEMA} PRAGMA user_version = {SCHEMA_VERSION}; COMMIT;"
            ))
            .map_err(sq(path))?;
        }
        // WAL, and FULL so that a committed second survives a power cut too (one fsync a
        // second).
        conn.execute_batch("PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL;")
            .map_err(sq(path))?;
        let mut ids = HashMap::new();
        {
            let mut st = conn
                .prepare("SELECT id, name FROM channels")
                .map_err(sq(path))?;
            let rows = st
                .query_map([], |r| Ok((r.get::<_, String>(1)?, r.get::<_, i64>(0)?)))
                .map_err(sq(path))?;
            for r in rows {
                let (n, i) = r.map_err(sq(path))?;
                ids.insert(n, i);
            }
        }
        Ok(WriteDb {
            conn,
            path: path.to_path_buf(),
            ids,
        })
    }

    fn channel_id(
        tx: &rusqlite::Transaction,
        ids: &mut HashMap<String, i64>,
        name: &str,
    ) -> rusqlite::Result<i64> {
        if let Some(&i) = ids.get(name) {
            return Ok(i);
        }
        tx.execute("INSERT OR IGNORE INTO channels (name) VALUES (?1)", [name])?;
        let i = tx.query_row("SELECT id FROM channels WHERE name = ?1", [name], |r| {
            r.get(0)
        })?;
        ids.insert(name.to_string(), i);
        Ok(i)
    }

    /// Commits a batch in one transaction; returns the payload bytes written.
    pub fn commit(&mut self, b: &Batch) -> Result<u64, HistoryError> {
        let path = self.path.clone();
        let mut ids = std::mem::take(&mut self.ids);
        let result = (|| -> rusqlite::Result<u64> {
            let tx = self.conn.transaction()?;
            let mut bytes = 0u64;
            let mut newest = i64::MIN;
            {
                let mut ins = tx.prepare_cached(
                    "INSERT OR REPLACE INTO trend (channel, time_ms, v) VALUES (?1, ?2, ?3)",
                )?;
                for r in &b.trend {
                    let c = Self::channel_id(&tx, &mut ids, &r.channel)?;
                    let v = encode_values(&r.values);
                    bytes += v.len() as u64 + 16;
                    ins.execute(params![c, r.time_ms, v])?;
                    newest = newest.max(r.time_ms);
                }
                let mut ins = tx.prepare_cached(
                    "INSERT INTO snapshots (channel, time_ms, meta, data) VALUES (?1, ?2, ?3, ?4)",
                )?;
                for s in &b.snapshots {
                    let c = Self::channel_id(&tx, &mut ids, &s.channel)?;
                    let meta = Meta {
                        reason: serde_json::to_value(&s.reason).unwrap_or_default(),
                        sample_rate_hz: s.sample_rate_hz,
                        first_sample_index: s.first_sample_index,
                        shaft_hz: s.shaft_hz,
                        verdict: s.verdict.clone(),
                        raw: spectrum_meta(&s.raw),
                        envelope: spectrum_meta(&s.envelope),
                    };
                    let meta = serde_json::to_string(&meta).unwrap_or_default();
                    let data = encode_snapshot(s);
                    bytes += (meta.len() + data.len() + 16) as u64;
                    ins.execute(params![c, s.time_ms, meta, data])?;
                    newest = newest.max(s.time_ms);
                }
                let mut ins = tx.prepare_cached(
                    "INSERT INTO transitions (channel, time_ms, rule, from_level, to_level) VALUES (?1, ?2, ?3, ?4, ?5)",
                )?;
                for t in &b.transitions {
                    let c = Self::channel_id(&tx, &mut ids, &t.channel)?;
                    bytes += (t.rule.len() + t.from.len() + t.to.len() + 16) as u64;
                    ins.execute(params![c, t.time_ms, t.rule, t.from, t.to])?;
                }
            }
            // Reports and their snapshots move the clock, transitions do not: one without a
            // report (a stream gone stale while a replayed history is served) carries the
            // wall clock, and would have the retention delete the recording as years old.
            if newest > i64::MIN {
                tx.execute(
                    "INSERT INTO clock (id, newest_ms) VALUES (0, ?1)
                     ON CONFLICT (id) DO UPDATE SET newest_ms = max(newest_ms, excluded.newest_ms)",
                    [newest],
                )?;
            }
            tx.commit()?;
            Ok(bytes)
        })();
        if result.is_err() {
            // Ids handed out inside a rolled-back transaction are not in the file.
            ids.clear();
            if let Ok(mut st) = self.conn.prepare("SELECT id, name FROM channels")
                && let Ok(rows) =
                    st.query_map([], |r| Ok((r.get::<_, String>(1)?, r.get::<_, i64>(0)?)))
            {
                ids.extend(rows.flatten());
            }
        }
        self.ids = ids;
        result.map_err(sq(&path))
    }

    /// One retention pass: folds trend rows older than the full-resolution span into
    /// buckets, deletes what is past its age, then the oldest data while the file is over
    /// its size, and gives the freed pages back.
    pub fn retention(&mut self, o: &HistoryOptions) -> Result<RetentionOutcome, HistoryError> {
        let path = self.path.clone();
        let r = self.retention_inner(o).map_err(sq(&path))?;
        Ok(r)
    }

    fn retention_inner(&mut self, o: &HistoryOptions) -> rusqlite::Result<RetentionOutcome> {
        let mut out = RetentionOutcome::default();
        let Some(now) = self
            .conn
            .query_row("SELECT newest_ms FROM clock WHERE id = 0", [], |r| {
                r.get::<_, i64>(0)
            })
            .optional()?
        else {
            out.live_bytes = live_bytes(&self.conn)?;
            return Ok(out);
        };
        let channels: Vec<i64> = {
            let mut st = self.conn.prepare("SELECT id FROM channels")?;
            st.query_map([], |r| r.get(0))?
                .collect::<rusqlite::Result<_>>()?
        };
        let agg = o.aggregate_ms.max(1);
        // Only whole buckets are folded, so a bucket is folded once.
        let fold_before = (now - o.full_resolution_ms).div_euclid(agg) * agg;
        for &c in &channels {
            out.deleted += self.fold(c, fold_before, agg)?;
        }
        let coarse = o.coarse_aggregate_ms.max(agg);
        if coarse > agg {
            let coarse_before = (now - o.coarse_after_ms).div_euclid(coarse) * coarse;
            for &c in &channels {
                out.deleted += self.fold_coarse(c, coarse_before, coarse)?;
            }
        }
        let tx = self.conn.transaction()?;
        for &c in &channels {
            let trend_cut = now - o.trend_ms;
            out.deleted += tx.execute(
                "DELETE FROM trend_agg WHERE channel = ?1 AND time_ms < ?2",
                params![c, trend_cut],
            )? as u64;
            out.deleted += tx.execute(
                "DELETE FROM trend WHERE channel = ?1 AND time_ms < ?2",
                params![c, trend_cut],
            )? as u64;
            out.deleted += tx.execute(
                "DELETE FROM transitions WHERE channel = ?1 AND time_ms < ?2",
                params![c, trend_cut],
            )? as u64;
            out.deleted += tx.execute(
                "DELETE FROM snapshots WHERE channel = ?1 AND time_ms < ?2",
                params![c, now - o.snapshot_ms],
            )? as u64;
            // Past the dense span, the first periodic snapshot of each sparse period stays;
            // those of alarm transitions all stay.
            out.deleted += tx.execute(
                "DELETE FROM snapshots WHERE channel = ?1 AND time_ms < ?2
                   AND json_extract(meta, '$.reason.kind') = 'periodic'
                   AND id NOT IN (
                     SELECT min(id) FROM snapshots WHERE channel = ?1 AND time_ms < ?2
                       AND json_extract(meta, '$.reason.kind') = 'periodic'
                     GROUP BY time_ms / ?3)",
                params![
                    c,
                    now - o.snapshot_dense_ms,
                    o.snapshot_sparse_every_ms.max(1)
                ],
            )? as u64;
        }
        tx.commit()?;
        // Over its size: the oldest tenth of the span goes, every kind of row, until the
        // file fits (at most twenty steps a pass; the next pass goes on).
        for _ in 0..20 {
            if live_bytes(&self.conn)? <= o.max_bytes {
                break;
            }
            let mut oldest = i64::MAX;
            for table in ["trend_agg", "trend", "snapshots"] {
                for &c in &channels {
                    let t: Option<i64> = self.conn.query_row(
                        &format!("SELECT min(time_ms) FROM {table} WHERE channel = ?1"),
                        [c],
                        |r| r.get(0),
                    )?;
                    if let Some(t) = t {
                        oldest = oldest.min(t);
                    }
                }
            }
            if oldest == i64::MAX {
                break;
            }
            let cut = oldest + ((now - oldest) / 10).max(agg);
            let tx = self.conn.transaction()?;
            for &c in &channels {
                for table in ["trend_agg", "trend", "snapshots", "transitions"] {
                    out.deleted += tx.execute(
                        &format!("DELETE FROM {table} WHERE channel = ?1 AND time_ms < ?2"),
                        params![c, cut],
                    )? as u64;
                }
            }
            tx.commit()?;
        }
        self.conn.execute_batch("PRAGMA incremental_vacuum;")?;
        out.live_bytes = live_bytes(&self.conn)?;
        Ok(out)
    }

    /// Folds the full-resolution rows of channel `c` before `before` into buckets of
    /// `agg` ms (merging with a bucket already folded); returns the rows folded.
    fn fold(&mut self, c: i64, before: i64, agg: i64) -> rusqlite::Result<u64> {
        let tx = self.conn.transaction()?;
        let mut buckets: std::collections::BTreeMap<i64, Acc> = Default::default();
        let mut n = 0u64;
        let mut last_t = i64::MIN;
        {
            let mut st = tx.prepare_cached(
                "SELECT time_ms, v FROM trend WHERE channel = ?1 AND time_ms < ?2 ORDER BY time_ms LIMIT 500000",
            )?;
            let mut rows = st.query(params![c, before])?;
            while let Some(r) = rows.next()? {
                let t: i64 = r.get(0)?;
                let v: Vec<u8> = r.get(1)?;
                let b = buckets.entry(t.div_euclid(agg) * agg).or_default();
                b.add_row(&decode_values(&v), 1);
                n += 1;
                last_t = t;
            }
        }
        if n == 0 {
            return Ok(0);
        }
        store_buckets(&tx, c, &mut buckets)?;
        // Only what was read: a pass cut short by the limit leaves the rest for the next.
        tx.execute(
            "DELETE FROM trend WHERE channel = ?1 AND time_ms <= ?2",
            params![c, last_t],
        )?;
        tx.commit()?;
        Ok(n)
    }
}

impl WriteDb {
    /// Folds the buckets of channel `c` before `before` into buckets of `coarse` ms. The
    /// bucket that starts a wide one is its seed and is merged into, never read as a
    /// fine one again, so each fine bucket is folded once. Returns the buckets folded.
    fn fold_coarse(&mut self, c: i64, before: i64, coarse: i64) -> rusqlite::Result<u64> {
        let tx = self.conn.transaction()?;
        let mut buckets: std::collections::BTreeMap<i64, Acc> = Default::default();
        let mut n = 0u64;
        let mut last_t = i64::MIN;
        {
            let mut st = tx.prepare_cached(
                "SELECT time_ms, n, v FROM trend_agg WHERE channel = ?1 AND time_ms < ?2 AND time_ms % ?3 != 0 ORDER BY time_ms LIMIT 500000",
            )?;
            let mut rows = st.query(params![c, before, coarse])?;
            while let Some(r) = rows.next()? {
                let t: i64 = r.get(0)?;
                let rows_in: i64 = r.get(1)?;
                let v: Vec<u8> = r.get(2)?;
                buckets
                    .entry(t.div_euclid(coarse) * coarse)
                    .or_default()
                    .add_agg(&decode_values(&v), rows_in.max(0) as u64);
                n += 1;
                last_t = t;
            }
        }
        if n == 0 {
            return Ok(0);
        }
        store_buckets(&tx, c, &mut buckets)?;
        tx.execute(
            "DELETE FROM trend_agg WHERE channel = ?1 AND time_ms <= ?2 AND time_ms < ?3 AND time_ms % ?4 != 0",
            params![c, last_t, before, coarse],
        )?;
        tx.commit()?;
        Ok(n)
    }
}

/// Writes the folded `buckets` of channel `c`, each merged with the bucket already stored
/// at its time.
fn store_buckets(
    tx: &rusqlite::Transaction<'_>,
    c: i64,
    buckets: &mut std::collections::BTreeMap<i64, Acc>,
) -> rusqlite::Result<()> {
    let mut old =
        tx.prepare_cached("SELECT n, v FROM trend_agg WHERE channel = ?1 AND time_ms = ?2")?;
    let mut put = tx.prepare_cached(
        "INSERT OR REPLACE INTO trend_agg (channel, time_ms, n, v) VALUES (?1, ?2, ?3, ?4)",
    )?;
    for (&t, acc) in buckets.iter_mut() {
        if let Some((on, ov)) = old
            .query_row(params![c, t], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?))
            })
            .optional()?
        {
            acc.add_agg(&decode_values(&ov), on.max(0) as u64);
        }
        put.execute(params![c, t, acc.rows as i64, encode_values(&acc.encode())])?;
    }
    Ok(())
}

/// Min, sum and count of each indicator over a bucket, and the rows it folds.
#[derive(Debug, Clone)]
struct Acc {
    min: [f32; N_INDICATORS],
    max: [f32; N_INDICATORS],
    sum: [f64; N_INDICATORS],
    n: [u64; N_INDICATORS],
    rows: u64,
}

impl Default for Acc {
    fn default() -> Self {
        Acc {
            min: [f32::INFINITY; N_INDICATORS],
            max: [f32::NEG_INFINITY; N_INDICATORS],
            sum: [0.0; N_INDICATORS],
            n: [0; N_INDICATORS],
            rows: 0,
        }
    }
}

impl Acc {
    fn add_row(&mut self, v: &[f32], rows: u64) {
        for (k, &x) in v.iter().take(N_INDICATORS).enumerate() {
            if x.is_finite() {
                self.min[k] = self.min[k].min(x);
                self.max[k] = self.max[k].max(x);
                self.sum[k] += f64::from(x);
                self.n[k] += 1;
            }
        }
        self.rows += rows;
    }

    /// Adds a folded row: (min, mean, max) per indicator over `rows` rows.
    fn add_agg(&mut self, v: &[f32], rows: u64) {
        for k in 0..N_INDICATORS.min(v.len() / 3) {
            let (lo, mean, hi) = (v[3 * k], v[3 * k + 1], v[3 * k + 2]);
            if mean.is_finite() {
                self.min[k] = self.min[k].min(lo);
                self.max[k] = self.max[k].max(hi);
                self.sum[k] += f64::from(mean) * rows as f64;
                self.n[k] += rows;
            }
        }
        self.rows += rows;
    }

    fn encode(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(3 * N_INDICATORS);
        for k in 0..N_INDICATORS {
            if self.n[k] == 0 {
                out.extend([f32::NAN; 3]);
            } else {
                out.extend([
                    self.min[k],
                    (self.sum[k] / self.n[k] as f64) as f32,
                    self.max[k],
                ]);
            }
        }
        out
    }
}

fn live_bytes(conn: &Connection) -> rusqlite::Result<u64> {
    let pages: i64 = conn.query_row("PRAGMA page_count", [], |r| r.get(0))?;
    let free: i64 = conn.query_row("PRAGMA freelist_count", [], |r| r.get(0))?;
    let size: i64 = conn.query_row("PRAGMA page_size", [], |r| r.get(0))?;
    Ok(((pages - free).max(0) * size) as u64)
}

/// A trend request.
#[derive(Debug, Clone, PartialEq)]
pub struct TrendQuery {
    /// Channel id.
    pub channel: String,
    /// Position in [`super::INDICATORS`].
    pub indicator: usize,
    /// From, ms since the epoch (inclusive).
    pub since_ms: i64,
    /// Until, ms since the epoch (exclusive).
    pub until_ms: i64,
    /// Buckets of the answer (at least 1).
    pub points: usize,
}

/// One bucket of a trend.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrendPoint {
    /// Start of the bucket, ms since the epoch.
    pub time_ms: i64,
    /// Smallest value in it.
    pub min: f64,
    /// Mean over its reports.
    pub mean: f64,
    /// Largest value.
    pub max: f64,
    /// Reports it holds.
    pub n: u64,
}

/// A trend answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trend {
    /// Channel id.
    pub channel: String,
    /// Indicator name.
    pub indicator: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// From, ms.
    pub since_ms: i64,
    /// Until, ms.
    pub until_ms: i64,
    /// Width of a bucket, ms.
    pub bucket_ms: i64,
    /// The non-empty buckets, oldest first.
    pub points: Vec<TrendPoint>,
}

/// A snapshot in a list.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SnapshotInfo {
    /// Snapshot id.
    pub id: i64,
    /// ms since the epoch.
    pub time_ms: i64,
    /// Why it was taken.
    pub reason: serde_json::Value,
    /// Verdict class of the window.
    pub verdict: String,
    /// Shaft speed, Hz.
    pub shaft_hz: f64,
}

/// A snapshot read back.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SnapshotData {
    /// Snapshot id.
    pub id: i64,
    /// The snapshot (the waveform as stored: 16-bit, scaled to its peak).
    #[serde(flatten)]
    pub snapshot: Snapshot,
}

/// A read-only connection to a history file.
pub struct HistoryReader {
    conn: Connection,
    path: std::path::PathBuf,
}

impl std::fmt::Debug for HistoryReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistoryReader")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl HistoryReader {
    /// Opens `path` read-only (it must exist).
    ///
    /// # Errors
    /// [`HistoryError::Sqlite`] when it cannot be opened.
    pub fn open(path: &Path) -> Result<HistoryReader, HistoryError> {
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sq(path))?;
        configure(&conn, path)?;
        Ok(HistoryReader {
            conn,
            path: path.to_path_buf(),
        })
    }

    fn err(&self) -> impl Fn(rusqlite::Error) -> HistoryError + '_ {
        sq(&self.path)
    }

    fn channel_id(&self, name: &str) -> Result<Option<i64>, HistoryError> {
        self.conn
            .query_row("SELECT id FROM channels WHERE name = ?1", [name], |r| {
                r.get(0)
            })
            .optional()
            .map_err(self.err())
    }

    /// The channels that have history.
    ///
    /// # Errors
    /// A database failure.
    pub fn channels(&self) -> Result<Vec<String>, HistoryError> {
        let mut st = self
            .conn
            .prepare("SELECT name FROM channels ORDER BY id")
            .map_err(self.err())?;
        let rows = st.query_map([], |r| r.get(0)).map_err(self.err())?;
        rows.collect::<rusqlite::Result<_>>().map_err(self.err())
    }

    /// The time of the newest row written, ms (the history's clock).
    ///
    /// # Errors
    /// A database failure.
    pub fn newest_ms(&self) -> Result<Option<i64>, HistoryError> {
        self.conn
            .query_row("SELECT newest_ms FROM clock WHERE id = 0", [], |r| r.get(0))
            .optional()
            .map_err(self.err())
    }

    /// Full-resolution and downsampled trend rows of the channel in the query's span.
    ///
    /// # Errors
    /// A database failure.
    pub fn trend_rows(
        &self,
        channel: &str,
        since_ms: i64,
        until_ms: i64,
    ) -> Result<Vec<TrendRow>, HistoryError> {
        let Some(c) = self.channel_id(channel)? else {
            return Ok(Vec::new());
        };
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT time_ms, v FROM trend WHERE channel = ?1 AND time_ms >= ?2 AND time_ms < ?3 ORDER BY time_ms",
            )
            .map_err(self.err())?;
        let mut rows = st
            .query(params![c, since_ms, until_ms])
            .map_err(self.err())?;
        let mut out = Vec::new();
        while let Some(r) = rows.next().map_err(self.err())? {
            let t: i64 = r.get(0).map_err(self.err())?;
            let v: Vec<u8> = r.get(1).map_err(self.err())?;
            let d = decode_values(&v);
            let mut values = [f32::NAN; N_INDICATORS];
            for (o, x) in values.iter_mut().zip(d) {
                *o = x;
            }
            out.push(TrendRow {
                channel: channel.to_string(),
                time_ms: t,
                values,
            });
        }
        Ok(out)
    }

    /// The trend of one indicator, in `points` buckets of equal width over the span, each
    /// with min, mean and max of the reports (or downsampled rows) it holds.
    ///
    /// # Errors
    /// A database failure.
    pub fn trend(&self, q: &TrendQuery) -> Result<Trend, HistoryError> {
        let points = q.points.max(1);
        let span = (q.until_ms - q.since_ms).max(1);
        let bucket_ms = ((span + points as i64 - 1) / points as i64).max(1);
        let k = q.indicator.min(N_INDICATORS - 1);
        let mut acc: Vec<(f64, f64, f64, u64)> =
            vec![(f64::INFINITY, 0.0, f64::NEG_INFINITY, 0); points];
        let mut add = |t: i64, lo: f64, mean: f64, hi: f64, n: u64| {
            let i = ((t - q.since_ms) / bucket_ms) as usize;
            if let Some(a) = acc.get_mut(i)
                && mean.is_finite()
            {
                a.0 = a.0.min(lo);
                a.1 += mean * n as f64;
                a.2 = a.2.max(hi);
                a.3 += n;
            }
        };
        if let Some(c) = self.channel_id(&q.channel)? {
            let mut st = self
                .conn
                .prepare_cached(
                    "SELECT time_ms, n, v FROM trend_agg WHERE channel = ?1 AND time_ms >= ?2 AND time_ms < ?3",
                )
                .map_err(self.err())?;
            let mut rows = st
                .query(params![c, q.since_ms, q.until_ms])
                .map_err(self.err())?;
            while let Some(r) = rows.next().map_err(self.err())? {
                let t: i64 = r.get(0).map_err(self.err())?;
                let n: i64 = r.get(1).map_err(self.err())?;
                let v: rusqlite::types::ValueRef = r.get_ref(2).map_err(self.err())?;
                let b = v.as_blob().unwrap_or(&[]);
                if b.len() >= 12 * (k + 1) {
                    let d = decode_values(&b[12 * k..12 * k + 12]);
                    add(
                        t,
                        f64::from(d[0]),
                        f64::from(d[1]),
                        f64::from(d[2]),
                        n.max(1) as u64,
                    );
                }
            }
            let mut st = self
                .conn
                .prepare_cached(
                    "SELECT time_ms, v FROM trend WHERE channel = ?1 AND time_ms >= ?2 AND time_ms < ?3",
                )
                .map_err(self.err())?;
            let mut rows = st
                .query(params![c, q.since_ms, q.until_ms])
                .map_err(self.err())?;
            while let Some(r) = rows.next().map_err(self.err())? {
                let t: i64 = r.get(0).map_err(self.err())?;
                let v: rusqlite::types::ValueRef = r.get_ref(1).map_err(self.err())?;
                let b = v.as_blob().unwrap_or(&[]);
                if b.len() >= 4 * (k + 1) {
                    let x = f64::from(decode_values(&b[4 * k..4 * k + 4])[0]);
                    add(t, x, x, x, 1);
                }
            }
        }
        let out = acc
            .into_iter()
            .enumerate()
            .filter(|(_, a)| a.3 > 0)
            .map(|(i, a)| TrendPoint {
                time_ms: q.since_ms + i as i64 * bucket_ms,
                min: a.0,
                mean: a.1 / a.3 as f64,
                max: a.2,
                n: a.3,
            })
            .collect();
        Ok(Trend {
            channel: q.channel.clone(),
            indicator: super::INDICATORS[k],
            unit: super::UNITS[k],
            since_ms: q.since_ms,
            until_ms: q.until_ms,
            bucket_ms,
            points: out,
        })
    }

    /// The channel's snapshots in `[since, until)`, oldest first, at most `limit`.
    ///
    /// # Errors
    /// A database failure.
    pub fn snapshots(
        &self,
        channel: &str,
        since_ms: i64,
        until_ms: i64,
        limit: usize,
    ) -> Result<Vec<SnapshotInfo>, HistoryError> {
        let Some(c) = self.channel_id(channel)? else {
            return Ok(Vec::new());
        };
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT id, time_ms, meta FROM snapshots WHERE channel = ?1 AND time_ms >= ?2 AND time_ms < ?3 ORDER BY time_ms, id LIMIT ?4",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map(params![c, since_ms, until_ms, limit as i64], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, String>(2)?,
                ))
            })
            .map_err(self.err())?;
        let mut out = Vec::new();
        for r in rows {
            let (id, t, meta) = r.map_err(self.err())?;
            let m: Meta = serde_json::from_str(&meta).map_err(|e| HistoryError::Corrupt {
                path: self.path.display().to_string(),
                what: format!("snapshot {id}: {e}"),
            })?;
            out.push(SnapshotInfo {
                id,
                time_ms: t,
                reason: m.reason,
                verdict: m.verdict,
                shaft_hz: m.shaft_hz,
            });
        }
        Ok(out)
    }

    /// Snapshot `id` of `channel`, if there is one.
    ///
    /// # Errors
    /// A database failure, or a row that does not decode.
    pub fn snapshot(&self, channel: &str, id: i64) -> Result<Option<SnapshotData>, HistoryError> {
        let Some(c) = self.channel_id(channel)? else {
            return Ok(None);
        };
        let row = self
            .conn
            .query_row(
                "SELECT time_ms, meta, data FROM snapshots WHERE id = ?1 AND channel = ?2",
                params![id, c],
                |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, Vec<u8>>(2)?,
                    ))
                },
            )
            .optional()
            .map_err(self.err())?;
        let Some((t, meta, data)) = row else {
            return Ok(None);
        };
        let corrupt = |what: String| HistoryError::Corrupt {
            path: self.path.display().to_string(),
            what: format!("snapshot {id}: {what}"),
        };
        let m: Meta = serde_json::from_str(&meta).map_err(|e| corrupt(e.to_string()))?;
        let (raw, env, waveform) =
            decode_snapshot(&data).ok_or_else(|| corrupt("truncated data".into()))?;
        let spectrum = |meta: Option<SpectrumMeta>, d: Option<(Vec<f32>, Vec<f32>)>| {
            let (m, (f, v)) = (meta?, d?);
            Some(Spectrum {
                unit: m.unit,
                resolution_hz: m.resolution_hz,
                band_hz: m.band_hz,
                frequency_hz: f,
                values: v,
            })
        };
        let reason = serde_json::from_value(m.reason.clone()).unwrap_or(SnapshotReason::Periodic);
        Ok(Some(SnapshotData {
            id,
            snapshot: Snapshot {
                channel: channel.to_string(),
                time_ms: t,
                reason,
                sample_rate_hz: m.sample_rate_hz,
                first_sample_index: m.first_sample_index,
                shaft_hz: m.shaft_hz,
                verdict: m.verdict,
                raw: spectrum(m.raw, raw),
                envelope: spectrum(m.envelope, env),
                waveform,
            },
        }))
    }

    /// The channel's alarm transitions in `[since, until)`, oldest first, at most `limit`.
    ///
    /// # Errors
    /// A database failure.
    pub fn transitions(
        &self,
        channel: &str,
        since_ms: i64,
        until_ms: i64,
        limit: usize,
    ) -> Result<Vec<TransitionRow>, HistoryError> {
        let Some(c) = self.channel_id(channel)? else {
            return Ok(Vec::new());
        };
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT time_ms, rule, from_level, to_level FROM transitions WHERE channel = ?1 AND time_ms >= ?2 AND time_ms < ?3 ORDER BY time_ms, id LIMIT ?4",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map(params![c, since_ms, until_ms, limit as i64], |r| {
                Ok(TransitionRow {
                    channel: channel.to_string(),
                    time_ms: r.get(0)?,
                    rule: r.get(1)?,
                    from: r.get(2)?,
                    to: r.get(3)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<rusqlite::Result<_>>().map_err(self.err())
    }

    /// Rows in each table: (trend, downsampled, snapshots, transitions).
    ///
    /// # Errors
    /// A database failure.
    pub fn counts(&self) -> Result<[u64; 4], HistoryError> {
        let mut out = [0u64; 4];
        for (o, t) in out
            .iter_mut()
            .zip(["trend", "trend_agg", "snapshots", "transitions"])
        {
            let n: i64 = self
                .conn
                .query_row(&format!("SELECT count(*) FROM {t}"), [], |r| r.get(0))
                .map_err(self.err())?;
            *o = n as u64;
        }
        Ok(out)
    }

    /// Live bytes of the file.
    ///
    /// # Errors
    /// A database failure.
    pub fn live_bytes(&self) -> Result<u64, HistoryError> {
        live_bytes(&self.conn).map_err(self.err())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::history::{HistoryOptions, SnapshotLimits};

    fn row(ch: &str, t: i64, x: f32) -> TrendRow {
        let mut values = [f32::NAN; N_INDICATORS];
        values[0] = x;
        values[3] = 3.0;
        TrendRow {
            channel: ch.into(),
            time_ms: t,
            values,
        }
    }

    fn options() -> HistoryOptions {
        HistoryOptions {
            snapshot_every_ms: 600_000,
            full_resolution_ms: 3_600_000,
            aggregate_ms: 60_000,
            coarse_after_ms: 100 * 86_400_000,
            coarse_aggregate_ms: 60_000,
            snapshot_dense_ms: 100 * 86_400_000,
            snapshot_sparse_every_ms: 3_600_000,
            trend_ms: 10 * 3_600_000,
            snapshot_ms: 10 * 3_600_000,
            max_bytes: 1 << 40,
            limits: SnapshotLimits {
                points: 64,
                waveform_samples: 128,
            },
            retention_every: Duration::from_secs(60),
        }
    }

    #[test]
    fn trend_buckets_fold_and_age_out() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.sqlite");
        let mut db = WriteDb::open(&path).unwrap();
        // Five hours of one row a second, value = minute of the hour.
        let mut b = Batch::default();
        for s in 0..5 * 3600 {
            b.trend.push(row("a", s * 1000, (s / 60 % 60) as f32));
        }
        db.commit(&b).unwrap();
        let r = HistoryReader::open(&path).unwrap();
        let q = |since, until, points| TrendQuery {
            channel: "a".into(),
            indicator: 0,
            since_ms: since,
            until_ms: until,
            points,
        };
        let t = r.trend(&q(0, 3_600_000, 60)).unwrap();
        assert_eq!(t.points.len(), 60);
        assert_eq!(t.bucket_ms, 60_000);
        assert_eq!(t.points[7].min, 7.0);
        assert_eq!(t.points[7].max, 7.0);
        assert_eq!(t.points[7].n, 60);
        let t = r.trend(&q(0, 3_600_000, 4)).unwrap();
        assert_eq!(
            (t.points[0].min, t.points[0].max, t.points[0].n),
            (0.0, 14.0, 900)
        );
        // Rows older than an hour before the newest (4 h 59 min) are folded per minute.
        let out = db.retention(&options()).unwrap();
        let [raw, agg, _, _] = r.counts().unwrap();
        assert!(out.deleted > 0);
        // The newest row is at 4:59:59: whole minutes before 3:59 are folded.
        assert_eq!(agg, 239, "the minutes before 3:59");
        assert_eq!(raw, 3660, "the last hour and a minute stay whole");
        let t = r.trend(&q(0, 3_600_000, 4)).unwrap();
        assert_eq!(
            (t.points[0].min, t.points[0].max, t.points[0].n),
            (0.0, 14.0, 900)
        );
        assert!((t.points[0].mean - 7.0).abs() < 1e-9);
        // Age: a row ten hours later pushes the first hours out.
        let mut b = Batch::default();
        b.trend.push(row("a", 12 * 3_600_000, 1.0));
        db.commit(&b).unwrap();
        db.retention(&options()).unwrap();
        let t = r.trend(&q(0, 2 * 3_600_000, 2)).unwrap();
        assert!(t.points.is_empty(), "{:?}", t.points);
        let t = r.trend(&q(0, 13 * 3_600_000, 13)).unwrap();
        assert_eq!(t.points.iter().map(|p| p.n).sum::<u64>(), 3 * 3600 + 1);
    }

    #[test]
    fn a_transition_on_another_clock_does_not_age_the_history() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.sqlite");
        let mut db = WriteDb::open(&path).unwrap();
        // A recording's hour, then a sensor fault dated sixteen years later.
        let mut b = Batch::default();
        for s in 0..3600 {
            b.trend.push(row("a", 1_291_196_379_000 + s * 1000, 1.0));
        }
        b.transitions.push(TransitionRow {
            channel: "a".into(),
            time_ms: 1_797_879_168_000,
            rule: "sensor".into(),
            from: "ok".into(),
            to: "sensor_fault".into(),
        });
        db.commit(&b).unwrap();
        db.retention(&options()).unwrap();
        let r = HistoryReader::open(&path).unwrap();
        assert_eq!(r.newest_ms().unwrap(), Some(1_291_196_379_000 + 3_599_000));
        let [raw, agg, _, transitions] = r.counts().unwrap();
        assert_eq!((raw + agg > 0, transitions), (true, 1), "nothing aged out");
    }

    #[test]
    fn old_buckets_fold_wider_and_old_snapshots_thin_out() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.sqlite");
        let mut db = WriteDb::open(&path).unwrap();
        let snap = |t: i64, reason: SnapshotReason| Snapshot {
            channel: "a".into(),
            time_ms: t,
            reason,
            sample_rate_hz: 1000.0,
            first_sample_index: 0,
            shaft_hz: 10.0,
            verdict: "normal".into(),
            raw: None,
            envelope: None,
            waveform: vec![0.5; 16],
        };
        // Five hours of one row a second (value = minute of the hour), a periodic
        // snapshot every ten minutes and one of a transition at 0:35.
        let mut b = Batch::default();
        for s in 0..5 * 3600 {
            b.trend.push(row("a", s * 1000, (s / 60 % 60) as f32));
        }
        for m in (0..300).step_by(10) {
            b.snapshots.push(snap(m * 60_000, SnapshotReason::Periodic));
        }
        let transition = SnapshotReason::Transition {
            rule: "r".into(),
            level: "alert".into(),
        };
        b.snapshots.push(snap(35 * 60_000, transition.clone()));
        db.commit(&b).unwrap();
        let o = HistoryOptions {
            coarse_after_ms: 2 * 3_600_000,
            coarse_aggregate_ms: 900_000,
            snapshot_dense_ms: 2 * 3_600_000,
            snapshot_sparse_every_ms: 3_600_000,
            ..options()
        };
        db.retention(&o).unwrap();
        let r = HistoryReader::open(&path).unwrap();
        // Newest 4:59:59: minutes before 3:59 folded, and before 2:45 (two hours back,
        // on the 15-minute grid) folded again: 11 wide buckets and 74 minutes.
        let [raw, agg, snaps, _] = r.counts().unwrap();
        assert_eq!((raw, agg), (3660, 11 + 74));
        let t = r
            .trend(&TrendQuery {
                channel: "a".into(),
                indicator: 0,
                since_ms: 0,
                until_ms: 3 * 3_600_000,
                points: 12,
            })
            .unwrap();
        assert_eq!(t.points.len(), 12);
        for p in &t.points {
            assert_eq!((p.n, p.min), (900, (p.time_ms / 60_000 % 60) as f64));
            assert_eq!(p.max, p.min + 14.0);
            assert!((p.mean - (p.min + 7.0)).abs() < 1e-6, "{p:?}");
        }
        // A second pass folds nothing twice.
        db.retention(&o).unwrap();
        assert_eq!(r.counts().unwrap()[1], 11 + 74);
        // Snapshots before 2:59:59: the first of each hour (0:00, 1:00, 2:00) and the
        // transition's; the twelve after it all.
        assert_eq!(snaps, 3 + 1 + 12);
        let left: Vec<i64> = r
            .snapshots("a", 0, 3 * 3_600_000 + 15 * 60_000, 100)
            .unwrap()
            .iter()
            .map(|s| s.time_ms / 60_000)
            .collect();
        let mut sorted = left.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, [0, 35, 60, 120, 180, 190]);
    }

    #[test]
    fn size_retention_deletes_the_oldest_and_snapshots_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.sqlite");
        let mut db = WriteDb::open(&path).unwrap();
        let snap = |t: i64| Snapshot {
            channel: "a".into(),
            time_ms: t,
            reason: SnapshotReason::Transition {
                rule: "r".into(),
                level: "alert".into(),
            },
            sample_rate_hz: 1000.0,
            first_sample_index: 7,
            shaft_hz: 10.0,
            verdict: "normal".into(),
            raw: Some(Spectrum {
                unit: "u".into(),
                resolution_hz: 0.5,
                band_hz: None,
                frequency_hz: vec![1.0, 2.0],
                values: vec![3.0, 4.0],
            }),
            envelope: None,
            waveform: (0..2000).map(|i| (i as f32 * 0.01).sin()).collect(),
        };
        let mut b = Batch::default();
        for i in 0..400 {
            b.snapshots.push(snap(i * 60_000));
        }
        db.commit(&b).unwrap();
        let r = HistoryReader::open(&path).unwrap();
        let list = r.snapshots("a", 0, i64::MAX, 10).unwrap();
        assert_eq!(list.len(), 10);
        let got = r.snapshot("a", list[3].id).unwrap().unwrap();
        assert_eq!(got.snapshot.time_ms, 180_000);
        assert_eq!(got.snapshot.raw, snap(0).raw);
        assert_eq!(got.snapshot.reason, snap(0).reason);
        let w = snap(0).waveform;
        assert!(
            got.snapshot
                .waveform
                .iter()
                .zip(&w)
                .all(|(a, b)| (a - b).abs() < 1e-4)
        );
        assert!(r.snapshot("b", list[3].id).unwrap().is_none());
        let before = r.live_bytes().unwrap();
        let o = HistoryOptions {
            max_bytes: before / 2,
            ..options()
        };
        db.retention(&o).unwrap();
        let after = r.live_bytes().unwrap();
        assert!(after <= before / 2, "{after} > {}", before / 2);
        let left = r.snapshots("a", 0, i64::MAX, 1000).unwrap();
        assert!(left.len() < 400 && !left.is_empty());
        assert_eq!(
            left.last().unwrap().time_ms,
            399 * 60_000,
            "the newest stays"
        );
        let file = std::fs::metadata(&path).unwrap().len();
        let _ = file;
    }
}
