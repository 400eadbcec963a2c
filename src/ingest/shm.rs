//! The frame ABI on iceoryx2 0.10: one publish-subscribe service `rotorwatch/<stream>`
//! (payload `[f32]`, user header [`FrameHeader`]) and one event service
//! `rotorwatch/<stream>/ready` that the publisher notifies after every frame, so that the
//! subscriber sleeps in a WaitSet.
//!
//! The publisher never blocks the DAQ for long: the service is lossless (no safe overflow)
//! so that a subscriber that keeps up loses nothing, but a send to a full subscriber buffer
//! waits at most [`PublisherOptions::max_block`] and then drops that frame for that
//! subscriber (counted), and dead nodes (a subscriber killed with -9) are cleaned up so the
//! wait does not repeat forever. Frames sent before a subscriber has connected are lost,
//! which the subscriber sees as a sequence gap. No `unsafe` here.

use super::frame::FrameHeader;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Frames a subscriber can hold before the publisher's bounded wait starts.
pub const SUBSCRIBER_BUFFER_FRAMES: usize = 256;

/// How long [`FramePublisher::wait_for_subscribers`] gives a registered subscriber to
/// open its end of the connection.
pub const CONNECT_SETTLE: Duration = Duration::from_millis(200);

/// How often a publisher looks for dead nodes at most.
const CLEANUP_EVERY: Duration = Duration::from_secs(1);

/// A failure of the shared-memory transport, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{context}: {message}")]
pub struct ShmError {
    /// What was being done (`creating the publisher of rotorwatch/fan1`).
    pub context: String,
    /// iceoryx2's error.
    pub message: String,
}

fn err<E: std::fmt::Debug>(context: impl Into<String>) -> impl FnOnce(E) -> ShmError {
    let context = context.into();
    move |e| ShmError {
        context,
        message: format!("{e:?}"),
    }
}

/// The publish-subscribe service name of a stream.
pub fn service_name(stream: &str) -> String {
    format!("rotorwatch/{stream}")
}

/// The event service name of a stream.
pub fn ready_name(stream: &str) -> String {
    format!("rotorwatch/{stream}/ready")
}

/// Checks a stream name: 1–64 ASCII letters, digits, `_`, `-` or `.`.
///
/// # Errors
/// A message saying what is wrong.
pub fn check_stream_name(stream: &str) -> Result<(), String> {
    if stream.is_empty() || stream.len() > 64 {
        return Err(format!(
            "stream name {stream:?} must have 1 to 64 characters"
        ));
    }
    if let Some(c) = stream
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
    {
        return Err(format!(
            "stream name {stream:?} has {c:?}; use letters, digits, '_', '-' or '.'"
        ));
    }
    Ok(())
}

/// Sets iceoryx2's log level once: `IOX2_LOG_LEVEL` if set, else errors only (its warnings
/// about dead nodes are expected events here, and rotorwatch counts them itself).
fn init_logging() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

/// The iceoryx2 signal handling for `own_signals`.
pub(crate) fn signal_mode(own_signals: bool) -> SignalHandlingMode {
    if own_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    }
}

type FrameService = PortFactory<ipc::Service, [f32], FrameHeader>;

