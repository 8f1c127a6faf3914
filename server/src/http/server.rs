//! The HTTP listener: accepts connections, at most `http.max_connections` at once, serves each with
//! hyper as HTTP/1.1 with a header-read timeout that is also the idle timeout of a kept-alive
//! connection, and drains them at shutdown. When every slot is taken, the oldest connection that
//! has not sent a request yet is closed to make room ([`Idle`]): idle connections (a slowloris
//! client holding hundreds open) cannot lock others out. Only when every open connection has sent a
//! request is one more answered 503 with a problem and closed, refused at the door rather than
//! starving the loop's neighbours.
//! A handler that panics answers 500 with a problem ([`catch_panic`]); its connection and every
//! other one carry on.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use axum::Router;
use axum::extract::Request;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

use crate::problem::ApiError;

/// The listener's bounds.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections served at once.
    pub max_connections: usize,
    /// Longest a client may take to send a request's headers, and longest a kept-alive
    /// connection may sit idle.
    pub header_read_timeout: Duration,
}

impl Limits {
    /// `cfg`'s bounds.
    pub fn of(cfg: &crate::config::HttpConfig) -> Self {
        Self {
            max_connections: cfg.max_connections,
            header_read_timeout: Duration::from_secs_f64(cfg.header_read_timeout),
        }
    }
}

/// The listener's counters.
#[derive(Debug, Default)]
pub struct HttpStats {
    /// Connections open now.
    pub open: AtomicU64,
    /// Connections refused because `max_connections` were open.
    pub refused: AtomicU64,
    /// Connections closed for taking longer than the header-read timeout.
    pub timed_out: AtomicU64,
    /// Connections closed before their first request to make room for a new one.
    pub evicted: AtomicU64,
    /// Handlers that panicked (answered 500).
    pub panics: Arc<AtomicU64>,
}

/// Turns a handler's panic into a 500 problem, logged and counted.
pub fn catch_panic(
    panics: Arc<AtomicU64>,
) -> tower_http::catch_panic::CatchPanicLayer<
    impl Fn(Box<dyn std::any::Any + Send + 'static>) -> Response + Clone,
> {
    tower_http::catch_panic::CatchPanicLayer::custom(move |payload: Box<dyn std::any::Any + Send>| {
        panics.fetch_add(1, Ordering::Relaxed);
        let text = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        tracing::error!(panic = %text, "an HTTP handler panicked; answered 500");
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal error",
            "the server failed to handle this request (the failure is logged and counted)",
        )
        .into_response()
    })
}

/// The open connections that have not sent a request yet, oldest first: the ones closed to make
/// room when every slot is taken. At most `http.max_connections` entries (one per open connection).
#[derive(Default)]
struct Idle(std::sync::Mutex<std::collections::VecDeque<(u64, Arc<AtomicBool>, CancellationToken)>>);

impl Idle {
    fn lock(
        &self,
    ) -> std::sync::MutexGuard<'_, std::collections::VecDeque<(u64, Arc<AtomicBool>, CancellationToken)>>
    {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Closes the oldest connection that has not sent a request; whether there was one.
    fn evict_one(&self) -> bool {
        let mut open = self.lock();
        let Some(k) = open
            .iter()
            .position(|(_, requested, kill)| !requested.load(Ordering::Relaxed) && !kill.is_cancelled())
        else {
            return false;
        };
        let (_, _, kill) = open.remove(k).expect("found above");
        kill.cancel();
        true
    }

    fn forget(&self, id: u64) {
        self.lock().retain(|(k, _, _)| *k != id);
    }
}

/// How long a new connection waits for the slot an eviction frees.
const EVICTION_WAIT: Duration = Duration::from_millis(500);

/// Accepts and serves connections until `shutdown`, then drains them for at most `drain`.
pub async fn serve(
    listener: Arc<TcpListener>,
    router: Router,
    limits: Limits,
    stats: Arc<HttpStats>,
    shutdown: CancellationToken,
    drain: Duration,
) {
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    let idle = Arc::new(Idle::default());
    let graceful = GracefulShutdown::new();
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout).keep_alive(true);
    for id in 0u64.. {
        let (stream, _peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    // Out of file descriptors, say: wait, do not spin.
                    tracing::warn!(error = %e, "http: accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => break,
        };
        let io = TokioIo::new(stream);
        let slot = match slots.clone().try_acquire_owned() {
            Ok(slot) => Some(slot),
            Err(_) if idle.evict_one() => {
                stats.evicted.fetch_add(1, Ordering::Relaxed);
                tokio::time::timeout(EVICTION_WAIT, slots.clone().acquire_owned())
                    .await
                    .ok()
                    .and_then(Result::ok)
            }
            Err(_) => None,
        };
        let Some(slot) = slot else {
            stats.refused.fetch_add(1, Ordering::Relaxed);
            tokio::spawn(refuse(io, limits.max_connections));
            continue;
        };
        let (requested, kill) = (Arc::new(AtomicBool::new(false)), CancellationToken::new());
        idle.lock().push_back((id, requested.clone(), kill.clone()));
        let service = TowerToHyperService::new(router.clone().map_request(move |req: Request<Incoming>| {
            requested.store(true, Ordering::Relaxed);
            req.map(axum::body::Body::new)
        }));
        let conn = graceful.watch(builder.serve_connection(io, service));
        let (stats, idle) = (stats.clone(), idle.clone());
        stats.open.fetch_add(1, Ordering::Relaxed);
        tokio::spawn(async move {
            tokio::select! {
                r = conn => if let Err(e) = r && e.is_timeout() {
                    stats.timed_out.fetch_add(1, Ordering::Relaxed);
                },
                // Evicted: dropping the connection closes it.
                () = kill.cancelled() => {}
            }
            idle.forget(id);
            stats.open.fetch_sub(1, Ordering::Relaxed);
            drop(slot);
        });
    }
    if tokio::time::timeout(drain, graceful.shutdown()).await.is_err() {
        tracing::warn!("http connections still open after {drain:?}; closing");
    }
}

/// Answers one request on a connection over the limit with 503, and closes it.
async fn refuse(io: TokioIo<tokio::net::TcpStream>, max: usize) {
    let service = hyper::service::service_fn(move |_req: Request<Incoming>| async move {
        let mut p = ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too-many-connections",
            "Too many connections",
            format!("the server serves at most {max} connections at once; retry shortly"),
        );
        p.0.rule = Some(format!("at most {max} connections (http.max_connections)"));
        let mut r = p.into_response();
        r.headers_mut().insert(axum::http::header::RETRY_AFTER, axum::http::HeaderValue::from_static("1"));
        Ok::<_, Infallible>(r)
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(Duration::from_secs(1)).keep_alive(false);
    let _ = tokio::time::timeout(Duration::from_secs(2), builder.serve_connection(io, service)).await;
}
