//! The frame ABI version 1: the `#[repr(C)]` header every frame carries as its iceoryx2
//! user header, the validation of a frame against the stream's configuration, the sequence
//! tracker (gaps, restarts) and the per-channel ring buffers the planar payload is
//! de-interleaved into. `deploy/README.md` gives the layout byte by byte for publishers in
//! other languages.
//!
//! # The ABI a publisher in another language writes
//!
//! A frame is one iceoryx2 publish-subscribe sample on the service `rotorwatch/<stream>`:
//! the payload a slice of `f32` (iceoryx2 type name `f32`), planar (all samples of
//! channel 0, then channel 1, …), and the user header [`FrameHeader`], registered under
//! the type name [`FRAME_HEADER_TYPE_NAME`], 56 bytes, alignment 8, native (little-endian
//! on every supported host) byte order, no padding:
//!
//! | offset | type  | field                 | meaning                                          |
//! |-------:|-------|-----------------------|--------------------------------------------------|
//! |      0 | `u32` | `version`             | [`FRAME_ABI_VERSION`] (1)                        |
//! |      4 | `u32` | `channel_count`       | channels in the frame, as configured             |
//! |      8 | `u32` | `samples_per_channel` | samples of each channel, 1 to the configured max |
//! |     12 | `u32` | `flags`               | bit 0: `shaft_speed_hz` is a tachometer reading  |
//! |     16 | `f64` | `sample_rate_hz`      | Hz, the same in every frame of the stream        |
//! |     24 | `u64` | `seq`                 | 0, 1, 2 … per frame; a reset is a restart        |
//! |     32 | `u64` | `first_sample_index`  | stream index of the frame's first sample         |
//! |     40 | `u64` | `timestamp_ns`        | UNIX time of the first sample, ns                |
//! |     48 | `f64` | `shaft_speed_hz`      | Hz, read when `flags` bit 0 is set               |
//!
//! The service settings must be the daemon's for `open_or_create` to agree: no safe
//! overflow, history 0, subscriber buffer [`crate::ingest::shm::SUBSCRIBER_BUFFER_FRAMES`]
//! frames. After each frame a publisher notifies the event service
//! `rotorwatch/<stream>/ready` (the daemon also polls, so a lost notification costs only
//! latency). `deploy/python/rotorwatch_publisher.py` does all of this with iceoryx2's
//! Python binding; in C the header is the `struct` of the table.
//!
//! ## Burst streams
//!
//! A sensor that sends a short record every few seconds or minutes (a burst) instead of a
//! continuous stream marks its frames with two more `flags` bits and a burst id, all in
//! bits that version 1 leaves unused, so that the frames of a continuous publisher, whose
//! flags are 0 or 1, mean what they always meant, and a reader that ignores the new bits
//! still reads every sample:
//!
//! - bit 1, [`FLAG_BURST_START`]: this frame opens a burst (its first sample is the
//!   burst's first);
//! - bit 2, [`FLAG_BURST_END`]: this frame closes it (a burst of one frame sets both);
//! - bits 8 to 31, the burst id ([`FrameHeader::burst_id`]): any number the publisher
//!   likes, the same in every frame of a burst (a counter modulo 2²⁴ is usual).
//!
//! `seq` still counts frames (+1 per frame, the silence between bursts is no gap), and
//! `first_sample_index` still counts the samples published, so it does not jump over the
//! silence; `timestamp_ns` gives the burst's real time. A stream configured as a burst
//! stream (`mode = "burst"`) analyses each burst whole, as one block, whatever its length.
//! A burst ends at its end flag, at the next burst's start flag, or when the stream falls
//! silent for [`BURST_IDLE_MS`]; a frame without either flag outside a burst is a burst by
//! itself.
//!
//! Everything here is pure and allocation-free on the hot path: the checks return a small
//! `Copy` [`Reject`] and the caller counts. The only foreign name is iceoryx2's
//! `ZeroCopySend` derive, which marks the header as safe to place in shared memory.