/// The node and both services of a stream, opened or created with the settings every
/// rotorwatch process uses (they must agree for `open_or_create` to succeed).
struct Endpoint {
    node: Node<ipc::Service>,
    frames: FrameService,
    ready: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl Endpoint {
    fn open(stream: &str, role: &str, signals: SignalHandlingMode) -> Result<Endpoint, ShmError> {
        init_logging();
        check_stream_name(stream).map_err(|m| ShmError {
            context: "opening the stream".into(),
            message: m,
        })?;
        let node_name = NodeName::new(&format!("rotorwatch-{role}-{stream}"))
            .map_err(err(format!("naming the {role} node")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(signals)
            .create::<ipc::Service>()
            .map_err(err(format!("creating the iceoryx2 node of the {role}")))?;
        let name = service_name(stream);
        let frames = node
            .service_builder(&ServiceName::new(&name).map_err(err("naming the frame service"))?)
            .publish_subscribe::<[f32]>()
            .user_header::<FrameHeader>()
            .enable_safe_overflow(false)
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER_FRAMES)
            .open_or_create()
            .map_err(err(format!("opening the frame service {name}")))?;
        let rname = ready_name(stream);
        let ready = node
            .service_builder(&ServiceName::new(&rname).map_err(err("naming the event service"))?)
            .event()
            .open_or_create()
            .map_err(err(format!("opening the event service {rname}")))?;
        Ok(Endpoint {
            node,
            frames,
            ready,
        })
    }
}

/// Options of a [`FramePublisher`].
#[derive(Debug, Clone, Copy)]
pub struct PublisherOptions {
    /// Longest time one send waits for a subscriber with a full buffer before that frame
    /// is dropped for it.
    pub max_block: Duration,
    /// Largest frame (all channels, in samples) preallocated; larger frames still go
    /// (the segment grows).
    pub max_frame_len: usize,
    /// True: iceoryx2 catches SIGINT/SIGTERM and [`FramePublisher::termination_requested`]
    /// reports them (a command-line publisher); false: the process handles its signals
    /// itself (a publisher inside the daemon).
    pub own_signals: bool,
}

impl Default for PublisherOptions {
    fn default() -> Self {
        PublisherOptions {
            max_block: Duration::from_millis(100),
            max_frame_len: 8 * 1024,
            own_signals: true,
        }
    }
}

/// The sending side of a stream.
pub struct FramePublisher {
    ep: Endpoint,
    publisher: Publisher<ipc::Service, [f32], FrameHeader>,
    notifier: Notifier<ipc::Service>,
    dropped: Arc<AtomicU64>,
    dropped_at_cleanup: u64,
    last_cleanup: Instant,
}

impl std::fmt::Debug for FramePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FramePublisher")
            .field("node", &self.ep.node.name())
            .field("dropped", &self.dropped())
            .finish_non_exhaustive()
    }
}

impl FramePublisher {
    /// Opens (or creates) the stream's services and a publisher on them.
    ///
    /// # Errors
    /// [`ShmError`] when the name is invalid, or iceoryx2 refuses the node, a service (for
    /// instance one created with other settings) or a port.
    pub fn new(stream: &str, opts: PublisherOptions) -> Result<FramePublisher, ShmError> {
        let ep = Endpoint::open(stream, "publisher", signal_mode(opts.own_signals))?;
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = Arc::clone(&dropped);
        let max_block = opts.max_block;
        let publisher = ep
            .frames
            .publisher_builder()
            .initial_max_slice_len(opts.max_frame_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time < max_block {
                    std::thread::yield_now();
                    BackpressureAction::Retry
                } else {
                    counter.fetch_add(1, Ordering::Relaxed);
                    BackpressureAction::DiscardData
                }
            })
            .create()
            .map_err(err(format!(
                "creating the publisher of {}",
                service_name(stream)
            )))?;
        let notifier = ep.ready.notifier_builder().create().map_err(err(format!(
            "creating the notifier of {}",
            ready_name(stream)
        )))?;
        Ok(FramePublisher {
            ep,
            publisher,
            notifier,
            dropped,
            dropped_at_cleanup: 0,
            last_cleanup: Instant::now(),
        })
    }

    /// Subscribers currently registered on the service.
    pub fn subscribers(&self) -> usize {
        self.ep.frames.dynamic_config().number_of_subscribers()
    }

    /// Publishers of live processes registered on the service, this one included (the
    /// nodes of processes that died are removed first).
    pub fn live_publishers(&self) -> usize {
        self.ep.node.try_cleanup_dead_nodes();
        self.ep.frames.dynamic_config().number_of_publishers()
    }

    /// Waits until at least `n` subscribers are registered and connected, at most
    /// `timeout`; returns whether they are.
    ///
    /// A subscriber opens its end of the connection only when it next receives; until
    /// then a full buffer drops frames without backpressure. So once the subscribers are
    /// registered, this wakes them through the `ready` event and gives them
    /// [`CONNECT_SETTLE`] to do so.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> bool {
        let t0 = Instant::now();
        loop {
            if self.subscribers() >= n {
                if self.publisher.update_connections().is_err() {
                    return false;
                }
                let _ = self.notifier.notify();
                return self.sleep(CONNECT_SETTLE);
            }
            if t0.elapsed() >= timeout || self.termination_requested() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Frame deliveries dropped because a subscriber stayed full for `max_block`.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// True once SIGINT or SIGTERM arrived (iceoryx2's node handles them).
    pub fn termination_requested(&self) -> bool {
        self.ep.node.wait(Duration::ZERO).is_err()
    }

    /// Sleeps `d`, returning early with `false` on SIGINT or SIGTERM.
    pub fn sleep(&self, d: Duration) -> bool {
        self.ep.node.wait(d).is_ok()
    }

    /// Sends one frame as given — header and payload verbatim, however malformed (a
    /// test publisher uses that) — and notifies the `ready` event. Returns the number of
    /// subscribers it was delivered to.
    ///
    /// # Errors
    /// [`ShmError`] when no sample can be loaned or the send fails.
    pub fn send(&mut self, header: &FrameHeader, payload: &[f32]) -> Result<usize, ShmError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(payload.len())
            .map_err(err("loaning a frame"))?;
        *sample.user_header_mut() = *header;
        let sample = sample.write_from_slice(payload);
        let delivered = sample.send().map_err(err("sending a frame"))?;
        // A lost wake-up costs latency only: the subscriber also polls on its tick.
        let _ = self.notifier.notify();
        self.maybe_cleanup();
        Ok(delivered)
    }

    /// Removes dead nodes when frames were dropped since the last look (a subscriber killed
    /// with -9 never empties its buffer), at most once per [`CLEANUP_EVERY`].
    fn maybe_cleanup(&mut self) {
        let d = self.dropped();
        if d != self.dropped_at_cleanup && self.last_cleanup.elapsed() >= CLEANUP_EVERY {
            self.ep.node.try_cleanup_dead_nodes();
            self.dropped_at_cleanup = d;
            self.last_cleanup = Instant::now();
        }
    }
}

