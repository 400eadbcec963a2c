//! The notifier: delivers the outbox to webhook sinks and Alertmanager, on the async
//! runtime.
//!
//! Webhooks follow Standard Webhooks: headers `webhook-id` (the outbox row's idempotency
//! id, the same on every retry), `webhook-timestamp` (Unix seconds of the attempt) and
//! `webhook-signature` (`v1,` + base64 of HMAC-SHA256 over `id.timestamp.body`, keyed by
//! the secret — a `whsec_` secret is base64 after its prefix, any other is taken as
//! bytes). A sink's rows go out one at a time, oldest first, so a channel's notifications
//! arrive in order. A failure (no answer, 5xx, 408, 425, 429) is retried with exponential
//! backoff and jitter, at most [`BACKOFF_CAP`] apart so that a receiver that comes back is
//! served within seconds, until the row's maximum age, then kept as a dead letter. A
//! refusal (any other 4xx) is tried `max_refusals` times and then kept as a dead letter,
//! so that one message the receiver will never take does not hold back the others. HTTP
//! 410 Gone pauses the sink: its rows wait, new ones queue, and nothing is sent until the
//! sink is resumed (`POST /api/v1/notifications/{sink}/resume` or `rotorwatch
//! notifications resume`).
//!
//! Alertmanager receives `POST /api/v2/alerts` for every transition (firing with a lease
//! in `endsAt`, or resolved), and every active alarm again each `resend` interval, as
//! Alertmanager expects of a client. A paused webhook sink is an alert of its own there
//! (`RotorwatchNotificationSinkPaused`, sent as soon as the pause or the resume is seen),
//! so that the alarms it no longer carries are missed by somebody who hears of it.

use super::rules::Level;
use super::store::{OutboxRow, Store};
use base64::Engine as _;
use hmac::{Hmac, Mac};
use serde_json::{Value, json};
use sha2::Sha256;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;
use tracing::{info, warn};

/// A webhook sink.
#[derive(Debug, Clone)]
pub struct WebhookSink {
    /// Name (outbox sink and metric label).
    pub name: String,
    /// URL.
    pub url: String,
    /// HMAC key.
    pub key: Vec<u8>,
    /// Per-attempt timeout.
    pub timeout: Duration,
    /// Oldest a row may get before it is a dead letter.
    pub max_age: Duration,
    /// Attempts a refused row (4xx other than 408, 410, 425, 429) gets.
    pub max_refusals: u32,
}

/// The Alertmanager sink.
#[derive(Debug, Clone)]
pub struct AlertmanagerSink {
    /// Base URL, e.g. `http://127.0.0.1:9093`.
    pub url: String,
    /// Re-send interval of active alarms.
    pub resend: Duration,
    /// Per-attempt timeout.
    pub timeout: Duration,
    /// Oldest a row may get before it is a dead letter.
    pub max_age: Duration,
    /// Attempts a refused row gets.
    pub max_refusals: u32,
}

/// The outbox sink name of Alertmanager.
pub const ALERTMANAGER: &str = "alertmanager";

/// The key of a Standard Webhooks secret.
pub fn secret_key(secret: &str) -> Vec<u8> {
    match secret.strip_prefix("whsec_") {
        Some(b64) => base64::engine::general_purpose::STANDARD
            .decode(b64)
            .unwrap_or_else(|_| secret.as_bytes().to_vec()),
        None => secret.as_bytes().to_vec(),
    }
}

/// The `webhook-signature` value of a delivery.
pub fn sign(key: &[u8], id: &str, timestamp: i64, body: &str) -> String {
    let mut mac = Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes a key of any length");
    mac.update(format!("{id}.{timestamp}.{body}").as_bytes());
    format!(
        "v1,{}",
        base64::engine::general_purpose::STANDARD.encode(mac.finalize().into_bytes())
    )
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// RFC 3339 UTC of a Unix time in ms, e.g. `2026-12-12T10:00:00.000Z`.
pub fn rfc3339(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60,
        ms.rem_euclid(1000)
    )
}