use iceoryx2::prelude::ZeroCopySend;

/// The ABI version this build writes and accepts.
pub const FRAME_ABI_VERSION: u32 = 1;

/// `flags` bit 0: `shaft_speed_hz` holds a tachometer reading.
pub const FLAG_SHAFT_SPEED_VALID: u32 = 1;

/// `flags` bit 1: the frame opens a burst.
pub const FLAG_BURST_START: u32 = 1 << 1;

/// `flags` bit 2: the frame closes a burst.
pub const FLAG_BURST_END: u32 = 1 << 2;

/// The burst id's place in `flags`: bits 8 to 31.
pub const BURST_ID_SHIFT: u32 = 8;

/// Largest burst id (24 bits).
pub const BURST_ID_MAX: u32 = (1 << 24) - 1;

/// An open burst with no frame for this long is over, ms.
pub const BURST_IDLE_MS: u64 = 500;

/// The iceoryx2 type name of the header; publishers in other languages must register their
/// user header under the same name (and the payload as `f32`).
pub const FRAME_HEADER_TYPE_NAME: &str = "rotorwatch::FrameHeaderV1";

/// The header of one frame (56 bytes, alignment 8, no padding). The payload that follows is
/// `channel_count * samples_per_channel` `f32`, planar: all of channel 0, then channel 1 …
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rotorwatch::FrameHeaderV1")]
pub struct FrameHeader {
    /// ABI version, [`FRAME_ABI_VERSION`].
    pub version: u32,
    /// Channels in this frame.
    pub channel_count: u32,
    /// Samples of each channel in this frame.
    pub samples_per_channel: u32,
    /// Bit 0 ([`FLAG_SHAFT_SPEED_VALID`]): `shaft_speed_hz` is valid. Bits 1 and 2
    /// ([`FLAG_BURST_START`], [`FLAG_BURST_END`]) and bits 8 to 31 (the burst id): see
    /// the module documentation. Other bits are reserved, written 0 and ignored.
    pub flags: u32,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// +1 per frame from 0; a reset means the publisher restarted.
    pub seq: u64,
    /// Stream sample index of the first sample of this frame.
    pub first_sample_index: u64,
    /// UNIX time of the first sample, ns.
    pub timestamp_ns: u64,
    /// Tachometer shaft speed, Hz, when `flags` bit 0 is set.
    pub shaft_speed_hz: f64,
}

impl FrameHeader {
    /// The burst id of the frame (bits 8 to 31 of `flags`).
    pub fn burst_id(&self) -> u32 {
        self.flags >> BURST_ID_SHIFT
    }

    /// `flags` for a burst frame: `start` and `end` bits and the burst id (taken modulo
    /// 2²⁴), or'ed with the other bits of `base`.
    pub fn burst_flags(base: u32, start: bool, end: bool, id: u32) -> u32 {
        let mut f = base & 1;
        if start {
            f |= FLAG_BURST_START;
        }
        if end {
            f |= FLAG_BURST_END;
        }
        f | ((id & BURST_ID_MAX) << BURST_ID_SHIFT)
    }

    /// The shaft speed when the header carries a valid one.
    pub fn shaft_speed_hz(&self) -> Option<f64> {
        (self.flags & FLAG_SHAFT_SPEED_VALID != 0 && self.shaft_speed_hz.is_finite())
            .then_some(self.shaft_speed_hz)
    }
}

/// Why a frame was rejected. Each reason has its own counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reject {
    /// `version` is not [`FRAME_ABI_VERSION`].
    Version,
    /// `channel_count` differs from the configured channel count.
    ChannelCount,
    /// `samples_per_channel` is zero or above the configured maximum, or the payload length
    /// is not `channel_count * samples_per_channel`.
    Length,
    /// `sample_rate_hz` is zero, negative or not finite.
    SampleRateInvalid,
    /// `sample_rate_hz` differs from the configured (or first seen) rate.
    SampleRateChanged,
    /// A sample is NaN or infinite.
    NonFinite,
    /// `seq` is not above the last one of the same publisher (duplicate or reordered).
    SeqBackwards,
    /// From a second publisher while the stream's publisher is still sending: two
    /// publishers on one stream would interleave two signals into one.
    SecondPublisher,
}

