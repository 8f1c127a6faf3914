//! The Zenoh service: telemetry streams, events, the state and mission queryables, the liveliness
//! token, and the lockstep link to external controllers. Keys and payloads are documented in
//! `mluas_protocol::streams`.
//!
//! **Owns:** the Zenoh session and everything declared on it. **Must not touch:** the simulation
//! (it reads snapshots, hears notices and hands commands over) or another interface.
//!
//! Telemetry publishers drop on congestion and keep their latest sample for late joiners (zenoh-ext
//! advanced publishers with a one-sample cache); events and lockstep requests block rather than
//! drop. Telemetry is published at `zenoh.telemetry_rate` from the loop's snapshots, only when the
//! simulation has stepped, so sim time increases along every stream. Nothing here can block the
//! loop: it reads snapshots and hands commands over with `try_send`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use mluas_protocol::MissionRequest;
use mluas_protocol::api::FaultsCleared;
use mluas_protocol::disturbance::{Fault, FaultPhase, WindConfig};
use mluas_protocol::mission::TargetEstimate;
use mluas_protocol::streams::{
    ChainTelemetry, ControlCommand, ControlRequest, Keys, MAX_CONTROLLER_NAME, MavTelemetry,
    PayloadTelemetry, SimClock,
};
use serde::Serialize;
use tokio::sync::mpsc::Receiver;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig};

use mluas_protocol::state::State;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;

use crate::config::{ZenohConfig, session_config};
use crate::metrics::{Metrics, counter};
use crate::problem::{ApiError, parse_json};
use crate::realtime::{Command, FaultFilter, Handle, Heard, Listener};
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
struct ZenohStats {
    /// Payloads that could not be read (bad JSON, wrong shape), dropped.
    rejected: AtomicU64,
    /// Telemetry and event puts that failed.
    put_errors: AtomicU64,
}

impl ZenohStats {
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

async fn telemetry_publisher(session: &Session, key: String) -> zenoh::Result<AdvancedPublisher<'_>> {
    session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .cache(CacheConfig::default().max_samples(1))
        .publisher_detection()
        .await
}

impl Streams {
    /// Opens the session and starts every stream, queryable and the lockstep link; its counters
    /// go to `metrics`.
    pub async fn start(
        cfg: &ZenohConfig,
        handle: Handle,
        requests: Receiver<ControlRequest>,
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
        supervisor.spawn("zenoh.telemetry", move || telemetry(c.clone(), period));
        let c = ctx.clone();
        supervisor.spawn("zenoh.events", move || events(c.clone()));
        let c = ctx.clone();
        supervisor.spawn("zenoh.queryables", move || queryables(c.clone()));
        let c = ctx.clone();
        supervisor.spawn("zenoh.target", move || target_estimates(c.clone()));
        // The receiver outlives a restart of the task that reads it.
        let requests = Arc::new(tokio::sync::Mutex::new(requests));
        supervisor.spawn("zenoh.lockstep", move || lockstep(ctx.clone(), requests.clone()));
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
struct Ctx {
    session: Session,
    keys: Keys,
    handle: Handle,
    stats: Arc<ZenohStats>,
    shutdown: CancellationToken,
}

/// Per-stream publication counters.
#[derive(Default)]
struct Seqs {
    mav: [u64; 4],
    chain: u64,
    payload: [u64; 3],
    clock: u64,
}

/// The telemetry streams at `period`, from the snapshots, only when the simulation has stepped. A
/// put that fails is counted and the stream goes on; failing to declare the publishers ends the
/// task (its supervisor restarts it).
async fn telemetry(c: Ctx, period: Duration) {
    let declared: zenoh::Result<_> = async {
        let mut mavs = Vec::new();
        for i in 1..=4 {
            mavs.push(telemetry_publisher(&c.session, c.keys.mav_telemetry(i)).await?);
        }
        let chain = telemetry_publisher(&c.session, c.keys.chain_state()).await?;
        let mut payloads = Vec::new();
        for j in 1..=3 {
            payloads.push(telemetry_publisher(&c.session, c.keys.payload_state(j)).await?);
        }
        let clock = telemetry_publisher(&c.session, c.keys.clock()).await?;
        Ok((mavs, chain, payloads, clock))
    }
    .await;
    let (mavs, chain, payloads, clock) = match declared {
        Ok(p) => p,
        Err(e) => return tracing::error!(error = %e, "zenoh telemetry publishers"),
    };
    let put = |r: zenoh::Result<()>| {
        if let Err(e) = r {
            c.stats.put_failed("telemetry", &e);
        }
    };
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seq = Seqs::default();
    let mut last = (0, u64::MAX);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = c.shutdown.cancelled() => return,
        }
        let snap = c.handle.snapshot();
        if (snap.run, snap.steps) == last {
            continue; // not stepped since: nothing new
        }
        last = (snap.run, snap.steps);
        let s = snap.to_state();
        for (i, p) in mavs.iter().enumerate() {
            seq.mav[i] += 1;
            put(p.put(json(&mav_telemetry(&s, i, seq.mav[i]))).await);
        }
        seq.chain += 1;
        put(chain.put(json(&chain_telemetry(&s, seq.chain))).await);
        for (j, p) in payloads.iter().enumerate() {
            seq.payload[j] += 1;
            put(p.put(json(&payload_telemetry(&s, j, seq.payload[j]))).await);
        }
        seq.clock += 1;
        put(clock.put(json(&sim_clock(&s, seq.clock))).await);
    }
}