/// The receiving side of a stream: the subscriber and the `ready` listener to wait on.
pub struct FrameSubscriber {
    ep: Endpoint,
    subscriber: Subscriber<ipc::Service, [f32], FrameHeader>,
    listener: Listener<ipc::Service>,
}

impl std::fmt::Debug for FrameSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameSubscriber")
            .field("node", &self.ep.node.name())
            .finish_non_exhaustive()
    }
}

impl FrameSubscriber {
    /// Opens (or creates) the stream's services with a subscriber and a listener. With
    /// `own_signals`, iceoryx2 catches SIGINT and SIGTERM and the node reports them as a
    /// termination request; without, they are left to the caller (the daemon handles them
    /// itself and stops its threads in order).
    ///
    /// # Errors
    /// [`ShmError`] as for [`FramePublisher::new`].
    pub fn new(stream: &str, own_signals: bool) -> Result<FrameSubscriber, ShmError> {
        let ep = Endpoint::open(stream, "ingest", signal_mode(own_signals))?;
        let subscriber = ep
            .frames
            .subscriber_builder()
            .create()
            .map_err(err(format!(
                "creating the subscriber of {}",
                service_name(stream)
            )))?;
        let listener = ep.ready.listener_builder().create().map_err(err(format!(
            "creating the listener of {}",
            ready_name(stream)
        )))?;
        Ok(FrameSubscriber {
            ep,
            subscriber,
            listener,
        })
    }

    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Publishers currently registered on the service.
    pub fn publishers(&self) -> usize {
        self.ep.frames.dynamic_config().number_of_publishers()
    }

    /// Takes the pending `ready` notifications.
    pub fn clear_notifications(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Hands every received frame to `f(header, payload, publisher_id)`, at most `max`
    /// frames; returns how many.
    ///
    /// # Errors
    /// [`ShmError`] when receiving fails (a corrupted connection).
    pub fn drain(
        &self,
        max: usize,
        mut f: impl FnMut(&FrameHeader, &[f32], u128),
    ) -> Result<usize, ShmError> {
        let mut n = 0;
        while n < max {
            match self
                .subscriber
                .receive()
                .map_err(err("receiving a frame"))?
            {
                Some(sample) => {
                    f(
                        sample.user_header(),
                        sample.payload(),
                        sample.origin().value(),
                    );
                    n += 1;
                }
                None => break,
            }
        }
        Ok(n)
    }

    /// Removes the resources of dead nodes (a publisher killed with -9).
    pub fn cleanup_dead_nodes(&self) {
        self.ep.node.try_cleanup_dead_nodes();
    }
}