impl Reject {
    /// Every reason, in counter order.
    pub const ALL: [Reject; 8] = [
        Reject::Version,
        Reject::ChannelCount,
        Reject::Length,
        Reject::SampleRateInvalid,
        Reject::SampleRateChanged,
        Reject::NonFinite,
        Reject::SeqBackwards,
        Reject::SecondPublisher,
    ];

    /// Index into a counter array of [`Reject::ALL`]'s length.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Snake-case name, for metrics labels and JSON keys.
    pub fn name(self) -> &'static str {
        match self {
            Reject::Version => "version",
            Reject::ChannelCount => "channel_count",
            Reject::Length => "length",
            Reject::SampleRateInvalid => "sample_rate_invalid",
            Reject::SampleRateChanged => "sample_rate_changed",
            Reject::NonFinite => "non_finite",
            Reject::SeqBackwards => "seq_backwards",
            Reject::SecondPublisher => "second_publisher",
        }
    }

    /// Parses a [`Reject::name`].
    pub fn parse(s: &str) -> Option<Reject> {
        Reject::ALL.into_iter().find(|r| r.name() == s)
    }
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Reject::Version => "wrong ABI version",
            Reject::ChannelCount => "channel count does not match the config",
            Reject::Length => "payload length does not match the header or the config",
            Reject::SampleRateInvalid => "sample rate zero, negative or not finite",
            Reject::SampleRateChanged => "sample rate changed",
            Reject::NonFinite => "NaN or infinite sample",
            Reject::SeqBackwards => "sequence number went backwards",
            Reject::SecondPublisher => "a second publisher while the first is still sending",
        })
    }
}

/// What a stream must look like.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSpec {
    /// Channels per frame.
    pub channel_count: u32,
    /// The expected rate; `None` takes the first valid frame's rate and holds to it.
    pub sample_rate_hz: Option<f64>,
    /// Largest `samples_per_channel` accepted.
    pub max_samples_per_channel: u32,
}

/// Relative tolerance of a rate comparison (a rate written as f64 from the same integer
/// compares equal; a DAQ that rounds differently still passes).
const RATE_TOLERANCE: f64 = 1e-9;

/// Checks a frame's header and payload against the spec and the stream's rate (the spec's,
/// or the one the stream settled on). Does not look at `seq`; see [`SeqTracker`].
///
/// # Errors
/// The first [`Reject`] reason, checked in the order of the enum.
pub fn validate(
    h: &FrameHeader,
    payload: &[f32],
    spec: &StreamSpec,
    stream_rate_hz: Option<f64>,
) -> Result<(), Reject> {
    if h.version != FRAME_ABI_VERSION {
        return Err(Reject::Version);
    }
    if h.channel_count != spec.channel_count {
        return Err(Reject::ChannelCount);
    }
    let n = h.samples_per_channel as usize;
    if n == 0
        || h.samples_per_channel > spec.max_samples_per_channel
        || Some(payload.len()) != n.checked_mul(h.channel_count as usize)
    {
        return Err(Reject::Length);
    }
    if !(h.sample_rate_hz.is_finite() && h.sample_rate_hz > 0.0) {
        return Err(Reject::SampleRateInvalid);
    }
    if let Some(r) = spec.sample_rate_hz.or(stream_rate_hz)
        && (h.sample_rate_hz - r).abs() > RATE_TOLERANCE * r
    {
        return Err(Reject::SampleRateChanged);
    }
    if !payload.iter().all(|x| x.is_finite()) {
        return Err(Reject::NonFinite);
    }
    Ok(())
}

