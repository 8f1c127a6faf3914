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
use mluas_protocol::streams::{
    ChainTelemetry, ControlCommand, ControlRequest, Keys, MavTelemetry, PayloadTelemetry, SimClock,
};
use serde::Serialize;
use tokio::sync::mpsc::UnboundedReceiver;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig};

use mluas_protocol::state::State;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;

use crate::config::ZenohConfig;
use crate::metrics::{Metrics, counter};
use crate::problem::{ApiError, parse_json};
use crate::realtime::{Command, Handle, Heard};

/// Longest the session may take to close at shutdown.
const CLOSE_TIMEOUT: Duration = Duration::from_millis(500);

/// The Zenoh session configuration for `cfg`.
pub fn session_config(cfg: &ZenohConfig) -> anyhow::Result<zenoh::Config> {
    let mut c = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("zenoh.config_file: {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    for (key, value) in [
        ("mode", to_json5(&cfg.mode)),
        ("listen/endpoints", to_json5(&cfg.listen)),
        ("connect/endpoints", to_json5(&cfg.connect)),
        ("scouting/multicast/enabled", to_json5(&cfg.multicast_scouting)),
        // The advanced publishers' caches (late joiners) need timestamps.
        ("timestamping/enabled", to_json5(&true)),
    ] {
        c.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))?;
    }
    Ok(c)
}

/// A value as a JSON5 literal (JSON is JSON5).
fn to_json5<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The running Zenoh service.
pub struct Streams {
    session: Session,
    tasks: Vec<JoinHandle<()>>,
    /// Payloads that could not be read (bad JSON, wrong shape), dropped.
    pub rejected: Arc<AtomicU64>,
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
        requests: UnboundedReceiver<ControlRequest>,
        metrics: &mut Metrics,
        shutdown: CancellationToken,
    ) -> anyhow::Result<Self> {
        let session = zenoh::open(session_config(cfg)?).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        let keys = Keys::new(&cfg.chain);
        let rejected = Arc::new(AtomicU64::new(0));
        metrics.register(Box::new(ZenohCollector(rejected.clone())));
        let period = Duration::from_secs_f64(1.0 / cfg.telemetry_rate);
        let token = session
            .liveliness()
            .declare_token(keys.alive())
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        let (h, k, stop) = (&handle, &keys, &shutdown);
        let tasks = vec![
            tokio::spawn(telemetry(session.clone(), k.clone(), h.clone(), period, stop.clone())),
            tokio::spawn(events(session.clone(), k.clone(), h.clone(), stop.clone())),
            tokio::spawn(queryables(session.clone(), k.clone(), h.clone(), rejected.clone(), stop.clone())),
            tokio::spawn(lockstep(
                session.clone(),
                k.clone(),
                h.clone(),
                requests,
                rejected.clone(),
                stop.clone(),
            )),
            tokio::spawn(async move {
                shutdown.cancelled().await;
                let _ = token.undeclare().await;
            }),
        ];
        tracing::info!(chain = %cfg.chain, mode = %cfg.mode, listen = ?cfg.listen, connect = ?cfg.connect, "zenoh session open");
        Ok(Self { session, tasks, rejected })
    }

    /// Waits for the tasks (the shutdown token must be cancelled), then closes the session.
    pub async fn close(self) {
        for t in self.tasks {
            if tokio::time::timeout(CLOSE_TIMEOUT, t).await.is_err() {
                tracing::warn!("a zenoh task did not stop in time");
            }
        }
        if tokio::time::timeout(CLOSE_TIMEOUT, self.session.close()).await.is_err() {
            tracing::warn!("the zenoh session did not close within {CLOSE_TIMEOUT:?}");
        }
    }
}

/// Per-stream publication counters.
#[derive(Default)]
struct Seqs {
    mav: [u64; 4],
    chain: u64,
    payload: [u64; 3],
    clock: u64,
}