/// MAV `i` (0-based) of state `s`.
fn mav_telemetry(s: &State, i: usize, seq: u64) -> MavTelemetry {
    MavTelemetry { sim_time: s.sim_time, wall_clock: s.wall_clock, seq, run: s.run, mav: s.mavs[i] }
}

fn chain_telemetry(s: &State, seq: u64) -> ChainTelemetry {
    ChainTelemetry {
        sim_time: s.sim_time,
        seq,
        run: s.run,
        phase: s.phase,
        chain: s.chain,
        reference: s.reference,
        tracking_error: s.tracking_error,
        control: s.control,
        wind: s.wind.velocity,
        active_faults: s.faults.iter().filter(|f| f.phase == FaultPhase::Active).count(),
    }
}

fn payload_telemetry(s: &State, j: usize, seq: u64) -> PayloadTelemetry {
    PayloadTelemetry { sim_time: s.sim_time, seq, run: s.run, payload: s.payloads[j] }
}

fn sim_clock(s: &State, seq: u64) -> SimClock {
    SimClock {
        sim_time: s.sim_time,
        seq,
        run: s.run,
        steps: s.steps,
        mode: s.mode,
        real_time_factor: s.real_time_factor,
    }
}

/// Every notice of the loop on the `events` key: published with blocking congestion control (a
/// slow subscriber slows this task, never the loop); notices this task misses by falling 1024
/// behind the loop are counted (`mluas_notices_missed_total{listener="zenoh"}`).
async fn events(c: Ctx) {
    let publisher = c
        .session
        .declare_publisher(c.keys.events())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .cache(CacheConfig::default().max_samples(16))
        .publisher_detection()
        .await;
    let publisher = match publisher {
        Ok(p) => p,
        Err(e) => return tracing::error!(error = %e, "zenoh events publisher"),
    };
    let mut notices = c.handle.notices(&c.shutdown, Listener::Zenoh);
    while let Some(heard) = notices.next().await {
        match heard {
            Heard::Notice(n) => {
                if let Err(e) = publisher.put(json(&n)).await {
                    c.stats.put_failed("event", &e);
                }
            }
            Heard::Lagged(k) => tracing::warn!(missed = k, "zenoh events fell behind"),
        }
    }
}

/// The queryables: `state`, `mission`, `faults`, `faults/clear`, `wind` and `target`. A query without a
/// payload reads; one with a payload asks for the change exactly as the HTTP API's route does, and
/// a refusal is an error reply carrying the problem.
async fn queryables(c: Ctx) {
    let keys = [
        c.keys.state(),
        c.keys.mission(),
        c.keys.faults(),
        c.keys.faults_clear(),
        c.keys.wind(),
        c.keys.target(),
    ];
    let mut declared = Vec::with_capacity(keys.len());
    for key in keys {
        match c.session.declare_queryable(key).await {
            Ok(q) => declared.push(q),
            Err(e) => return tracing::error!(error = %e, "zenoh queryables"),
        }
    }
    let [state_q, mission_q, faults_q, clear_q, wind_q, target_q] =
        <[_; 6]>::try_from(declared).expect("six declared");
    loop {
        let (q, topic) = tokio::select! {
            q = state_q.recv_async() => (q, Topic::State),
            q = mission_q.recv_async() => (q, Topic::Mission),
            q = faults_q.recv_async() => (q, Topic::Faults),
            q = clear_q.recv_async() => (q, Topic::ClearFaults),
            q = wind_q.recv_async() => (q, Topic::Wind),
            q = target_q.recv_async() => (q, Topic::Target),
            () = c.shutdown.cancelled() => return,
        };
        let Ok(q) = q else { return };
        let payload = q.payload().map(|p| p.to_bytes().into_owned());
        let answer = answer(&c.handle, topic, payload.as_deref()).await.map_err(|e| {
            c.stats.rejected.fetch_add(1, Ordering::Relaxed);
            json(&e.0)
        });
        let _ = match answer {
            Ok(body) => q.reply(q.key_expr().clone(), body).encoding(Encoding::APPLICATION_JSON).await,
            Err(problem) => q.reply_err(problem).encoding(Encoding::APPLICATION_JSON).await,
        };
    }
}

