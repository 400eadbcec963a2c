//! The notifier: delivers the outbox to webhook sinks and Alertmanager, on the async
//! runtime.
//!
//! Webhooks follow Standard Webhooks: headers `webhook-id` (the outbox row's idempotency
//! id, the same on every retry), `webhook-timestamp` (Unix seconds of the attempt) and
//! `webhook-signature` (`v1,` + base64 of HMAC-SHA256 over `id.timestamp.body`, keyed by
//! the secret — a `whsec_` secret is base64 after its prefix, any other is taken as
//! bytes). A sink's rows go out one at a time, oldest first, so a channel's notifications
//! arrive in order; a failure is retried with exponential backoff and jitter until the
//! row's maximum age, then kept as a dead letter; HTTP 410 disables the sink.
//!
//! Alertmanager receives `POST /api/v2/alerts` for every transition (firing with a lease
//! in `endsAt`, or resolved), and every active alarm again each `resend` interval, as
//! Alertmanager expects of a client.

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

/// Backoff before attempt `attempts + 1`: 0.5 s doubling to at most 5 min, with ±25 %
/// jitter drawn from `seed`.
pub fn backoff(attempts: i64, seed: u64) -> Duration {
    let base = 500.0 * 2f64.powi(attempts.clamp(0, 20) as i32);
    let base = base.min(300_000.0);
    let mut x = seed ^ 0x9E37_79B9_7F4A_7C15;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    let u = (x >> 11) as f64 / (1u64 << 53) as f64;
    Duration::from_millis((base * (0.75 + 0.5 * u)) as u64)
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
}

impl std::fmt::Debug for Notifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Notifier")
            .field("webhooks", &self.webhooks.len())
            .field("alertmanager", &self.alertmanager.is_some())
            .finish_non_exhaustive()
    }
}

