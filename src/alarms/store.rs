//! The alarm history in SQLite: versioned schema migrations, WAL, and one transaction per
//! batch of transitions that writes each transition with its evidence, the alarm's new
//! state and the outbox rows of every sink together — so a crash at any instant leaves
//! either all of a transition or none of it, and every committed transition has its
//! notifications queued.
//!
//! Acknowledgements and baseline resets are stored with who (the token's name) and when.

use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use std::path::Path;
use std::time::Duration;

/// The schema version this build writes.
pub const SCHEMA_VERSION: i64 = 2;

const MIGRATIONS: [&str; 2] = [
    r#"
CREATE TABLE alarms (
    id INTEGER PRIMARY KEY,
    channel TEXT NOT NULL,
    rule TEXT NOT NULL,
    level TEXT NOT NULL,
    acked INTEGER NOT NULL DEFAULT 0,
    since_ms INTEGER NOT NULL,
    last_transition INTEGER,
    UNIQUE (channel, rule)
);
CREATE TABLE transitions (
    id INTEGER PRIMARY KEY,
    alarm_id INTEGER NOT NULL REFERENCES alarms(id),
    time_ms INTEGER NOT NULL,
    channel TEXT NOT NULL,
    rule TEXT NOT NULL,
    from_level TEXT NOT NULL,
    to_level TEXT NOT NULL,
    value REAL,
    message TEXT NOT NULL,
    evidence TEXT NOT NULL
);
CREATE INDEX transitions_by_channel ON transitions (channel, time_ms);
CREATE INDEX transitions_by_time ON transitions (time_ms);
CREATE TABLE outbox (
    id INTEGER PRIMARY KEY,
    transition_id INTEGER NOT NULL REFERENCES transitions(id),
    sink TEXT NOT NULL,
    message_id TEXT NOT NULL UNIQUE,
    channel TEXT NOT NULL,
    payload TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    next_attempt_ms INTEGER NOT NULL,
    delivered_ms INTEGER,
    dead_ms INTEGER,
    last_error TEXT
);
CREATE INDEX outbox_due ON outbox (sink, delivered_ms, dead_ms, id);
CREATE TABLE acknowledgements (
    id INTEGER PRIMARY KEY,
    alarm_id INTEGER NOT NULL REFERENCES alarms(id),
    time_ms INTEGER NOT NULL,
    who TEXT NOT NULL
);
CREATE TABLE baseline_resets (
    id INTEGER PRIMARY KEY,
    channel TEXT NOT NULL,
    time_ms INTEGER NOT NULL,
    who TEXT NOT NULL
);
CREATE TABLE sinks (
    name TEXT PRIMARY KEY,
    disabled_ms INTEGER,
    reason TEXT
);
"#,
    // A random nonce of this database in every webhook id, so that two daemons, or one
    // whose database was reset, never send the same id for different notifications; a
    // sink paused by HTTP 410 keeps its rows pending, and `resumed_ms` restarts their
    // maximum age; partial indexes keep the scrape-time counts independent of how many
    // rows were delivered.
    r#"
CREATE TABLE meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
INSERT INTO meta (key, value) VALUES ('nonce', lower(hex(randomblob(8))));
ALTER TABLE sinks ADD COLUMN resumed_ms INTEGER;
UPDATE outbox SET dead_ms = NULL, last_error = 'kept while the sink was paused (HTTP 410 Gone)'
    WHERE delivered_ms IS NULL AND dead_ms IS NOT NULL
    AND last_error = 'sink disabled (HTTP 410 Gone)';
CREATE INDEX outbox_pending ON outbox (created_ms) WHERE delivered_ms IS NULL AND dead_ms IS NULL;
CREATE INDEX outbox_dead ON outbox (dead_ms) WHERE dead_ms IS NOT NULL;
CREATE INDEX outbox_delivered ON outbox (delivered_ms) WHERE delivered_ms IS NOT NULL;
CREATE INDEX outbox_by_transition ON outbox (transition_id);
"#,
];

/// A store failure.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite refused.
    #[error("alarm database {path}: {source}")]
    Sqlite {
        /// The database file.
        path: String,
        /// The failure.
        source: rusqlite::Error,
    },
    /// The file was written by a newer rotorwatch.
    #[error(
        "alarm database {path} has schema version {found}; this rotorwatch knows up to {SCHEMA_VERSION} — upgrade rotorwatch or point [alarms] database elsewhere"
    )]
    TooNew {
        /// The database file.
        path: String,
        /// Its version.
        found: i64,
    },
    /// The directory could not be created.
    #[error("cannot create {path}: {source}")]
    Io {
        /// The directory.
        path: String,
        /// The failure.
        source: std::io::Error,
    },
}