/// Parses an RFC 3339 time (`2026-12-12T10:00:00Z`, `...T10:00:00.250+01:00`) to Unix
/// ms; `None` for anything else, a date that does not exist (31 February) or a year
/// beyond 9999.
pub fn parse_rfc3339(s: &str) -> Option<i64> {
    // RFC 3339 requires the `T` (or a space) and an offset; jiff's parser also takes
    // a few looser forms, which are refused here.
    let b = s.as_bytes();
    let zulu = matches!(b.last(), Some(b'Z' | b'z'));
    let offset = b.len() > 6 && matches!(b[b.len() - 6], b'+' | b'-') && b[b.len() - 3] == b':';
    if !(s.contains(['T', 't']) && (zulu || offset)) {
        return None;
    }
    let t: jiff::Timestamp = s.parse().ok()?;
    Some(t.as_millisecond())
}

/// The longest pause between two attempts of a row, before jitter: a receiver back after
/// an outage gets its first notification within about this long, and a receiver that is
/// down sees one attempt per sink this often.
pub const BACKOFF_CAP: Duration = Duration::from_secs(5);

/// Backoff before attempt `attempts + 1`: 0.5 s doubling to at most [`BACKOFF_CAP`], with
/// ±25 % jitter drawn from `seed`.
pub fn backoff(attempts: i64, seed: u64) -> Duration {
    let base = 500.0 * 2f64.powi(attempts.clamp(0, 20) as i32);
    let base = base.min(BACKOFF_CAP.as_millis() as f64);
    let u = crate::rng::Rng::new(seed).uniform();
    Duration::from_millis((base * (0.75 + 0.5 * u)) as u64)
}

/// Milliseconds of a duration, saturated to what a timestamp can hold.
pub fn millis(d: Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

/// `s` with the path, query and user information of every http(s) URL in it replaced by
/// `…`: webhook URLs often carry a token, and errors are shown to anyone who can read
/// the API.
pub fn redact_urls(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    loop {
        let at = [rest.find("http://"), rest.find("https://")]
            .into_iter()
            .flatten()
            .min();
        let Some(at) = at else {
            out.push_str(rest);
            return out;
        };
        out.push_str(&rest[..at]);
        let url = &rest[at..];
        let end = url
            .find(|c: char| c.is_whitespace() || matches!(c, ')' | '"' | '\'' | '>' | ','))
            .unwrap_or(url.len());
        let (scheme, after) = url[..end].split_once("://").unwrap_or(("http", ""));
        let authority = after.split(['/', '?', '#']).next().unwrap_or("");
        let host = authority.rsplit('@').next().unwrap_or("");
        let tail = after.len() > authority.len() || authority.contains('@');
        out.push_str(scheme);
        out.push_str("://");
        out.push_str(host);
        if tail {
            out.push_str("/…");
        }
        rest = &url[end..];
    }
}

/// A delivery failure as shown in the API and the logs: the error and its causes,
/// without the URL.
fn describe(e: reqwest::Error) -> String {
    let e = e.without_url();
    let mut text = e.to_string();
    let mut cause = std::error::Error::source(&e);
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    redact_urls(&text)
}

/// What became of one attempt.
#[derive(Debug)]
enum Outcome {
    /// 2xx.
    Delivered,
    /// 410 Gone: the receiver asks not to be sent anything more.
    Gone,
    /// A 4xx that another attempt of the same message would get too.
    Refused(String),
    /// No answer, a 5xx, or a 4xx that says "later" (408, 425, 429).
    Failed(String),
}

fn outcome(res: Result<reqwest::Response, reqwest::Error>) -> Outcome {
    match res {
        Ok(r) => {
            let status = r.status();
            match status.as_u16() {
                200..=299 => Outcome::Delivered,
                410 => Outcome::Gone,
                408 | 425 | 429 => Outcome::Failed(format!("HTTP {status}")),
                400..=499 => Outcome::Refused(format!("HTTP {status}")),
                _ => Outcome::Failed(format!("HTTP {status}")),
            }
        }
        Err(e) => Outcome::Failed(describe(e)),
    }
}

/// Labels of a channel for Alertmanager.
#[derive(Debug, Clone, Default)]
pub struct ChannelLabels {
    /// Machine.
    pub machine: String,
    /// Bearing.
    pub bearing: String,
}

/// Counts of delivery outcomes, by (sink, outcome).
pub type DeliveryCounter = Arc<dyn Fn(&str, &str) + Send + Sync>;

/// The notifier task's state.
pub struct Notifier {
    store: std::sync::Mutex<Store>,
    client: reqwest::Client,
    webhooks: Vec<WebhookSink>,
    alertmanager: Option<AlertmanagerSink>,
    labels: HashMap<String, ChannelLabels>,
    count: DeliveryCounter,
    last_resend_ms: i64,
    rule_kinds: HashMap<String, &'static str>,
    /// The webhook sinks whose pause Alertmanager was last told of, with when they paused.
    paused_told: HashMap<String, i64>,
}

impl std::fmt::Debug for Notifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Notifier")
            .field("webhooks", &self.webhooks.len())
            .field("alertmanager", &self.alertmanager.is_some())
            .finish_non_exhaustive()
    }
}