/// What the sequence number of an arriving frame says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first frame seen.
    First,
    /// The next frame, `seq` = last + 1.
    Next,
    /// `missed` frames never arrived before this one.
    Gap {
        /// Frames lost.
        missed: u64,
    },
    /// A new publisher (another origin, or `seq` back to 0): the stream starts over.
    Restart,
}

/// Follows `seq` per publisher: gaps, restarts and frames that go backwards.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<(u128, u64)>,
}

impl SeqTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        SeqTracker::default()
    }

    /// The last accepted `seq`.
    pub fn last_seq(&self) -> Option<u64> {
        self.last.map(|(_, s)| s)
    }

    /// Observes frame `seq` from publisher `origin` (any id that changes when the publisher
    /// is another one).
    ///
    /// # Errors
    /// [`Reject::SeqBackwards`] for a `seq` not above the last one of the same publisher,
    /// except 0, which is a restart; the tracker keeps its state.
    pub fn observe(&mut self, origin: u128, seq: u64) -> Result<SeqEvent, Reject> {
        let ev = match self.last {
            None => SeqEvent::First,
            Some((o, _)) if o != origin => SeqEvent::Restart,
            Some((_, last)) if seq == last.wrapping_add(1) => SeqEvent::Next,
            Some((_, last)) if seq > last => SeqEvent::Gap {
                missed: seq - last - 1,
            },
            Some(_) if seq == 0 => SeqEvent::Restart,
            Some(_) => return Err(Reject::SeqBackwards),
        };
        self.last = Some((origin, seq));
        Ok(ev)
    }
}

/// Which publisher a stream belongs to. The first publisher owns it; a frame of another
/// one is refused ([`Reject::SecondPublisher`]) while the owner keeps sending, and takes
/// the stream over once the owner has been silent for four of its frame intervals (at
/// least `floor_ns`, at most `ceiling_ns`): a publisher that restarts loses a few
/// frames' time, two publishers at once never mix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ownership {
    owner: Option<Owner>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Owner {
    origin: u128,
    last_ns: u64,
    /// Mean interval between the owner's frames (0 until its second frame).
    interval_ns: u64,
}

impl Ownership {
    /// A stream nobody has published on.
    pub fn new() -> Self {
        Ownership::default()
    }

    /// Admits a frame of publisher `origin` arriving at `now_ns` (a monotonic clock), or
    /// refuses it as a second publisher's.
    ///
    /// # Errors
    /// [`Reject::SecondPublisher`] for another origin than the owner's while the owner is
    /// live.
    pub fn admit(
        &mut self,
        origin: u128,
        now_ns: u64,
        floor_ns: u64,
        ceiling_ns: u64,
    ) -> Result<(), Reject> {
        match &mut self.owner {
            Some(o) if o.origin == origin => {
                let dt = now_ns.saturating_sub(o.last_ns);
                o.interval_ns = if o.interval_ns == 0 {
                    dt
                } else {
                    // A mean over about eight frames: one late frame does not move it far.
                    (o.interval_ns.saturating_mul(7).saturating_add(dt)) / 8
                };
                o.last_ns = now_ns;
                Ok(())
            }
            Some(o) => {
                let patience = o
                    .interval_ns
                    .saturating_mul(4)
                    .clamp(floor_ns, ceiling_ns.max(floor_ns));
                if now_ns.saturating_sub(o.last_ns) < patience {
                    return Err(Reject::SecondPublisher);
                }
                self.owner = Some(Owner {
                    origin,
                    last_ns: now_ns,
                    interval_ns: 0,
                });
                Ok(())
            }
            None => {
                self.owner = Some(Owner {
                    origin,
                    last_ns: now_ns,
                    interval_ns: 0,
                });
                Ok(())
            }
        }
    }
}

/// A ring of the newest samples of one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelRing {
    buf: Vec<f32>,
    /// Samples ever written; the next one goes to `written % capacity`.
    written: u64,
}

