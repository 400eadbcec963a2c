//! The HTTP connection loop: accepts on a listener, serves each connection with hyper
//! (HTTP/1.1) under bounds a plant network needs, and stops within a deadline.
//!
//! - at most `max_connections` connections at once; one more is closed at accept
//!   (counted), so that a flood of idle sockets cannot take the file descriptors or the
//!   memory, and the probes of the connections already open keep their answers;
//! - a request's headers must arrive within `header_read_timeout`, which also closes a
//!   connection that sits idle between requests for that long (hyper times the read of
//!   every request head);
//! - on shutdown the listener closes at once, idle connections are closed, and requests
//!   in flight get until `grace`; whatever is still open then is dropped.

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::net::TcpListener;
use tracing::{debug, warn};

/// Bounds of the connection loop.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections served at once.
    pub max_connections: usize,
    /// Longest wait for a request's headers (and for the next request on a kept-alive
    /// connection).
    pub header_read_timeout: Duration,
}

/// Counters of the connection loop, read by the metrics.
#[derive(Debug, Default)]
pub struct ConnectionStats {
    /// Connections accepted and served.
    pub accepted: AtomicU64,
    /// Connections closed at accept because `max_connections` were open.
    pub refused: AtomicU64,
    /// Connections open now.
    pub open: AtomicU64,
}

/// Serves `app` on `listener` until `shutdown` completes, then closes the listener and
/// waits at most `grace` for the requests in flight.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    stats: Arc<ConnectionStats>,
    shutdown: impl Future<Output = ()>,
    grace: Duration,
) {
    let graceful = GracefulShutdown::new();
    let slots = Arc::new(tokio::sync::Semaphore::new(limits.max_connections.max(1)));
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout);
    let mut refused_logged = 0u64;
    tokio::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(v) => v,
                Err(e) => {
                    // Out of descriptors, most likely: let connections close first.
                    warn!("accepting an HTTP connection: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            let n = stats.refused.fetch_add(1, Ordering::Relaxed) + 1;
            // One line per power of two, not one per connection.
            if n.is_power_of_two() && n > refused_logged {
                refused_logged = n;
                warn!(peer = %peer, refused_total = n, max_connections = limits.max_connections, "HTTP connection refused: too many open");
            }
            drop(stream);
            continue;
        };
        stats.accepted.fetch_add(1, Ordering::Relaxed);
        let _ = stream.set_nodelay(true);
        let app = app.clone();
        let service =
            hyper::service::service_fn(move |mut req: hyper::Request<hyper::body::Incoming>| {
                req.extensions_mut().insert(super::Peer(peer));
                tower::ServiceExt::oneshot(app.clone(), req)
            });
        let conn = http.serve_connection(TokioIo::new(stream), service);
        let conn = graceful.watch(conn);
        let stats = stats.clone();
        stats.open.fetch_add(1, Ordering::Relaxed);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                debug!(peer = %peer, "HTTP connection: {e}");
            }
            stats.open.fetch_sub(1, Ordering::Relaxed);
            drop(slot);
        });
    }
    drop(listener);
    tokio::select! {
        () = graceful.shutdown() => {}
        () = tokio::time::sleep(grace) => {
            warn!(
                open = stats.open.load(Ordering::Relaxed),
                grace_ms = grace.as_millis() as u64,
                "HTTP connections still open at the end of the grace period: closing them"
            );
        }
    }
}