/// An Alertmanager alert of one alarm.
pub fn am_alert(
    channel: &str,
    rule: &str,
    level: &str,
    labels: &ChannelLabels,
    message: &str,
    starts_ms: i64,
    ends_ms: i64,
) -> Value {
    json!({
        "labels": {
            "alertname": "RotorwatchAlarm",
            "channel": channel,
            "machine": labels.machine,
            "bearing": labels.bearing,
            "rule": rule,
            "severity": level,
        },
        "annotations": {
            "summary": message,
        },
        "startsAt": rfc3339(starts_ms),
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
        }
    }

    /// Runs until `stop` resolves: delivers what is due whenever `wake` is notified and
    /// at least every 250 ms.
    pub async fn run(
        mut self,
        wake: Arc<tokio::sync::Notify>,
        mut stop: tokio::sync::watch::Receiver<bool>,
    ) {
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
            if now - self.last_resend_ms >= am.resend.as_millis() as i64 {
                self.resend_active(&am, now).await;
                self.last_resend_ms = now;
            }
        }
    }

    /// Takes the row to try now, or marks it dead when too old; `None` when the sink has
    /// nothing due.
    fn due(&self, sink: &str, max_age: Duration) -> Option<OutboxRow> {
        let row = match self.db().next_outbox(sink) {
            Ok(Some(r)) => r,
            Ok(None) => return None,
            Err(e) => {
                warn!("outbox: {e}");
                return None;
            }
        };
        let now = now_ms();
        if now - row.created_ms > max_age.as_millis() as i64 {
            let why = format!(
                "gave up after {} attempts over {} s: {}",
                row.attempts,
                max_age.as_secs(),
                row.last_error.as_deref().unwrap_or("no attempt succeeded")
            );
            warn!(sink, message_id = %row.message_id, "dead letter: {why}");
            if let Err(e) = self.db().dead(row.id, now, &why) {
                warn!("outbox: {e}");
            }
            (self.count)(sink, "dead_letter");
            // The next row may be due.
            return self.due(sink, max_age);
        }
        (row.next_attempt_ms <= now).then_some(row)
    }

    fn retry_later(&self, sink: &str, row: &OutboxRow, error: &str) {
        let wait = backoff(row.attempts, row.id as u64 ^ now_ms() as u64);
        let next = now_ms() + wait.as_millis() as i64;
        if let Err(e) = self.db().failed(row.id, next, error) {
            warn!("outbox: {e}");
        }
        (self.count)(sink, "retry");
        warn!(sink, message_id = %row.message_id, attempts = row.attempts + 1, retry_in_ms = wait.as_millis() as u64, "delivery failed: {error}");
    }

    /// Tries the sink's next row; true when it was delivered (so the next may go).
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
        match res {
            Ok(r) if r.status().is_success() => {
                if let Err(e) = self.db().delivered(row.id, now_ms()) {
                    warn!("outbox: {e}");
                }
                (self.count)(&sink.name, "delivered");
                true
            }
            Ok(r) if r.status().as_u16() == 410 => {
                warn!(sink = %sink.name, "the receiver answered 410 Gone: sink disabled, its pending notifications kept as dead letters");
                if let Err(e) =
                    self.db()
                        .disable_sink(&sink.name, now_ms(), "sink disabled (HTTP 410 Gone)")
                {
                    warn!("outbox: {e}");
                }
                (self.count)(&sink.name, "gone");
                false
            }
            Ok(r) => {
                self.retry_later(&sink.name, &row, &format!("HTTP {}", r.status()));
                false
            }
            Err(e) => {
                self.retry_later(&sink.name, &row, &format!("{e}"));
                false
            }
        }
    }

    async fn post_am(&self, am: &AlertmanagerSink, body: &str) -> Result<(), String> {
        let url = format!("{}/api/v2/alerts", am.url.trim_end_matches('/'));
        match self
            .client
            .post(&url)
            .timeout(am.timeout)
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .await
        {
            Ok(r) if r.status().is_success() => Ok(()),
            Ok(r) => Err(format!("HTTP {}", r.status())),
            Err(e) => Err(e.to_string()),
        }
    }

    async fn deliver_am(&mut self, am: &AlertmanagerSink) -> bool {
        let Some(row) = self.due(ALERTMANAGER, am.max_age) else {
            return false;
        };
        match self.post_am(am, &row.payload).await {
            Ok(()) => {
                if let Err(e) = self.db().delivered(row.id, now_ms()) {
                    warn!("outbox: {e}");
                }
                (self.count)(ALERTMANAGER, "delivered");
                true
            }
            Err(e) => {
                self.retry_later(ALERTMANAGER, &row, &e);
                false
            }
        }
    }

    async fn resend_active(&mut self, am: &AlertmanagerSink, now: i64) {
        let alarms = match self.db().alarms() {
            Ok(a) => a,
            Err(e) => {
                warn!("outbox: {e}");
                return;
            }
        };
        let lease = 4 * am.resend.as_millis() as i64;
        let alerts: Vec<Value> = alarms
            .iter()
            .filter(|a| a.level != "ok")
            .map(|a| {
                let l = self.labels.get(&a.channel).cloned().unwrap_or_default();
                am_alert(
                    &a.channel,
                    &a.rule,
                    &a.level,
                    &l,
                    &format!("{} is {} on {}", a.rule, a.level, a.channel),
                    a.since_ms,
                    now + lease,
                )
            })
            .collect();
        if alerts.is_empty() {
            return;
        }
        match self.post_am(am, &Value::Array(alerts).to_string()).await {
            Ok(()) => (self.count)(ALERTMANAGER, "resent"),
            Err(e) => {
                (self.count)(ALERTMANAGER, "resend_failed");
                info!("alertmanager re-send failed (the next one retries): {e}");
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
    fn backoff_doubles_within_its_jitter_and_is_capped() {
        for a in 0..12 {
            let d = backoff(a, a as u64 * 31).as_millis() as f64;
            let base = (500.0 * 2f64.powi(a as i32)).min(300_000.0);
            assert!(
                d >= 0.75 * base - 1.0 && d <= 1.25 * base + 1.0,
                "attempt {a}: {d}"
            );
        }
    }
}