impl ChannelRing {
    /// A ring holding the newest `capacity` samples.
    ///
    /// # Panics
    /// If `capacity` is 0.
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "a ring needs room for one sample");
        ChannelRing {
            buf: vec![0.0; capacity],
            written: 0,
        }
    }

    /// Capacity in samples.
    pub fn capacity(&self) -> usize {
        self.buf.len()
    }

    /// Samples ever written.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Appends `x` times `scale`; only the newest `capacity` samples are kept.
    pub fn push_scaled(&mut self, x: &[f32], scale: f32) {
        let cap = self.buf.len();
        let x = if x.len() > cap {
            self.written += (x.len() - cap) as u64;
            &x[x.len() - cap..]
        } else {
            x
        };
        let start = (self.written % cap as u64) as usize;
        let first = x.len().min(cap - start);
        for (d, s) in self.buf[start..start + first].iter_mut().zip(&x[..first]) {
            *d = s * scale;
        }
        for (d, s) in self.buf[..x.len() - first].iter_mut().zip(&x[first..]) {
            *d = s * scale;
        }
        self.written += x.len() as u64;
    }

    /// Copies the newest `out.len()` samples, oldest first, into `out`; returns the stream
    /// index (count of samples written before it) of `out[0]`, or `None` when the ring does
    /// not hold that many yet.
    pub fn copy_latest(&self, out: &mut [f32]) -> Option<u64> {
        let cap = self.buf.len();
        let n = out.len();
        if n > cap || (n as u64) > self.written {
            return None;
        }
        let first_index = self.written - n as u64;
        let start = (first_index % cap as u64) as usize;
        let first = n.min(cap - start);
        out[..first].copy_from_slice(&self.buf[start..start + first]);
        out[first..].copy_from_slice(&self.buf[..n - first]);
        Some(first_index)
    }
}

impl ChannelRing {
    /// Copies the `out.len()` samples that end just before stream index `end` into `out`;
    /// returns the stream index of `out[0]`, or `None` when the ring no longer (or not
    /// yet) holds all of them.
    pub fn copy_ending_at(&self, end: u64, out: &mut [f32]) -> Option<u64> {
        let cap = self.buf.len();
        let n = out.len() as u64;
        if end > self.written || n > end || end - n < self.written.saturating_sub(cap as u64) {
            return None;
        }
        let first_index = end - n;
        let start = (first_index % cap as u64) as usize;
        let first = out.len().min(cap - start);
        out[..first].copy_from_slice(&self.buf[start..start + first]);
        let rest = out.len() - first;
        out[first..].copy_from_slice(&self.buf[..rest]);
        Some(first_index)
    }
}