/// The rule of an alarm, as its alert names it: the configured name and its kind
/// ([`crate::alarms::rules::RuleKind::name`]).
#[derive(Debug, Clone, Copy)]
pub struct AlertRule<'a> {
    /// The rule's name.
    pub name: &'a str,
    /// Its kind: `verdict`, `iso20816`, `limit`, `baseline` or `sensor`.
    pub kind: &'a str,
}

/// An Alertmanager alert of one alarm. `severity` is the level in the vocabulary of the
/// Prometheus rules ([`Level::severity`]), `level` the daemon's own level, `kind` the
/// rule's kind (Alertmanager's inhibit rule keys the defect alert of Prometheus on it).
pub fn am_alert(
    channel: &str,
    rule: AlertRule<'_>,
    level: &str,
    labels: &ChannelLabels,
    message: &str,
    starts_ms: i64,
    ends_ms: i64,
) -> Value {
    let severity = Level::parse(level).map_or("warning", Level::severity);
    json!({
        "labels": {
            "alertname": "RotorwatchAlarm",
            "channel": channel,
            "machine": labels.machine,
            "bearing": labels.bearing,
            "rule": rule.name,
            "kind": rule.kind,
            "level": level,
            "severity": severity,
        },
        "annotations": {
            "summary": message,
        },
        "startsAt": rfc3339(starts_ms),
        "endsAt": rfc3339(ends_ms),
    })
}

/// The Alertmanager alert of a paused webhook sink: firing until `ends_ms` (a lease, or
/// now when it was resumed).
pub fn sink_paused_alert(sink: &str, pending: i64, paused_ms: i64, ends_ms: i64) -> Value {
    json!({
        "labels": {
            "alertname": "RotorwatchNotificationSinkPaused",
            "sink": sink,
            "severity": "critical",
        },
        "annotations": {
            "summary": format!("notification sink {sink} is paused: its receiver answered 410 Gone"),
            "description": format!(
                "{pending} notification(s) wait for {sink}; resume with POST /api/v1/notifications/{sink}/resume or rotorwatch notifications resume {sink}"
            ),
        },
        "startsAt": rfc3339(paused_ms),
        "endsAt": rfc3339(ends_ms),
    })
}

impl Notifier {
    /// A notifier over its own connection to the database.
    pub fn new(
        store: Store,
        webhooks: Vec<WebhookSink>,
        alertmanager: Option<AlertmanagerSink>,
        labels: HashMap<String, ChannelLabels>,
        count: DeliveryCounter,
    ) -> Notifier {
        Notifier {
            store: std::sync::Mutex::new(store),
            client: reqwest::Client::new(),
            webhooks,
            alertmanager,
            labels,
            count,
            last_resend_ms: 0,
            rule_kinds: HashMap::new(),
            paused_told: HashMap::new(),
        }
    }

