//! The colours of the viewer and of `analyze --plot`: one palette, so that a family reads
//! the same on the screen and on paper. The viewer receives it as JSON in its page.

/// The spectrum and waveform trace.
pub const TRACE: &str = "#1d3557";

/// An overlaid earlier spectrum.
pub const OVERLAY: &str = "#e07a5f";

/// The cursors of a harmonic set placed by hand.
pub const HARMONIC_SET: &str = "#d0368a";

/// The cursor colour of each line family, by its API id (`shaft` for 1x and harmonics).
pub const FAMILIES: [(&str, &str); 6] = [
    ("shaft", "#7f7f7f"),
    ("ftf", "#9467bd"),
    ("bsf", "#0f8b8d"),
    ("2xbsf", "#2ca02c"),
    ("bpfo", "#d62728"),
    ("bpfi", "#ff7f0e"),
];

/// The colour of each alarm level, by its API name.
pub const LEVELS: [(&str, &str); 4] = [
    ("ok", "#2a7f2a"),
    ("alert", "#c77700"),
    ("danger", "#b00020"),
    ("sensor_fault", "#555555"),
];

/// `#rrggbb` as its three components.
pub fn rgb(hex: &str) -> (u8, u8, u8) {
    let c = |i: usize| {
        hex.get(i..i + 2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
            .unwrap_or(0)
    };
    (c(1), c(3), c(5))
}

/// The colour of family `id` (grey for an unknown id).
pub fn family(id: &str) -> &'static str {
    FAMILIES
        .iter()
        .find(|(k, _)| *k == id)
        .map_or(FAMILIES[0].1, |(_, v)| v)
}

/// The palette as the viewer reads it.
pub fn json() -> String {
    let obj = |pairs: &[(&str, &str)]| {
        pairs
            .iter()
            .map(|(k, v)| format!("{k:?}: {v:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "{{\"trace\": {TRACE:?}, \"overlay\": {OVERLAY:?}, \"harmonic_set\": {HARMONIC_SET:?}, \"families\": {{{}}}, \"levels\": {{{}}}}}",
        obj(&FAMILIES),
        obj(&LEVELS)
    )
}