/// De-interleaves a validated planar payload into one ring per channel, scaling channel `c`
/// by `scale[c]` (to m/s²).
///
/// # Panics
/// If `rings` and `scale` do not have one entry per channel of the payload, or the payload
/// is not `rings.len() * samples_per_channel` long: [`validate`] guarantees it.
pub fn deinterleave(
    payload: &[f32],
    samples_per_channel: usize,
    rings: &mut [ChannelRing],
    scale: &[f32],
) {
    assert_eq!(payload.len(), rings.len() * samples_per_channel);
    assert_eq!(rings.len(), scale.len());
    for ((ring, x), s) in rings
        .iter_mut()
        .zip(payload.chunks_exact(samples_per_channel.max(1)))
        .zip(scale)
    {
        ring.push_scaled(x, *s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> StreamSpec {
        StreamSpec {
            channel_count: 2,
            sample_rate_hz: None,
            max_samples_per_channel: 8,
        }
    }

    fn good() -> (FrameHeader, Vec<f32>) {
        (
            FrameHeader {
                version: 1,
                channel_count: 2,
                samples_per_channel: 4,
                sample_rate_hz: 12_000.0,
                ..FrameHeader::default()
            },
            vec![0.5; 8],
        )
    }

    #[test]
    fn header_layout_is_the_documented_one() {
        assert_eq!(std::mem::size_of::<FrameHeader>(), 56);
        assert_eq!(std::mem::align_of::<FrameHeader>(), 8);
        assert_eq!(std::mem::offset_of!(FrameHeader, sample_rate_hz), 16);
        assert_eq!(std::mem::offset_of!(FrameHeader, seq), 24);
        assert_eq!(std::mem::offset_of!(FrameHeader, first_sample_index), 32);
        assert_eq!(std::mem::offset_of!(FrameHeader, timestamp_ns), 40);
        assert_eq!(std::mem::offset_of!(FrameHeader, shaft_speed_hz), 48);
        // SAFETY: `type_name` is unsafe only because a wrong name would break type checks
        // between processes; reading it is harmless.
        assert_eq!(
            unsafe { <FrameHeader as iceoryx2::prelude::ZeroCopySend>::type_name() },
            FRAME_HEADER_TYPE_NAME
        );
    }

    #[test]
    fn every_malformed_kind_names_its_reason() {
        let s = spec();
        let (h, p) = good();
        assert_eq!(validate(&h, &p, &s, None), Ok(()));
        let cases: Vec<(Reject, FrameHeader, Vec<f32>)> = vec![
            (Reject::Version, FrameHeader { version: 2, ..h }, p.clone()),
            (
                Reject::ChannelCount,
                FrameHeader {
                    channel_count: 3,
                    ..h
                },
                vec![0.0; 12],
            ),
            (Reject::Length, h, vec![0.0; 7]),
            (
                Reject::Length,
                FrameHeader {
                    samples_per_channel: 0,
                    ..h
                },
                vec![],
            ),
            (
                Reject::Length,
                FrameHeader {
                    samples_per_channel: 9,
                    ..h
                },
                vec![0.0; 18],
            ),
            (
                Reject::SampleRateInvalid,
                FrameHeader {
                    sample_rate_hz: 0.0,
                    ..h
                },
                p.clone(),
            ),
            (
                Reject::SampleRateInvalid,
                FrameHeader {
                    sample_rate_hz: f64::NAN,
                    ..h
                },
                p.clone(),
            ),
            (Reject::NonFinite, h, {
                let mut q = p.clone();
                q[5] = f32::NAN;
                q
            }),
            (Reject::NonFinite, h, {
                let mut q = p.clone();
                q[0] = f32::NEG_INFINITY;
                q
            }),
        ];
        for (want, hh, pp) in cases {
            assert_eq!(validate(&hh, &pp, &s, None), Err(want), "{hh:?}");
        }
        let changed = FrameHeader {
            sample_rate_hz: 12_800.0,
            ..h
        };
        assert_eq!(
            validate(&changed, &p, &s, Some(12_000.0)),
            Err(Reject::SampleRateChanged)
        );
        let fixed = StreamSpec {
            sample_rate_hz: Some(20_000.0),
            ..s
        };
        assert_eq!(
            validate(&h, &p, &fixed, None),
            Err(Reject::SampleRateChanged)
        );
        // A huge header never overflows the length check.
        let huge = FrameHeader {
            channel_count: u32::MAX,
            samples_per_channel: u32::MAX,
            ..h
        };
        let wide = StreamSpec {
            channel_count: u32::MAX,
            max_samples_per_channel: u32::MAX,
            ..spec()
        };
        assert_eq!(validate(&huge, &p, &wide, None), Err(Reject::Length));
    }

    #[test]
    fn reject_names_round_trip() {
        for (i, r) in Reject::ALL.into_iter().enumerate() {
            assert_eq!(r.index(), i);
            assert_eq!(Reject::parse(r.name()), Some(r));
        }
    }

    #[test]
    fn seq_tracker_sees_gaps_restarts_and_backwards() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(7, 5), Ok(SeqEvent::First));
        assert_eq!(t.observe(7, 6), Ok(SeqEvent::Next));
        assert_eq!(t.observe(7, 9), Ok(SeqEvent::Gap { missed: 2 }));
        assert_eq!(t.observe(7, 9), Err(Reject::SeqBackwards));
        assert_eq!(t.observe(7, 3), Err(Reject::SeqBackwards));
        assert_eq!(t.last_seq(), Some(9));
        assert_eq!(t.observe(7, 10), Ok(SeqEvent::Next));
        assert_eq!(t.observe(7, 0), Ok(SeqEvent::Restart));
        assert_eq!(t.observe(7, 1), Ok(SeqEvent::Next));
        // A new publisher whose first frames were lost while it connected.
        assert_eq!(t.observe(8, 4), Ok(SeqEvent::Restart));
        assert_eq!(t.observe(8, 5), Ok(SeqEvent::Next));
    }

    #[test]
    fn ring_keeps_the_newest_samples_across_the_wrap() {
        let mut r = ChannelRing::new(5);
        let mut out = [0.0; 3];
        assert_eq!(r.copy_latest(&mut out), None);
        r.push_scaled(&[1.0, 2.0, 3.0], 1.0);
        assert_eq!(r.copy_latest(&mut out), Some(0));
        assert_eq!(out, [1.0, 2.0, 3.0]);
        r.push_scaled(&[4.0, 5.0, 6.0, 7.0], 2.0);
        assert_eq!(r.written(), 7);
        let mut all = [0.0; 5];
        assert_eq!(r.copy_latest(&mut all), Some(2));
        assert_eq!(all, [3.0, 8.0, 10.0, 12.0, 14.0]);
        r.push_scaled(&[1.0; 12], 1.0);
        assert_eq!(r.written(), 19);
        assert_eq!(r.copy_latest(&mut all), Some(14));
        assert_eq!(all, [1.0; 5]);
        assert_eq!(r.copy_latest(&mut [0.0; 6]), None);
    }

    #[test]
    fn a_ring_copies_a_range_while_it_holds_it() {
        let mut r = ChannelRing::new(6);
        r.push_scaled(&[1.0, 2.0, 3.0, 4.0], 1.0);
        let mut out = [0.0; 2];
        assert_eq!(r.copy_ending_at(3, &mut out), Some(1));
        assert_eq!(out, [2.0, 3.0]);
        assert_eq!(r.copy_ending_at(5, &mut out), None, "not yet written");
        r.push_scaled(&[5.0, 6.0, 7.0, 8.0], 1.0);
        assert_eq!(r.copy_ending_at(8, &mut out), Some(6));
        assert_eq!(out, [7.0, 8.0]);
        assert_eq!(
            r.copy_ending_at(3, &mut out),
            Some(1).filter(|_| false),
            "overwritten"
        );
        let mut six = [0.0; 6];
        assert_eq!(r.copy_ending_at(8, &mut six), Some(2));
        assert_eq!(six, [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
    }

    #[test]
    fn burst_flags_round_trip_and_leave_the_speed_bit() {
        let f = FrameHeader::burst_flags(FLAG_SHAFT_SPEED_VALID, true, false, 0x0123_4567);
        assert_eq!(f & FLAG_SHAFT_SPEED_VALID, FLAG_SHAFT_SPEED_VALID);
        assert_eq!(f & FLAG_BURST_START, FLAG_BURST_START);
        assert_eq!(f & FLAG_BURST_END, 0);
        let h = FrameHeader {
            flags: f,
            ..FrameHeader::default()
        };
        assert_eq!(h.burst_id(), 0x23_4567, "taken modulo 2^24");
    }

    #[test]
    fn deinterleave_splits_planar_channels() {
        let mut rings = vec![ChannelRing::new(8), ChannelRing::new(8)];
        deinterleave(
            &[1.0, 2.0, 3.0, 10.0, 20.0, 30.0],
            3,
            &mut rings,
            &[1.0, 0.5],
        );
        let mut out = [0.0; 3];
        rings[0].copy_latest(&mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        rings[1].copy_latest(&mut out);
        assert_eq!(out, [5.0, 10.0, 15.0]);
    }
}