    /// The kind of each rule by name, for the `kind` label of re-sent alerts.
    pub fn with_rule_kinds(mut self, kinds: HashMap<String, &'static str>) -> Notifier {
        self.rule_kinds = kinds;
        self
    }

    /// Runs until `stop` resolves: delivers what is due whenever `wake` is notified and
    /// at least every 250 ms.
    pub async fn run(
        mut self,
        wake: Arc<tokio::sync::Notify>,
        mut stop: tokio::sync::watch::Receiver<bool>,
    ) {
        let names: Vec<String> = self
            .webhooks
            .iter()
            .map(|w| w.name.clone())
            .chain(self.alertmanager.as_ref().map(|_| ALERTMANAGER.to_string()))
            .collect();
        for name in names {
            if let Ok(Some(st)) = self.db().sink(&name)
                && st.paused_ms.is_some()
            {
                let pending = self.db().pending_of(&name).unwrap_or(0);
                warn!(sink = %name, pending, reason = st.reason.as_deref().unwrap_or(""), "sink paused: nothing is sent to it until it is resumed (POST /api/v1/notifications/{name}/resume or rotorwatch notifications resume {name})");
            }
        }
        loop {
            self.round().await;
            tokio::select! {
                _ = wake.notified() => {}
                _ = tokio::time::sleep(Duration::from_millis(250)) => {}
                _ = stop.changed() => return,
            }
            if *stop.borrow() {
                return;
            }
        }
    }