async fn telemetry(
    session: Session,
    keys: Keys,
    handle: Handle,
    period: Duration,
    shutdown: CancellationToken,
) {
    let result: zenoh::Result<()> = async {
        let mut mavs = Vec::new();
        for i in 1..=4 {
            mavs.push(telemetry_publisher(&session, keys.mav_telemetry(i)).await?);
        }
        let chain = telemetry_publisher(&session, keys.chain_state()).await?;
        let mut payloads = Vec::new();
        for j in 1..=3 {
            payloads.push(telemetry_publisher(&session, keys.payload_state(j)).await?);
        }
        let clock = telemetry_publisher(&session, keys.clock()).await?;
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut seq = Seqs::default();
        let mut last = (0, u64::MAX);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                () = shutdown.cancelled() => return Ok(()),
            }
            let snap = handle.snapshot();
            if (snap.run, snap.steps) == last {
                continue; // not stepped since: nothing new
            }
            last = (snap.run, snap.steps);
            let s = snap.to_state();
            for (i, p) in mavs.iter().enumerate() {
                seq.mav[i] += 1;
                p.put(json(&mav_telemetry(&s, i, seq.mav[i]))).await?;
            }
            seq.chain += 1;
            chain.put(json(&chain_telemetry(&s, seq.chain))).await?;
            for (j, p) in payloads.iter().enumerate() {
                seq.payload[j] += 1;
                p.put(json(&payload_telemetry(&s, j, seq.payload[j]))).await?;
            }
            seq.clock += 1;
            clock.put(json(&sim_clock(&s, seq.clock))).await?;
        }
    }
    .await;
    if let Err(e) = result {
        tracing::error!(error = %e, "zenoh telemetry stopped");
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

async fn events(session: Session, keys: Keys, handle: Handle, shutdown: CancellationToken) {
    let mut notices = handle.notices(&shutdown);
    let publisher = session
        .declare_publisher(keys.events())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .cache(CacheConfig::default().max_samples(16))
        .publisher_detection()
        .await;
    let publisher = match publisher {
        Ok(p) => p,
        Err(e) => return tracing::error!(error = %e, "zenoh events publisher"),
    };
    while let Some(heard) = notices.next().await {
        match heard {
            Heard::Notice(n) => {
                if let Err(e) = publisher.put(json(&n)).await {
                    tracing::warn!(error = %e, "zenoh event not published");
                }
            }
            Heard::Lagged(k) => tracing::warn!(missed = k, "zenoh events fell behind"),
        }
    }
}

async fn queryables(
    session: Session,
    keys: Keys,
    handle: Handle,
    rejected: Arc<AtomicU64>,
    shutdown: CancellationToken,
) {
    let (state_q, mission_q) = match (
        session.declare_queryable(keys.state()).await,
        session.declare_queryable(keys.mission()).await,
    ) {
        (Ok(s), Ok(m)) => (s, m),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh queryables"),
    };
    loop {
        tokio::select! {
            q = state_q.recv_async() => {
                let Ok(q) = q else { return };
                let body = json(&handle.snapshot().to_state());
                let _ = q.reply(q.key_expr().clone(), body).encoding(Encoding::APPLICATION_JSON).await;
            }
            q = mission_q.recv_async() => {
                let Ok(q) = q else { return };
                let answer = match q.payload() {
                    None => Ok(json(&handle.snapshot().mission)),
                    Some(p) => submit_mission(&handle, &p.to_bytes()).await.map_err(|e| {
                        rejected.fetch_add(1, Ordering::Relaxed);
                        json(&e.0)
                    }),
                };
                let _ = match answer {
                    Ok(body) => q.reply(q.key_expr().clone(), body).encoding(Encoding::APPLICATION_JSON).await,
                    Err(problem) => q.reply_err(problem).encoding(Encoding::APPLICATION_JSON).await,
                };
            }
            () = shutdown.cancelled() => return,
        }
    }
}

/// A mission submitted over Zenoh: parsed and validated exactly as `POST /api/v1/mission`.
async fn submit_mission(handle: &Handle, payload: &[u8]) -> Result<Vec<u8>, ApiError> {
    let req: MissionRequest = parse_json(payload)?;
    let accepted = handle.request(|r| Command::Mission(req, r)).await?;
    Ok(json(&accepted))
}

async fn lockstep(
    session: Session,
    keys: Keys,
    handle: Handle,
    mut requests: UnboundedReceiver<ControlRequest>,
    rejected: Arc<AtomicU64>,
    shutdown: CancellationToken,
) {
    let publisher = session
        .declare_publisher(keys.control_request())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let commands = session
        .declare_subscriber(keys.control_command())
        .callback(move |sample| match parse_json::<ControlCommand>(&sample.payload().to_bytes()) {
            Ok(cmd) => {
                let _ = handle.send_control(cmd);
            }
            Err(e) => {
                rejected.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(problem = %e.0.detail, "lockstep command dropped");
            }
        })
        .await;
    let (publisher, _commands) = match (publisher, commands) {
        (Ok(p), Ok(c)) => (p, c),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh lockstep link"),
    };
    loop {
        let req = tokio::select! {
            r = requests.recv() => r,
            () = shutdown.cancelled() => return,
        };
        let Some(req) = req else { return };
        if let Err(e) = publisher.put(json(&req)).await {
            tracing::warn!(error = %e, "lockstep request not published");
        }
    }
}

/// The Zenoh service's metric source.
#[derive(Debug)]
struct ZenohCollector(Arc<AtomicU64>);

impl Collector for ZenohCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let rejected = self.0.load(Ordering::Relaxed);
        counter(&mut e, "zenoh_rejected", "Zenoh payloads dropped: bad JSON or wrong shape", rejected)
    }
}
