//! The history's size: bytes of one channel's trend rows, downsampled buckets and
//! snapshots with the default `[history]` settings, written through the history's own
//! writer into a real SQLite file, and the projection for 1000 channels over 90 days
//! (budget 10 GB).
//!
//! A channel reports once a hop: 16384 samples at 25.6 kHz, 1.5625 reports a second,
//! 135,000 a day. Steady state over 90 days with the defaults: the last 2 hours at full
//! resolution, one-minute buckets to 2 days, half-hour buckets beyond; a snapshot every
//! 10 minutes for the last day and one a day beyond (none at alarm transitions: a
//! healthy machine).
//!
//! `cargo bench --bench history` prints the figures.

use rotorwatch::history::{
    History, HistoryOptions, N_INDICATORS, Snapshot, SnapshotReason, Spectrum, TrendRow,
};
use std::time::Duration;

fn row(t: i64, k: u64) -> TrendRow {
    let mut values = [0f32; N_INDICATORS];
    for (i, v) in values.iter_mut().enumerate() {
        // Indicators wander like measured ones: a level and noise in the low bits.
        let noise = ((k.wrapping_mul(2_654_435_761) >> (i % 13)) % 1000) as f32 / 1000.0;
        *v = (i as f32 + 1.0) * (1.0 + 0.05 * noise);
    }
    TrendRow {
        channel: "bench".into(),
        time_ms: t,
        values,
    }
}

fn snapshot(t: i64, o: &HistoryOptions) -> Snapshot {
    let p = o.limits.points;
    let spectrum = |unit: &str| Spectrum {
        unit: unit.into(),
        resolution_hz: 0.39,
        band_hz: None,
        frequency_hz: (0..p).map(|i| i as f32 * 12.5).collect(),
        values: (0..p).map(|i| ((i * 7919) % 1000) as f32 * 1e-3).collect(),
    };
    Snapshot {
        channel: "bench".into(),
        time_ms: t,
        reason: SnapshotReason::Periodic,
        sample_rate_hz: 25_600.0,
        first_sample_index: 0,
        shaft_hz: 10.0,
        verdict: "normal".into(),
        raw: Some(spectrum("m/s^2")),
        envelope: Some(spectrum("relative")),
        waveform: (0..o.limits.waveform_samples)
            .map(|i| ((i as f32) * 0.3).sin())
            .collect(),
    }
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let o = HistoryOptions::default();
    let reports_per_s = 25_600.0 / 16_384.0;
    let step_ms = (1000.0 / reports_per_s) as i64;
    // Three hours of one channel: the first two are folded into minutes when the full
    // resolution is kept for an hour only.
    let hours = 3i64;
    let measure = |full_h: f64, rows: bool, snaps: bool| {
        let path = dir.path().join(format!("h{full_h}-{rows}-{snaps}.sqlite"));
        let opts = HistoryOptions {
            full_resolution_ms: (full_h * 3_600_000.0) as i64,
            ..o.clone()
        };
        let h = History::open(&path, opts.clone()).unwrap();
        let w = h.blocking_writer().unwrap();
        let (mut k, mut t) = (0u64, 0i64);
        while t < hours * 3_600_000 {
            if rows {
                w.row(row(t, k));
            }
            if snaps && t % opts.snapshot_every_ms < step_ms {
                w.snapshot(snapshot(t, &opts));
            }
            k += 1;
            t += step_ms;
        }
        assert!(h.flush(Duration::from_secs(600)));
        assert!(h.retain_now(Duration::from_secs(600)));
        let r = h.reader().unwrap();
        let out = (r.counts().unwrap(), r.live_bytes().unwrap() as f64);
        drop(w);
        h.close();
        out
    };
    let empty = measure(24.0, false, false).1;
    let (c, b) = measure(24.0, true, false);
    let per_row = (b - empty) / c[0] as f64;
    let (c, b) = measure(1.0, true, false);
    let per_bucket = (b - empty - c[0] as f64 * per_row) / c[1] as f64;
    let (c, b) = measure(24.0, false, true);
    let per_snapshot = (b - empty) / c[2] as f64;
    let day_ms = 86_400_000.0;
    let rows_day = reports_per_s * 86_400.0;
    let buckets_day = day_ms / o.aggregate_ms as f64;
    let coarse_day = day_ms / o.coarse_aggregate_ms as f64;
    let snaps_day = day_ms / o.snapshot_every_ms as f64;
    let days = o.trend_ms as f64 / day_ms;
    let full_days = o.full_resolution_ms as f64 / day_ms;
    let fine_days = (o.coarse_after_ms as f64 / day_ms).max(full_days) - full_days;
    let coarse_days = days - full_days - fine_days;
    let dense_days = o.snapshot_dense_ms as f64 / day_ms;
    let sparse_days = o.snapshot_ms as f64 / day_ms - dense_days;
    let snaps = snaps_day * dense_days + sparse_days * day_ms / o.snapshot_sparse_every_ms as f64;
    let trend = rows_day * per_row * full_days
        + buckets_day * per_bucket * fine_days
        + coarse_day * per_bucket * coarse_days;
    let snapshots = snaps * per_snapshot;
    let total = trend + snapshots;
    println!(
        "history size, default [history] settings, one channel reporting {reports_per_s} times a second:"
    );
    println!(
        "  full-resolution row: {per_row:.1} B ({rows_day:.0} a day = {:.2} MB a day)",
        rows_day * per_row / 1e6
    );
    println!(
        "  bucket:              {per_bucket:.1} B ({buckets_day:.0} a day of one minute, {coarse_day:.0} of {} s)",
        o.coarse_aggregate_ms / 1000
    );
    println!(
        "  snapshot:            {per_snapshot:.0} B ({snaps_day:.0} a day for {:.0} h, then one per {:.0} h: {snaps:.0} kept)",
        dense_days * 24.0,
        o.snapshot_sparse_every_ms as f64 / 3.6e6
    );
    println!(
        "  steady state over {days} days: trend {:.1} MB + snapshots {:.1} MB = {:.1} MB per channel, {:.3} MB per channel-day",
        trend / 1e6,
        snapshots / 1e6,
        total / 1e6,
        total / days / 1e6
    );
    println!(
        "  1000 channels for {days} days: {:.1} GB (budget 10 GB)",
        total * 1000.0 / 1e9
    );
}