/// An alarm as stored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredAlarm {
    /// Alarm id (for acknowledgement).
    pub id: i64,
    /// Channel.
    pub channel: String,
    /// Rule.
    pub rule: String,
    /// Level name.
    pub level: String,
    /// Acknowledged since it rose.
    pub acked: bool,
    /// When it reached this level, ms since the epoch.
    pub since_ms: i64,
    /// The transition that put it there.
    pub last_transition: Option<i64>,
}

/// A transition to store.
#[derive(Debug, Clone)]
pub struct NewTransition {
    /// Channel.
    pub channel: String,
    /// Rule.
    pub rule: String,
    /// Level before.
    pub from: String,
    /// Level after.
    pub to: String,
    /// Whether the alarm is acknowledged after it (a rise clears it).
    pub acked: bool,
    /// The value the rule read.
    pub value: Option<f64>,
    /// One sentence.
    pub message: String,
    /// The report's evidence (JSON).
    pub evidence: serde_json::Value,
    /// When, ms since the epoch.
    pub time_ms: i64,
    /// Per sink: (sink name, payload JSON) — one outbox row each.
    pub outbox: Vec<(String, serde_json::Value)>,
}

/// A stored transition.
#[derive(Debug, Clone, Serialize)]
pub struct TransitionRow {
    /// Transition id.
    pub id: i64,
    /// Alarm id.
    pub alarm_id: i64,
    /// When, ms since the epoch.
    pub time_ms: i64,
    /// Channel.
    pub channel: String,
    /// Rule.
    pub rule: String,
    /// Level before.
    pub from: String,
    /// Level after.
    pub to: String,
    /// Value read.
    pub value: Option<f64>,
    /// Message.
    pub message: String,
    /// Evidence.
    pub evidence: serde_json::Value,
}

/// An outbox row.
#[derive(Debug, Clone, Serialize)]
pub struct OutboxRow {
    /// Row id.
    pub id: i64,
    /// Its transition.
    pub transition_id: i64,
    /// Sink name.
    pub sink: String,
    /// The idempotency id (`webhook-id`).
    pub message_id: String,
    /// Channel.
    pub channel: String,
    /// Body.
    #[serde(skip)]
    pub payload: String,
    /// Created, ms since the epoch.
    pub created_ms: i64,
    /// Delivery attempts.
    pub attempts: i64,
    /// Next attempt, ms since the epoch.
    pub next_attempt_ms: i64,
    /// Delivered at.
    pub delivered_ms: Option<i64>,
    /// Given up at (a dead letter).
    pub dead_ms: Option<i64>,
    /// The last failure.
    pub last_error: Option<String>,
}

/// How much history is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    /// Rows older than this go.
    pub max_age: Duration,
    /// At most this many transitions stay, the newest.
    pub transitions: u64,
    /// At most this many delivered or dead notifications stay, the newest.
    pub notifications: u64,
}

/// Rows one pruning step deletes at most, so that it holds the write lock briefly.
pub const PRUNE_BATCH: usize = 2000;

/// A filter of the history.
#[derive(Debug, Clone, Default)]
pub struct HistoryFilter {
    /// One channel.
    pub channel: Option<String>,
    /// Transitions to this level.
    pub level: Option<String>,
    /// From, ms since the epoch.
    pub since_ms: Option<i64>,
    /// Until, ms since the epoch.
    pub until_ms: Option<i64>,
    /// Most rows (newest first).
    pub limit: usize,
    /// Only rows older than this id: the cursor of the next page.
    pub before_id: Option<i64>,
}

/// The database.
#[derive(Debug)]
pub struct Store {
    conn: Connection,
    path: String,
    nonce: String,
}

/// A sink's delivery state as stored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SinkState {
    /// Sink name.
    pub name: String,
    /// Paused (by HTTP 410 Gone) since, ms since the epoch; `None` when delivering.
    pub paused_ms: Option<i64>,
    /// Why it was paused.
    pub reason: Option<String>,
    /// Last resumed, ms since the epoch: the maximum age of its rows counts from here.
    pub resumed_ms: Option<i64>,
}

