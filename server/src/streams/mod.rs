//! The Zenoh service: the session and its liveliness token (here), and one task per role, each
//! supervised: [`telemetry`] (the streams), [`events`] (the loop's notices), [`queryables`] (state,
//! mission, faults, wind, target), [`target`] (a tracker's estimates) and [`lockstep`] (the
//! external controller's transport). Keys and payloads are documented in `mluas_protocol::streams`.
//!
//! **Owns:** the Zenoh session and everything declared on it. **Must not touch:** the simulation
//! (it reads snapshots, hears notices and hands commands over) or another interface.
//!
//! Telemetry publishers drop on congestion and keep their latest sample for late joiners (zenoh-ext
//! advanced publishers with a one-sample cache); events block rather than drop; lockstep requests,
//! published from the loop's own thread, drop (the failsafe re-sends them). Telemetry is published at `zenoh.telemetry_rate` from the loop's snapshots, only when the
//! simulation has stepped, so sim time increases along every stream. Nothing here can block the
//! loop: it reads snapshots and hands commands over with `try_send`.

mod events;
mod lockstep;
mod queryables;
mod target;
mod telemetry;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use mluas_protocol::streams::Keys;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;
use serde::Serialize;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::config::{ZenohConfig, session_config};
use crate::metrics::{Metrics, counter};
use crate::realtime::{Handle, Transports};
use crate::supervise::Supervisor;

/// Longest the session may take to close at shutdown.
const CLOSE_TIMEOUT: Duration = Duration::from_millis(500);

/// The running Zenoh service.
pub struct Streams {
    session: Session,
    token: zenoh::liveliness::LivelinessToken,
}

/// The service's counters.
#[derive(Debug, Default)]
pub(crate) struct ZenohStats {
    /// Payloads that could not be read (bad JSON, wrong shape), dropped.
    rejected: AtomicU64,
    /// Telemetry and event puts that failed.
    put_errors: AtomicU64,
}

impl ZenohStats {
    /// Counts a payload that could not be read or was refused.
    fn rejected(&self) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a failed put, logging the first and every thousandth.
    fn put_failed(&self, what: &str, e: &zenoh::Error) {
        let n = self.put_errors.fetch_add(1, Ordering::Relaxed);
        if n.is_multiple_of(1000) {
            tracing::warn!(error = %e, failed = n + 1, "zenoh: {what} not published");
        }
    }
}

fn json<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

impl Streams {
    /// Opens the session and starts every stream, queryable and the lockstep link (attached to
    /// `transports`); its counters go to `metrics`.
    pub async fn start(
        cfg: &ZenohConfig,
        handle: Handle,
        transports: Arc<Transports>,
        metrics: &mut Metrics,
        supervisor: &Supervisor,
    ) -> anyhow::Result<Self> {
        let session = zenoh::open(session_config(cfg)?).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        let keys = Keys::new(&cfg.chain);
        let stats = Arc::new(ZenohStats::default());
        metrics.register(Box::new(ZenohCollector(stats.clone())));
        let period = Duration::try_from_secs_f64(1.0 / cfg.telemetry_rate)
            .map_err(|_| anyhow::anyhow!("zenoh.telemetry_rate: must be positive"))?;
        let token = session
            .liveliness()
            .declare_token(keys.alive())
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        let stop = supervisor.shutdown().clone();
        let ctx = Ctx { session: session.clone(), keys, handle, stats, shutdown: stop };
        let c = ctx.clone();
        supervisor.spawn("zenoh.telemetry", move || telemetry::run(c.clone(), period));
        let c = ctx.clone();
        supervisor.spawn("zenoh.events", move || events::run(c.clone()));
        let c = ctx.clone();
        supervisor.spawn("zenoh.queryables", move || queryables::run(c.clone()));
        let c = ctx.clone();
        supervisor.spawn("zenoh.target", move || target::run(c.clone()));
        supervisor.spawn("zenoh.lockstep", move || lockstep::run(ctx.clone(), transports.clone()));
        tracing::info!(chain = %cfg.chain, mode = %cfg.mode, listen = ?cfg.listen, connect = ?cfg.connect, "zenoh session open");
        Ok(Self { session, token })
    }

    /// Undeclares the liveliness token and closes the session (the tasks have stopped with the
    /// supervisor).
    pub async fn close(self) {
        let _ = tokio::time::timeout(CLOSE_TIMEOUT, self.token.undeclare()).await;
        if tokio::time::timeout(CLOSE_TIMEOUT, self.session.close()).await.is_err() {
            tracing::warn!("the zenoh session did not close within {CLOSE_TIMEOUT:?}");
        }
    }
}

/// What every task of the service shares.
#[derive(Clone)]
pub(crate) struct Ctx {
    session: Session,
    keys: Keys,
    handle: Handle,
    stats: Arc<ZenohStats>,
    shutdown: CancellationToken,
}

/// The Zenoh service's metric source.
#[derive(Debug)]
struct ZenohCollector(Arc<ZenohStats>);

impl Collector for ZenohCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let s = &self.0;
        counter(
            &mut e,
            "zenoh_rejected",
            "Zenoh payloads dropped: bad JSON or wrong shape",
            s.rejected.load(Ordering::Relaxed),
        )?;
        counter(
            &mut e,
            "zenoh_put_errors",
            "Zenoh telemetry, event and request puts that failed",
            s.put_errors.load(Ordering::Relaxed),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    //! A real loop (paused, built-in control) and a Zenoh session of the tests' own that reaches
    //! no other (no listener, no scouting): what a task declares, the test's subscriber hears.
    use super::*;
    use crate::realtime::LoopThread;

    /// The loop and a context on an isolated session (keep the thread: dropping it stops the loop).
    pub(crate) async fn rig(lockstep: Option<crate::realtime::LockstepLink>) -> (Ctx, LoopThread) {
        let (handle, thread) = crate::realtime::paused_loop(lockstep);
        let zenoh = ZenohConfig { listen: Vec::new(), ..ZenohConfig::default() };
        let session = zenoh::open(session_config(&zenoh).unwrap()).await.unwrap();
        let ctx = Ctx {
            session,
            keys: Keys::new("unit"),
            handle,
            stats: Arc::default(),
            shutdown: CancellationToken::new(),
        };
        (ctx, thread)
    }

    #[test]
    fn failed_puts_and_rejections_are_counted() {
        let s = ZenohStats::default();
        s.rejected();
        s.rejected();
        assert_eq!(s.rejected.load(Ordering::Relaxed), 2);
        let e: zenoh::Error = "no route".into();
        s.put_failed("telemetry", &e);
        assert_eq!(s.put_errors.load(Ordering::Relaxed), 1);
    }
}