    fn db(&self) -> std::sync::MutexGuard<'_, Store> {
        self.store.lock().unwrap_or_else(|p| p.into_inner())
    }

    async fn round(&mut self) {
        for i in 0..self.webhooks.len() {
            let sink = self.webhooks[i].clone();
            while self.deliver_webhook(&sink).await {}
        }
        if let Some(am) = self.alertmanager.clone() {
            while self.deliver_am(&am).await {}
            let now = now_ms();
            let paused = self.paused_webhooks();
            if paused != self.paused_told
                || now.saturating_sub(self.last_resend_ms) >= millis(am.resend)
            {
                self.resend_active(&am, now).await;
                self.last_resend_ms = now;
            }
        }
    }

    /// Takes the row to try now, marking those too old dead on the way; `None` when the
    /// sink is paused or has nothing due.
    fn due(&self, sink: &str, max_age: Duration) -> Option<OutboxRow> {
        let state = match self.db().sink(sink) {
            Ok(s) => s,
            Err(e) => {
                warn!("outbox: {e}");
                return None;
            }
        };
        if state.as_ref().is_some_and(|s| s.paused_ms.is_some()) {
            return None;
        }
        let resumed = state.and_then(|s| s.resumed_ms).unwrap_or(i64::MIN);
        loop {
            let row = match self.db().next_outbox(sink) {
                Ok(Some(r)) => r,
                Ok(None) => return None,
                Err(e) => {
                    warn!("outbox: {e}");
                    return None;
                }
            };
            let now = now_ms();
            let age = now.saturating_sub(row.created_ms.max(resumed));
            if age <= millis(max_age) {
                return (row.next_attempt_ms <= now).then_some(row);
            }
            let why = format!(
                "gave up after {} attempts over {} s: {}",
                row.attempts,
                max_age.as_secs(),
                row.last_error.as_deref().unwrap_or("no attempt succeeded")
            );
            self.bury(sink, &row, &why, "dead_letter");
        }
    }

    /// Makes `row` a dead letter.
    fn bury(&self, sink: &str, row: &OutboxRow, why: &str, outcome: &str) {
        warn!(sink, message_id = %row.message_id, "dead letter: {why}");
        if let Err(e) = self.db().dead(row.id, now_ms(), why) {
            warn!("outbox: {e}");
        }
        (self.count)(sink, outcome);
    }

    fn retry_later(&self, sink: &str, row: &OutboxRow, error: &str) {
        let wait = backoff(row.attempts, row.id as u64 ^ now_ms() as u64);
        let next = now_ms().saturating_add(millis(wait));
        if let Err(e) = self.db().failed(row.id, next, error) {
            warn!("outbox: {e}");
        }
        (self.count)(sink, "retry");
        warn!(sink, message_id = %row.message_id, attempts = row.attempts + 1, retry_in_ms = wait.as_millis() as u64, "delivery failed: {error}");
    }

    /// Books the outcome of an attempt of `row`; true when the sink's next row may go
    /// at once.
    fn settle(&self, sink: &str, max_refusals: u32, row: &OutboxRow, outcome: Outcome) -> bool {
        match outcome {
            Outcome::Delivered => {
                if let Err(e) = self.db().delivered(row.id, now_ms()) {
                    warn!("outbox: {e}");
                }
                (self.count)(sink, "delivered");
                true
            }
            Outcome::Gone => {
                warn!(
                    sink,
                    "the receiver answered 410 Gone: sink paused, its notifications kept pending until it is resumed (POST /api/v1/notifications/{sink}/resume or rotorwatch notifications resume {sink})"
                );
                let db = self.db();
                if let Err(e) = db.failed(row.id, row.next_attempt_ms, "HTTP 410 Gone") {
                    warn!("outbox: {e}");
                }
                if let Err(e) = db.pause_sink(sink, now_ms(), "the receiver answered HTTP 410 Gone")
                {
                    warn!("outbox: {e}");
                }
                (self.count)(sink, "gone");
                false
            }
            Outcome::Refused(e) if row.attempts + 1 >= i64::from(max_refusals) => {
                let why = format!(
                    "refused by the receiver ({e}) on {} attempt(s)",
                    row.attempts + 1
                );
                if let Err(e) = self.db().failed(row.id, row.next_attempt_ms, &why) {
                    warn!("outbox: {e}");
                }
                self.bury(sink, row, &why, "refused");
                true
            }
            Outcome::Refused(e) | Outcome::Failed(e) => {
                self.retry_later(sink, row, &e);
                false
            }
        }
    }

    /// Tries the sink's next row; true when the next may go at once.
    async fn deliver_webhook(&mut self, sink: &WebhookSink) -> bool {
        let Some(row) = self.due(&sink.name, sink.max_age) else {
            return false;
        };
        let ts = now_ms() / 1000;
        let sig = sign(&sink.key, &row.message_id, ts, &row.payload);
        let res = self
            .client
            .post(&sink.url)
            .timeout(sink.timeout)
            .header("content-type", "application/json")
            .header("webhook-id", &row.message_id)
            .header("webhook-timestamp", ts.to_string())
            .header("webhook-signature", sig)
            .body(row.payload.clone())
            .send()
            .await;
        self.settle(&sink.name, sink.max_refusals, &row, outcome(res))
    }

    async fn post_am(&self, am: &AlertmanagerSink, body: &str) -> Outcome {
        let url = format!("{}/api/v2/alerts", am.url.trim_end_matches('/'));
        outcome(
            self.client
                .post(&url)
                .timeout(am.timeout)
                .header("content-type", "application/json")
                .body(body.to_string())
                .send()
                .await,
        )
    }

    async fn deliver_am(&mut self, am: &AlertmanagerSink) -> bool {
        let Some(row) = self.due(ALERTMANAGER, am.max_age) else {
            return false;
        };
        let res = self.post_am(am, &row.payload).await;
        self.settle(ALERTMANAGER, am.max_refusals, &row, res)
    }

    /// The paused webhook sinks, with when each paused (ms since the epoch).
    fn paused_webhooks(&self) -> HashMap<String, i64> {
        let db = self.db();
        self.webhooks
            .iter()
            .filter_map(|w| match db.sink(&w.name) {
                Ok(Some(st)) => st.paused_ms.map(|ms| (w.name.clone(), ms)),
                Ok(None) => None,
                Err(e) => {
                    warn!("outbox: {e}");
                    None
                }
            })
            .collect()
    }

    async fn resend_active(&mut self, am: &AlertmanagerSink, now: i64) {
        let alarms = match self.db().alarms() {
            Ok(a) => a,
            Err(e) => {
                warn!("outbox: {e}");
                return;
            }
        };
        let lease = millis(am.resend).saturating_mul(4);
        let paused = self.paused_webhooks();
        let mut sink_alerts: Vec<Value> = Vec::new();
        for (sink, since) in &paused {
            let pending = self.db().pending_of(sink).unwrap_or(0);
            sink_alerts.push(sink_paused_alert(
                sink,
                pending,
                *since,
                now.saturating_add(lease),
            ));
        }
        // A sink resumed since the last send: resolved now.
        for (sink, since) in &self.paused_told {
            if !paused.contains_key(sink) {
                sink_alerts.push(sink_paused_alert(sink, 0, *since, now));
            }
        }
        let alerts: Vec<Value> = alarms
            .iter()
            .filter(|a| a.level != "ok")
            .map(|a| {
                let l = self.labels.get(&a.channel).cloned().unwrap_or_default();
                let kind = self.rule_kinds.get(&a.rule).copied().unwrap_or("unknown");
                am_alert(
                    &a.channel,
                    AlertRule {
                        name: &a.rule,
                        kind,
                    },
                    &a.level,
                    &l,
                    &format!("{} is {} on {}", a.rule, a.level, a.channel),
                    a.since_ms,
                    now.saturating_add(lease),
                )
            })
            .chain(sink_alerts)
            .collect();
        // Told or not, the next change or re-send says it again, and a lease that is not
        // renewed ends by itself: no retry storm against an Alertmanager that is down.
        self.paused_told = paused;
        if alerts.is_empty() {
            return;
        }
        match self.post_am(am, &Value::Array(alerts).to_string()).await {
            Outcome::Delivered => (self.count)(ALERTMANAGER, "resent"),
            other => {
                (self.count)(ALERTMANAGER, "resend_failed");
                info!("alertmanager re-send failed (the next one retries): {other:?}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signature_is_the_standard_webhooks_one() {
        // The example of the Standard Webhooks specification (github.com/standard-webhooks).
        let key = secret_key("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw");
        let sig = sign(
            &key,
            "msg_p5jXN8AQM9LWM0D4loKWxJek",
            1_614_265_330,
            r#"{"test": 2432232314}"#,
        );
        assert_eq!(sig, "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE=");
    }

    #[test]
    fn times_round_trip_through_rfc3339() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_123), "2000-02-29T00:00:00.123Z");
        for ms in [0, 951_782_400_123, 1_797_068_247_042, 4_102_444_800_000] {
            assert_eq!(parse_rfc3339(&rfc3339(ms)), Some(ms));
        }
        assert_eq!(
            parse_rfc3339("2026-12-12T10:00:00Z"),
            Some(1_797_069_600_000)
        );
        assert_eq!(parse_rfc3339("2026-13-12T10:00:00Z"), None);
        assert_eq!(parse_rfc3339("yesterday"), None);
    }

    #[test]
    fn urls_lose_their_path_query_and_user_information() {
        assert_eq!(
            redact_urls(
                "error sending request for url (https://user:pw@hooks.example:8443/T0/B1/xyzSECRET?token=abc): refused"
            ),
            "error sending request for url (https://hooks.example:8443/…): refused"
        );
        assert_eq!(
            redact_urls("http://h:1 and http://h:2/"),
            "http://h:1 and http://h:2/…"
        );
        assert_eq!(redact_urls("no url here"), "no url here");
    }

    #[test]
    fn backoff_doubles_within_its_jitter_and_is_capped() {
        for a in 0..12 {
            let d = backoff(a, a as u64 * 31).as_millis() as f64;
            let base = (500.0 * 2f64.powi(a as i32)).min(5_000.0);
            assert!(
                d >= 0.75 * base - 1.0 && d <= 1.25 * base + 1.0,
                "attempt {a}: {d}"
            );
        }
    }
}
