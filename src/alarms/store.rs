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
pub const SCHEMA_VERSION: i64 = 1;

const MIGRATIONS: [&str; 1] = [r#"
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
"#];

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
        tx.commit().map_err(sql)?;
        Ok(Store { conn, path: p })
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
                let disabled: bool = tx
                    .query_row(
                        "SELECT disabled_ms IS NOT NULL FROM sinks WHERE name = ?1",
                        params![sink],
                        |r| r.get(0),
                    )
                    .optional()
                    .map_err(sql)?
                    .unwrap_or(false);
                tx.execute(
                    "INSERT INTO outbox (transition_id, sink, message_id, channel, payload, created_ms, next_attempt_ms, dead_ms, last_error) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?6, ?7, ?8)",
                    params![
                        id,
                        sink,
                        format!("msg_{id}_{sink}"),
                        t.channel,
                        payload.to_string(),
                        t.time_ms,
                        disabled.then_some(t.time_ms),
                        disabled.then_some("sink disabled (HTTP 410 Gone)"),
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

    /// Disables a sink (HTTP 410): its pending rows become dead letters, and new ones
    /// are born dead.
    ///
    /// # Errors
    /// A database failure.
    pub fn disable_sink(
        &mut self,
        sink: &str,
        now_ms: i64,
        reason: &str,
    ) -> Result<(), StoreError> {
        let path = self.path.clone();
        let sql = |source| StoreError::Sqlite {
            path: path.clone(),
            source,
        };
        let tx = self.conn.transaction().map_err(sql)?;
        tx.execute(
            "INSERT INTO sinks (name, disabled_ms, reason) VALUES (?1, ?2, ?3) ON CONFLICT (name) DO UPDATE SET disabled_ms = ?2, reason = ?3",
            params![sink, now_ms, reason],
        )
        .map_err(sql)?;
        tx.execute(
            "UPDATE outbox SET dead_ms = ?2, last_error = ?3 WHERE sink = ?1 AND delivered_ms IS NULL AND dead_ms IS NULL",
            params![sink, now_ms, reason],
        )
        .map_err(sql)?;
        tx.commit().map_err(sql)?;
        Ok(())
    }

    /// True when `sink` was disabled.
    ///
    /// # Errors
    /// A database failure.
    pub fn sink_disabled(&self, sink: &str) -> Result<bool, StoreError> {
        Ok(self
            .conn
            .query_row(
                "SELECT disabled_ms IS NOT NULL FROM sinks WHERE name = ?1",
                params![sink],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?
            .unwrap_or(false))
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
            assert_eq!(row.message_id, format!("msg_{}_hook", ids[0]));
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
        s.disable_sink("hook", 60, "410").unwrap();
        assert_eq!(s.outbox_depth().unwrap().0, 0);
        s.commit(&[t("b", "alert", "ok", 70)]).unwrap();
        let (_, dead, delivered) = s.notifications(10).unwrap();
        assert_eq!(
            (dead.len(), delivered),
            (3, 1),
            "a disabled sink's rows are born dead"
        );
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