fn outbox_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<OutboxRow> {
    Ok(OutboxRow {
        id: r.get(0)?,
        transition_id: r.get(1)?,
        sink: r.get(2)?,
        message_id: r.get(3)?,
        channel: r.get(4)?,
        payload: r.get(5)?,
        created_ms: r.get(6)?,
        attempts: r.get(7)?,
        next_attempt_ms: r.get(8)?,
        delivered_ms: r.get(9)?,
        dead_ms: r.get(10)?,
        last_error: r.get(11)?,
    })
}

const OUTBOX_COLS: &str = "id, transition_id, sink, message_id, channel, payload, created_ms, attempts, next_attempt_ms, delivered_ms, dead_ms, last_error";

impl Store {
    /// Opens (creating it and its directory if needed) and migrates the database.
    ///
    /// # Errors
    /// [`StoreError`] when the file cannot be opened or migrated, or is newer.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let p = path.display().to_string();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let sql = |source| StoreError::Sqlite {
            path: p.clone(),
            source,
        };
        let mut conn = Connection::open(path).map_err(sql)?;
        conn.busy_timeout(Duration::from_secs(5)).map_err(sql)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(sql)?;
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(sql)?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(sql)?;
        // Migrate under a write lock, reading the version inside it: two processes that
        // open a new file at once must not both create the tables.
        let tx = conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(sql)?;
        let version: i64 = tx
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(sql)?;
        if version > SCHEMA_VERSION {
            return Err(StoreError::TooNew {
                path: p,
                found: version,
            });
        }
        for (i, m) in MIGRATIONS.iter().enumerate().skip(version as usize) {
            tx.execute_batch(m).map_err(sql)?;
            tx.pragma_update(None, "user_version", i as i64 + 1)
                .map_err(sql)?;
        }
        let nonce: String = tx
            .query_row("SELECT value FROM meta WHERE key = 'nonce'", [], |r| {
                r.get(0)
            })
            .map_err(sql)?;
        tx.commit().map_err(sql)?;
        Ok(Store {
            conn,
            path: p,
            nonce,
        })
    }

    fn err(&self, source: rusqlite::Error) -> StoreError {
        StoreError::Sqlite {
            path: self.path.clone(),
            source,
        }
    }

    /// Every alarm's stored state.
    ///
    /// # Errors
    /// A database failure.
    pub fn alarms(&self) -> Result<Vec<StoredAlarm>, StoreError> {
        let mut st = self
            .conn
            .prepare("SELECT id, channel, rule, level, acked, since_ms, last_transition FROM alarms ORDER BY id")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| {
                Ok(StoredAlarm {
                    id: r.get(0)?,
                    channel: r.get(1)?,
                    rule: r.get(2)?,
                    level: r.get(3)?,
                    acked: r.get::<_, i64>(4)? != 0,
                    since_ms: r.get(5)?,
                    last_transition: r.get(6)?,
                })
            })
            .map_err(|e| self.err(e))?
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// The alarm of `channel` and `rule`, created at ok when new; returns its id.
    ///
    /// # Errors
    /// A database failure.
    pub fn ensure_alarm(&self, channel: &str, rule: &str, now_ms: i64) -> Result<i64, StoreError> {
        self.conn
            .execute(
                "INSERT INTO alarms (channel, rule, level, since_ms) VALUES (?1, ?2, 'ok', ?3) ON CONFLICT (channel, rule) DO NOTHING",
                params![channel, rule, now_ms],
            )
            .map_err(|e| self.err(e))?;
        self.conn
            .query_row(
                "SELECT id FROM alarms WHERE channel = ?1 AND rule = ?2",
                params![channel, rule],
                |r| r.get(0),
            )
            .map_err(|e| self.err(e))
    }

    /// Writes a batch of transitions, the alarms' new states and their outbox rows in one
    /// transaction; returns the transition ids.
    ///
    /// # Errors
    /// A database failure (nothing of the batch is written).
    pub fn commit(&mut self, batch: &[NewTransition]) -> Result<Vec<i64>, StoreError> {
        let path = self.path.clone();
        let sql = |source| StoreError::Sqlite {
            path: path.clone(),
            source,
        };
        let tx = self.conn.transaction().map_err(sql)?;
        let mut ids = Vec::with_capacity(batch.len());
        for t in batch {
            tx.execute(
                "INSERT INTO alarms (channel, rule, level, since_ms) VALUES (?1, ?2, 'ok', ?3) ON CONFLICT (channel, rule) DO NOTHING",
                params![t.channel, t.rule, t.time_ms],
            )
            .map_err(sql)?;
            let alarm_id: i64 = tx
                .query_row(
                    "SELECT id FROM alarms WHERE channel = ?1 AND rule = ?2",
                    params![t.channel, t.rule],
                    |r| r.get(0),
                )
                .map_err(sql)?;
            tx.execute(
                "INSERT INTO transitions (alarm_id, time_ms, channel, rule, from_level, to_level, value, message, evidence) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![alarm_id, t.time_ms, t.channel, t.rule, t.from, t.to, t.value, t.message, t.evidence.to_string()],
            )
            .map_err(sql)?;
            let id = tx.last_insert_rowid();
            tx.execute(
                "UPDATE alarms SET level = ?1, acked = ?2, since_ms = ?3, last_transition = ?4 WHERE id = ?5",
                params![t.to, i64::from(t.acked), t.time_ms, id, alarm_id],
            )
            .map_err(sql)?;
            for (sink, payload) in &t.outbox {
                tx.execute(
                    "INSERT INTO outbox (transition_id, sink, message_id, channel, payload, created_ms, next_attempt_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?6)",
                    params![
                        id,
                        sink,
                        format!("msg_{id}_{sink}_{}", self.nonce),
                        t.channel,
                        payload.to_string(),
                        t.time_ms,
                    ],
                )
                .map_err(sql)?;
            }
            ids.push(id);
        }
        tx.commit().map_err(sql)?;
        Ok(ids)
    }

    /// Records an acknowledgement of alarm `id` by `who`; returns the alarm, or `None`
    /// when there is no such alarm.
    ///
    /// # Errors
    /// A database failure.
    pub fn acknowledge(
        &mut self,
        id: i64,
        who: &str,
        now_ms: i64,
    ) -> Result<Option<StoredAlarm>, StoreError> {
        let path = self.path.clone();
        let sql = |source| StoreError::Sqlite {
            path: path.clone(),
            source,
        };
        let tx = self.conn.transaction().map_err(sql)?;
        let n = tx
            .execute(
                "UPDATE alarms SET acked = 1 WHERE id = ?1 AND level != 'ok'",
                params![id],
            )
            .map_err(sql)?;
        let exists: bool = tx
            .query_row(
                "SELECT COUNT(*) FROM alarms WHERE id = ?1",
                params![id],
                |r| r.get::<_, i64>(0),
            )
            .map_err(sql)?
            > 0;
        if n > 0 {
            tx.execute(
                "INSERT INTO acknowledgements (alarm_id, time_ms, who) VALUES (?1, ?2, ?3)",
                params![id, now_ms, who],
            )
            .map_err(sql)?;
        }
        tx.commit().map_err(sql)?;
        if !exists {
            return Ok(None);
        }
        Ok(self.alarms()?.into_iter().find(|a| a.id == id))
    }

    /// Records a baseline reset of `channel` by `who`.
    ///
    /// # Errors
    /// A database failure.
    pub fn record_baseline_reset(
        &self,
        channel: &str,
        who: &str,
        now_ms: i64,
    ) -> Result<(), StoreError> {
        self.conn
            .execute(
                "INSERT INTO baseline_resets (channel, time_ms, who) VALUES (?1, ?2, ?3)",
                params![channel, now_ms, who],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Transitions matching `f`, newest first.
    ///
    /// # Errors
    /// A database failure.
    pub fn history(&self, f: &HistoryFilter) -> Result<Vec<TransitionRow>, StoreError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT id, alarm_id, time_ms, channel, rule, from_level, to_level, value, message, evidence FROM transitions \
                 WHERE (?1 IS NULL OR channel = ?1) AND (?2 IS NULL OR to_level = ?2) AND (?3 IS NULL OR time_ms >= ?3) AND (?4 IS NULL OR time_ms <= ?4) AND (?6 IS NULL OR id < ?6) \
                 ORDER BY id DESC LIMIT ?5",
            )
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map(
                params![
                    f.channel,
                    f.level,
                    f.since_ms,
                    f.until_ms,
                    f.limit.max(1) as i64,
                    f.before_id
                ],
                |r| {
                    let ev: String = r.get(9)?;
                    Ok(TransitionRow {
                        id: r.get(0)?,
                        alarm_id: r.get(1)?,
                        time_ms: r.get(2)?,
                        channel: r.get(3)?,
                        rule: r.get(4)?,
                        from: r.get(5)?,
                        to: r.get(6)?,
                        value: r.get(7)?,
                        message: r.get(8)?,
                        evidence: serde_json::from_str(&ev).unwrap_or(serde_json::Value::Null),
                    })
                },
            )
            .map_err(|e| self.err(e))?
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// The oldest undelivered, live outbox row of `sink` (rows go out in order, one at a
    /// time per sink, so that a channel's notifications never overtake each other).
    ///
    /// # Errors
    /// A database failure.
    pub fn next_outbox(&self, sink: &str) -> Result<Option<OutboxRow>, StoreError> {
        self.conn
            .query_row(
                &format!("SELECT {OUTBOX_COLS} FROM outbox WHERE sink = ?1 AND delivered_ms IS NULL AND dead_ms IS NULL ORDER BY id LIMIT 1"),
                params![sink],
                outbox_row,
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Marks a row delivered.
    ///
    /// # Errors
    /// A database failure.
    pub fn delivered(&self, id: i64, now_ms: i64) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE outbox SET delivered_ms = ?2, attempts = attempts + 1, last_error = NULL WHERE id = ?1",
                params![id, now_ms],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Records a failed attempt and when to try again.
    ///
    /// # Errors
    /// A database failure.
    pub fn failed(&self, id: i64, next_ms: i64, error: &str) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE outbox SET attempts = attempts + 1, next_attempt_ms = ?2, last_error = ?3 WHERE id = ?1",
                params![id, next_ms, error],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Gives a row up: a dead letter.
    ///
    /// # Errors
    /// A database failure.
    pub fn dead(&self, id: i64, now_ms: i64, error: &str) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE outbox SET dead_ms = ?2, last_error = ?3 WHERE id = ?1",
                params![id, now_ms, error],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// One step of retention: deletes at most [`PRUNE_BATCH`] delivered or dead
    /// notifications and at most as many transitions that are older than the retention
    /// or beyond its counts. Pending notifications, their transitions and the transition
    /// each alarm stands at are kept. Returns the rows deleted (less than twice the batch
    /// when nothing more is due).
    ///
    /// # Errors
    /// A database failure.
    pub fn prune(&self, now_ms: i64, r: &Retention) -> Result<usize, StoreError> {
        let cutoff =
            now_ms.saturating_sub(i64::try_from(r.max_age.as_millis()).unwrap_or(i64::MAX));
        let offset = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        let done = "delivered_ms IS NOT NULL OR dead_ms IS NOT NULL";
        let outbox_edge: Option<i64> = self
            .conn
            .query_row(
                &format!("SELECT id FROM outbox WHERE {done} ORDER BY id DESC LIMIT 1 OFFSET ?1"),
                params![offset(r.notifications)],
                |row| row.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        let a = self
            .conn
            .execute(
                &format!(
                    "DELETE FROM outbox WHERE id IN (SELECT id FROM outbox WHERE ({done}) AND (created_ms < ?1 OR id <= ?2) ORDER BY id LIMIT ?3)"
                ),
                params![cutoff, outbox_edge.unwrap_or(i64::MIN), PRUNE_BATCH as i64],
            )
            .map_err(|e| self.err(e))?;
        let edge: Option<i64> = self
            .conn
            .query_row(
                "SELECT id FROM transitions ORDER BY id DESC LIMIT 1 OFFSET ?1",
                params![offset(r.transitions)],
                |row| row.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        // Transitions age from the newest one, not from the wall: those of a replayed
        // recording, dated by the recording, are kept as long as live ones.
        let newest: Option<i64> = self
            .conn
            .query_row("SELECT max(time_ms) FROM transitions", [], |row| row.get(0))
            .map_err(|e| self.err(e))?;
        let transition_cutoff = newest.map_or(cutoff, |n| {
            n.min(now_ms)
                .saturating_sub(i64::try_from(r.max_age.as_millis()).unwrap_or(i64::MAX))
        });
        let b = self
            .conn
            .execute(
                "DELETE FROM transitions WHERE id IN (SELECT t.id FROM transitions t WHERE (t.time_ms < ?1 OR t.id <= ?2) \
                 AND NOT EXISTS (SELECT 1 FROM outbox o WHERE o.transition_id = t.id) \
                 AND NOT EXISTS (SELECT 1 FROM alarms a WHERE a.last_transition = t.id) ORDER BY t.id LIMIT ?3)",
                params![
                    transition_cutoff,
                    edge.unwrap_or(i64::MIN),
                    PRUNE_BATCH as i64
                ],
            )
            .map_err(|e| self.err(e))?;
        Ok(a + b)
    }

    /// Transitions stored.
    ///
    /// # Errors
    /// A database failure.
    pub fn transition_count(&self) -> Result<i64, StoreError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM transitions", [], |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    /// Bytes on disk of the database and its write-ahead log.
    pub fn disk_bytes(&self) -> u64 {
        let len = |p: &str| std::fs::metadata(p).map_or(0, |m| m.len());
        len(&self.path) + len(&format!("{}-wal", self.path))
    }

    /// The random nonce of this database (part of every webhook id).
    pub fn nonce(&self) -> &str {
        &self.nonce
    }

    /// Pauses a sink (its receiver answered HTTP 410 Gone): its rows stay pending, new
    /// ones are queued, and nothing is sent until [`Store::resume_sink`].
    ///
    /// # Errors
    /// A database failure.
    pub fn pause_sink(&self, sink: &str, now_ms: i64, reason: &str) -> Result<(), StoreError> {
        self.conn
            .execute(
                "INSERT INTO sinks (name, disabled_ms, reason) VALUES (?1, ?2, ?3) ON CONFLICT (name) DO UPDATE SET disabled_ms = ?2, reason = ?3",
                params![sink, now_ms, reason],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Resumes a paused sink: its pending rows go out again, oldest first, and their
    /// maximum age counts from now. Returns whether it was paused.
    ///
    /// # Errors
    /// A database failure.
    pub fn resume_sink(&self, sink: &str, now_ms: i64) -> Result<bool, StoreError> {
        let n = self
            .conn
            .execute(
                "UPDATE sinks SET disabled_ms = NULL, reason = NULL, resumed_ms = ?2 WHERE name = ?1 AND disabled_ms IS NOT NULL",
                params![sink, now_ms],
            )
            .map_err(|e| self.err(e))?;
        if n > 0 {
            self.conn
                .execute(
                    "UPDATE outbox SET next_attempt_ms = ?2 WHERE sink = ?1 AND delivered_ms IS NULL AND dead_ms IS NULL",
                    params![sink, now_ms],
                )
                .map_err(|e| self.err(e))?;
        }
        Ok(n > 0)
    }

    /// The stored state of `sink` (a sink never paused has none).
    ///
    /// # Errors
    /// A database failure.
    pub fn sink(&self, sink: &str) -> Result<Option<SinkState>, StoreError> {
        self.conn
            .query_row(
                "SELECT name, disabled_ms, reason, resumed_ms FROM sinks WHERE name = ?1",
                params![sink],
                |r| {
                    Ok(SinkState {
                        name: r.get(0)?,
                        paused_ms: r.get(1)?,
                        reason: r.get(2)?,
                        resumed_ms: r.get(3)?,
                    })
                },
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// True when `sink` is paused.
    ///
    /// # Errors
    /// A database failure.
    pub fn sink_paused(&self, sink: &str) -> Result<bool, StoreError> {
        Ok(self.sink(sink)?.is_some_and(|s| s.paused_ms.is_some()))
    }

    /// Pending rows of `sink`.
    ///
    /// # Errors
    /// A database failure.
    pub fn pending_of(&self, sink: &str) -> Result<i64, StoreError> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM outbox WHERE sink = ?1 AND delivered_ms IS NULL AND dead_ms IS NULL",
                params![sink],
                |r| r.get(0),
            )
            .map_err(|e| self.err(e))
    }

    /// Outbox rows: the pending ones and the dead letters (newest first, at most `limit`
    /// of each), and the delivered count.
    ///
    /// # Errors
    /// A database failure.
    pub fn notifications(
        &self,
        limit: usize,
    ) -> Result<(Vec<OutboxRow>, Vec<OutboxRow>, i64), StoreError> {
        self.notifications_before(limit, None)
    }

    /// As [`Store::notifications`], the pending and dead rows older than `before_id` only
    /// (the cursor of the next page).
    ///
    /// # Errors
    /// A database failure.
    pub fn notifications_before(
        &self,
        limit: usize,
        before_id: Option<i64>,
    ) -> Result<(Vec<OutboxRow>, Vec<OutboxRow>, i64), StoreError> {
        let q = |cond: &str| -> Result<Vec<OutboxRow>, StoreError> {
            let mut st = self
                .conn
                .prepare(&format!(
                    "SELECT {OUTBOX_COLS} FROM outbox WHERE {cond} AND (?2 IS NULL OR id < ?2) ORDER BY id DESC LIMIT ?1"
                ))
                .map_err(|e| self.err(e))?;
            let rows = st
                .query_map(params![limit as i64, before_id], outbox_row)
                .map_err(|e| self.err(e))?
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| self.err(e))?;
            Ok(rows)
        };
        let pending = q("delivered_ms IS NULL AND dead_ms IS NULL")?;
        let dead = q("dead_ms IS NOT NULL")?;
        let delivered = self
            .conn
            .query_row(
                "SELECT COUNT(*) FROM outbox WHERE delivered_ms IS NOT NULL",
                [],
                |r| r.get(0),
            )
            .map_err(|e| self.err(e))?;
        Ok((pending, dead, delivered))
    }

    /// Pending rows and the creation time of the oldest, ms since the epoch.
    ///
    /// # Errors
    /// A database failure.
    pub fn outbox_depth(&self) -> Result<(i64, i64, Option<i64>), StoreError> {
        self.conn
            .query_row(
                "SELECT (SELECT COUNT(*) FROM outbox WHERE delivered_ms IS NULL AND dead_ms IS NULL), \
                 (SELECT COUNT(*) FROM outbox WHERE dead_ms IS NOT NULL), \
                 (SELECT MIN(created_ms) FROM outbox WHERE delivered_ms IS NULL AND dead_ms IS NULL)",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .map_err(|e| self.err(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(channel: &str, from: &str, to: &str, ms: i64) -> NewTransition {
        NewTransition {
            channel: channel.into(),
            rule: "r".into(),
            from: from.into(),
            to: to.into(),
            acked: false,
            value: Some(1.0),
            message: format!("{from} to {to}"),
            evidence: serde_json::json!({"k": ms}),
            time_ms: ms,
            outbox: vec![("hook".into(), serde_json::json!({"n": ms}))],
        }
    }

    #[test]
    fn transitions_states_and_outbox_survive_a_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/alarms.sqlite");
        {
            let mut s = Store::open(&path).unwrap();
            let ids = s
                .commit(&[
                    t("a", "ok", "alert", 10),
                    t("a", "alert", "danger", 20),
                    t("b", "ok", "alert", 30),
                ])
                .unwrap();
            assert_eq!(ids.len(), 3);
            let row = s.next_outbox("hook").unwrap().unwrap();
            assert_eq!(row.message_id, format!("msg_{}_hook_{}", ids[0], s.nonce()));
            assert_eq!(s.nonce().len(), 16);
            s.delivered(row.id, 40).unwrap();
        }
        let mut s = Store::open(&path).unwrap();
        let a = s.alarms().unwrap();
        assert_eq!(
            a.iter()
                .map(|a| (a.channel.as_str(), a.level.as_str()))
                .collect::<Vec<_>>(),
            [("a", "danger"), ("b", "alert")]
        );
        assert_eq!(
            s.history(&HistoryFilter {
                channel: Some("a".into()),
                limit: 10,
                ..Default::default()
            })
            .unwrap()
            .len(),
            2
        );
        assert_eq!(
            s.history(&HistoryFilter {
                level: Some("alert".into()),
                since_ms: Some(15),
                limit: 10,
                ..Default::default()
            })
            .unwrap()
            .len(),
            1
        );
        let (pending, dead, oldest) = s.outbox_depth().unwrap();
        assert_eq!((pending, dead, oldest), (2, 0, Some(20)));
        let acked = s.acknowledge(a[0].id, "ops", 50).unwrap().unwrap();
        assert!(acked.acked);
        assert_eq!(s.acknowledge(999, "ops", 50).unwrap(), None);
        s.pause_sink("hook", 60, "410").unwrap();
        assert!(s.sink_paused("hook").unwrap());
        s.commit(&[t("b", "alert", "ok", 70)]).unwrap();
        let (pending, dead, delivered) = s.notifications(10).unwrap();
        assert_eq!(
            (pending.len(), dead.len(), delivered),
            (3, 0, 1),
            "a paused sink's rows wait"
        );
        assert!(s.resume_sink("hook", 80).unwrap());
        assert!(!s.resume_sink("hook", 90).unwrap(), "resumed once");
        let st = s.sink("hook").unwrap().unwrap();
        assert_eq!((st.paused_ms, st.resumed_ms), (None, Some(80)));
    }

    #[test]
    fn a_replayed_recordings_transitions_age_from_the_newest_not_the_wall() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("r.sqlite")).unwrap();
        // Transitions of a recording made sixteen years before the wall clock.
        let batch: Vec<NewTransition> = (0..20)
            .map(|i| t("a", "ok", "alert", 1_291_196_379_000 + i * 60_000))
            .collect();
        s.commit(&batch).unwrap();
        while let Some(row) = s.next_outbox("hook").unwrap() {
            s.delivered(row.id, 1_291_196_379_000).unwrap();
        }
        let year = Retention {
            max_age: Duration::from_secs(400 * 86_400),
            transitions: 1000,
            notifications: 1000,
        };
        while s.prune(1_797_879_168_000, &year).unwrap() > 0 {}
        assert_eq!(s.transition_count().unwrap(), 20);
        // Within the recording, the age limit still counts back from its newest.
        let ten_minutes = Retention {
            max_age: Duration::from_secs(600),
            ..year
        };
        while s.prune(1_797_879_168_000, &ten_minutes).unwrap() > 0 {}
        assert_eq!(
            s.transition_count().unwrap(),
            11,
            "those of its last ten minutes"
        );
    }

    #[test]
    fn retention_deletes_old_and_surplus_rows_but_never_pending_ones() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("r.sqlite")).unwrap();
        let batch: Vec<NewTransition> = (0..50).map(|i| t("a", "ok", "alert", 1_000 + i)).collect();
        s.commit(&batch).unwrap();
        // Deliver all but the last five.
        for _ in 0..45 {
            let row = s.next_outbox("hook").unwrap().unwrap();
            s.delivered(row.id, 2_000).unwrap();
        }
        let keep = Retention {
            max_age: Duration::from_secs(3600),
            transitions: 10,
            notifications: 10,
        };
        while s.prune(5_000, &keep).unwrap() > 0 {}
        // The five pending stay, the newest ten delivered stay, and the transitions of
        // those fifteen (beyond the count of ten, as notifications still name them).
        assert_eq!(s.outbox_depth().unwrap().0, 5);
        let (_, _, delivered) = s.notifications(100).unwrap();
        assert_eq!(delivered, 10);
        assert_eq!(s.transition_count().unwrap(), 15);
        // An age limit takes every delivered row and every transition not pending.
        let old = Retention {
            max_age: Duration::from_millis(1),
            ..keep
        };
        while s.prune(1_000_000, &old).unwrap() > 0 {}
        assert_eq!(s.notifications(100).unwrap().2, 0);
        assert_eq!(
            s.transition_count().unwrap(),
            5,
            "the pending ones' transitions"
        );
        assert_eq!(s.outbox_depth().unwrap().0, 5);
    }

    #[test]
    fn two_databases_never_share_a_webhook_id() {
        let dir = tempfile::tempdir().unwrap();
        let mut ids = Vec::new();
        for name in ["one.sqlite", "two.sqlite"] {
            let mut s = Store::open(&dir.path().join(name)).unwrap();
            s.commit(&[t("a", "ok", "alert", 10)]).unwrap();
            ids.push(s.next_outbox("hook").unwrap().unwrap().message_id);
        }
        assert_ne!(ids[0], ids[1]);
        let s = Store::open(&dir.path().join("one.sqlite")).unwrap();
        assert_eq!(s.next_outbox("hook").unwrap().unwrap().message_id, ids[0]);
    }

    #[test]
    fn a_version_one_database_is_migrated_and_its_ids_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v1.sqlite");
        let c = Connection::open(&path).unwrap();
        c.execute_batch(MIGRATIONS[0]).unwrap();
        c.execute_batch(
            "INSERT INTO alarms (id, channel, rule, level, since_ms) VALUES (1, 'a', 'r', 'alert', 1);
             INSERT INTO transitions (id, alarm_id, time_ms, channel, rule, from_level, to_level, message, evidence) VALUES (1, 1, 1, 'a', 'r', 'ok', 'alert', 'm', '{}');
             INSERT INTO outbox (transition_id, sink, message_id, channel, payload, created_ms, next_attempt_ms, dead_ms, last_error) VALUES (1, 'hook', 'msg_1_hook', 'a', '{}', 1, 1, 2, 'sink disabled (HTTP 410 Gone)');
             INSERT INTO sinks (name, disabled_ms, reason) VALUES ('hook', 2, 'gone');",
        )
        .unwrap();
        c.pragma_update(None, "user_version", 1).unwrap();
        drop(c);
        let s = Store::open(&path).unwrap();
        let row = s.next_outbox("hook").unwrap().unwrap();
        assert_eq!(row.message_id, "msg_1_hook", "a queued id is kept");
        assert!(s.sink_paused("hook").unwrap(), "still paused, rows back");
    }

    #[test]
    fn a_newer_schema_is_refused_with_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.sqlite");
        let c = Connection::open(&path).unwrap();
        c.pragma_update(None, "user_version", 99).unwrap();
        drop(c);
        let e = Store::open(&path).unwrap_err();
        assert!(e.to_string().contains("schema version 99"), "{e}");
    }
}