/// Estimates a tracker puts on `target/estimates`, taken as the `target` queryable takes one (a
/// put has no reply: a refusal's problem is put on `target/refused` and counted). The newest 8
/// wait; older ones are dropped, as a newer estimate supersedes them.
async fn target_estimates(c: Ctx) {
    let subscriber = c
        .session
        .declare_subscriber(c.keys.target_estimates())
        .with(zenoh::handlers::RingChannel::new(8))
        .await;
    let refused =
        c.session.declare_publisher(c.keys.target_refused()).encoding(Encoding::APPLICATION_JSON).await;
    let (subscriber, refused) = match (subscriber, refused) {
        (Ok(s), Ok(p)) => (s, p),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh target subscriber"),
    };
    loop {
        let sample = tokio::select! {
            s = subscriber.recv_async() => s,
            () = c.shutdown.cancelled() => return,
        };
        let Ok(sample) = sample else { return };
        let payload = sample.payload().to_bytes();
        if let Err(e) = answer(&c.handle, Topic::Target, Some(&payload)).await {
            c.stats.rejected.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(problem = %e.0.detail, "zenoh target estimate refused");
            if let Err(e) = refused.put(json(&e.0)).await {
                c.stats.put_failed("target/refused", &e);
            }
        }
    }
}

/// What a query asks about.
#[derive(Clone, Copy)]
enum Topic {
    State,
    Mission,
    Faults,
    ClearFaults,
    Wind,
    Target,
}

/// A clearing asked for over Zenoh: one fault, or all (no payload).
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClearRequest {
    id: u32,
}

/// The answer to a query on `topic` with `payload`: parsed and validated exactly as the HTTP
/// route's body.
async fn answer(handle: &Handle, topic: Topic, payload: Option<&[u8]>) -> Result<Vec<u8>, ApiError> {
    Ok(match (topic, payload) {
        (Topic::State, _) => json(&handle.snapshot().to_state()),
        (Topic::Mission, None) => json(&handle.snapshot().mission),
        (Topic::Mission, Some(p)) => {
            let req: MissionRequest = parse_json(p)?;
            json(&handle.request(|r| Command::Mission(Box::new(req), r)).await?)
        }
        (Topic::Faults, None) => json(&handle.snapshot().faults),
        (Topic::Faults, Some(p)) => {
            let fault: Fault = parse_json(p)?;
            json(&handle.request(|r| Command::InjectFault(fault, r)).await?)
        }
        (Topic::ClearFaults, p) => {
            let filter = match p {
                None => FaultFilter::All,
                Some(p) => FaultFilter::Id(parse_json::<ClearRequest>(p)?.id),
            };
            let cleared = handle.request(|r| Command::ClearFaults(filter, r)).await?;
            json(&FaultsCleared { cleared })
        }
        (Topic::Wind, None) => json(&handle.snapshot().to_state().wind),
        (Topic::Wind, Some(p)) => {
            let wind: WindConfig = parse_json(p)?;
            json(&handle.request(|r| Command::SetWind(wind, r)).await?)
        }
        (Topic::Target, None) => json(&handle.snapshot().target),
        (Topic::Target, Some(p)) => {
            let estimate: TargetEstimate = parse_json(p)?;
            json(&handle.request(|r| Command::Target(estimate, r)).await?)
        }
    })
}

/// The lockstep link: the loop's requests published, the controllers' answers put into the loop's
/// control slot.
async fn lockstep(c: Ctx, requests: Arc<tokio::sync::Mutex<Receiver<ControlRequest>>>) {
    let publisher = c
        .session
        .declare_publisher(c.keys.control_request())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let (handle, stats) = (c.handle.clone(), c.stats.clone());
    let commands = c
        .session
        .declare_subscriber(c.keys.control_command())
        .callback(move |sample| match parse_json::<ControlCommand>(&sample.payload().to_bytes()) {
            Ok(cmd) if cmd.controller.as_ref().is_some_and(|c| c.len() > MAX_CONTROLLER_NAME) => {
                stats.rejected.fetch_add(1, Ordering::Relaxed);
            }
            Ok(cmd) => {
                handle.send_control(cmd);
            }
            Err(e) => {
                stats.rejected.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(problem = %e.0.detail, "lockstep command dropped");
            }
        })
        .await;
    let (publisher, _commands) = match (publisher, commands) {
        (Ok(p), Ok(s)) => (p, s),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh lockstep link"),
    };
    let mut requests = requests.lock().await;
    loop {
        let req = tokio::select! {
            r = requests.recv() => r,
            () = c.shutdown.cancelled() => return,
        };
        let Some(req) = req else { return c.shutdown.cancelled().await };
        if let Err(e) = publisher.put(json(&req)).await {
            c.stats.put_failed("lockstep request", &e);
        }
    }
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
