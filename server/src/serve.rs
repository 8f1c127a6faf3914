//! `mluas-server serve`: starts the real-time loop and the services around it, logs what happens,
//! and stops everything cleanly.
//!
//! Start order: the configuration is validated; the loop thread starts; then the services, each
//! bound before the next starts, so that a port that cannot be had fails the start with its
//! setting named: the HTTP listener is bound, MAVLink starts (UDP, TCP), then Zenoh, then HTTP
//! serves (with every service's metrics registered), then the logger. If a service cannot start,
//! those already started stop with the loop. Stop order (on SIGINT/SIGTERM or
//! [`Server::shutdown`]): cancel the services' token (event streams end, the listener stops
//! accepting and drains within [`DRAIN_TIMEOUT`]), close Zenoh and MAVLink, then stop the loop and
//! log its final state.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use mluas_protocol::streams::BusEvent;

use crate::config::Config;
use crate::foxglove_view::{self, FoxgloveView};
use crate::http::{self, server::HttpStats};
use crate::lockstep_udp::LockstepUdp;
use crate::mavlink::Mavlink;
use crate::metrics::Metrics;
use crate::realtime::{self, Handle, Heard, Listener, LoopConfig, LoopThread, Transports};
use crate::recording::{RecordCollector, Recorder};
use crate::snapshot::Snapshot;
use crate::streams::Streams;
use crate::supervise::Supervisor;

/// Longest the HTTP server may take to finish its requests at shutdown.
pub const DRAIN_TIMEOUT: Duration = Duration::from_millis(500);

/// The services of `cfg` around the loop of `handle`, each bound before the next starts: the HTTP
/// listener, the recording (MAVLink records its frames in it), MAVLink, Zenoh, UDP lockstep, the Foxglove view, then HTTP serving (with every service's metrics) and the
/// logger.
async fn start_services(
    cfg: &Config,
    handle: &Handle,
    supervisor: &Supervisor,
    transports: &Arc<Transports>,
) -> anyhow::Result<Services> {
    let listener = tokio::net::TcpListener::bind(cfg.http.listen)
        .await
        .map_err(|e| anyhow::anyhow!("http.listen: cannot listen on {}: {e}", cfg.http.listen))?;
    let http_addr = listener.local_addr()?;
    let mut metrics = Metrics::new(handle.clone());
    metrics.register(supervisor.collector());
    let f_max = cfg.scenario.allocation.f_max;
    let recorder = match &cfg.record.path {
        Some(path) => {
            let setup = mluas_record::Setup::new(&cfg.scenario).scene_rate(Some(cfg.record.scene_rate));
            let rec = Recorder::create(&cfg.record, path, setup)?;
            metrics.register(Box::new(RecordCollector(rec.stats.clone())));
            let (r, h, stop) = (rec.clone(), handle.clone(), supervisor.shutdown().clone());
            supervisor.spawn("record", move || crate::recording::feed(r.clone(), h.clone(), stop.clone()));
            Some(rec)
        }
        None => None,
    };
    let mavlink = if cfg.mavlink.enabled {
        let rec = recorder.clone();
        Some(
            Mavlink::start(&cfg.mavlink, handle.clone(), f_max, cfg.access, rec, &mut metrics, supervisor)
                .await?,
        )
    } else {
        None
    };
    let streams = if cfg.zenoh.enabled {
        Some(Streams::start(&cfg.zenoh, handle.clone(), transports.clone(), &mut metrics, supervisor).await?)
    } else {
        None
    };
    let lockstep_udp = if cfg.lockstep.udp {
        Some(LockstepUdp::start(&cfg.lockstep, handle.clone(), transports, &mut metrics, supervisor)?)
    } else {
        None
    };
    let foxglove = match cfg.foxglove.listen {
        Some(listen) => {
            // The view samples at its own rate (`foxglove.rate`): each sample drawn.
            let setup = mluas_record::Setup::new(&cfg.scenario).scene_rate(None);
            let access = foxglove_view::Access {
                protected: cfg.access.protected(),
                token: cfg.http.api_token.as_deref().map(http::token_digest),
            };
            Some(
                FoxgloveView::start(&cfg.foxglove, listen, setup, access, handle, &mut metrics, supervisor)
                    .await?,
            )
        }
        None => None,
    };
    let stats = Arc::new(HttpStats::default());
    metrics.register(Box::new(HttpCollector(stats.clone())));
    let router = crate::http::router(handle.clone(), &cfg.http, supervisor.clone(), Arc::new(metrics))
        .layer(http::server::catch_panic(stats.panics.clone()));
    let limits = http::server::Limits::of(&cfg.http);
    let listener = Arc::new(listener);
    let shutdown = supervisor.shutdown().clone();
    supervisor.spawn("http.accept", move || {
        let (l, r, s, stop) = (listener.clone(), router.clone(), stats.clone(), shutdown.clone());
        http::server::serve(l, r, limits, s, stop, DRAIN_TIMEOUT)
    });
    let (h, stop) = (handle.clone(), supervisor.shutdown().clone());
    supervisor.spawn("logger", move || log_notices(h.clone(), stop.clone()));
    Ok(Services { http_addr, mavlink, streams, lockstep_udp, recorder, foxglove })
}

/// The services started around the loop.
struct Services {
    http_addr: SocketAddr,
    mavlink: Option<Mavlink>,
    streams: Option<Streams>,
    lockstep_udp: Option<LockstepUdp>,
    recorder: Option<Arc<Recorder>>,
    foxglove: Option<FoxgloveView>,
}

/// Why `serve` stopped without being asked to: the simulation loop's thread ended. This is the one
/// fatal failure (services are restarted by their supervisor; the loop cannot be without losing
/// the run). `mluas-server serve` then exits with status 1.
#[derive(Debug, thiserror::Error)]
#[error("the simulation loop stopped unexpectedly (it panicked, see the log); the server shut down")]
pub struct LoopDied;

/// A running server.
pub struct Server {
    http_addr: SocketAddr,
    handle: Handle,
    supervisor: Supervisor,
    thread: LoopThread,
    fatal: CancellationToken,
    streams: Option<Streams>,
    mavlink: Option<Mavlink>,
    lockstep_udp: Option<LockstepUdp>,
    recorder: Option<Arc<Recorder>>,
    foxglove: Option<FoxgloveView>,
    zenoh_listen: Vec<String>,
}

impl Server {
    /// Starts the loop and the services of `cfg`. Must be called inside a multi-thread tokio
    /// runtime.
    pub async fn start(mut cfg: Config) -> anyhow::Result<Self> {
        for warning in cfg.resolve_secrets()? {
            tracing::warn!("{warning}");
        }
        let transports = Arc::new(Transports::default());
        let lockstep = cfg.lockstep_transport().then(|| realtime::LockstepLink {
            transports: transports.clone(),
            timeout: Duration::from_secs_f64(cfg.lockstep.timeout),
            spin: Duration::from_secs_f64(cfg.lockstep.spin),
        });
        let (handle, thread) = realtime::spawn(LoopConfig {
            scenario: cfg.scenario.clone(),
            length: cfg.serve.length()?,
            pace: realtime::Pace::of(&cfg.serve)?,
            start_paused: cfg.serve.paused,
            queue: cfg.serve.command_queue,
            lockstep,
        })?;
        let supervisor = Supervisor::new(CancellationToken::new());
        // The services, in order; if one cannot start, those started stop with the loop (the
        // thread stops when dropped).
        let services = start_services(&cfg, &handle, &supervisor, &transports);
        let Services { http_addr, mavlink, streams, lockstep_udp, recorder, foxglove } = match services.await
        {
            Ok(s) => s,
            Err(e) => {
                supervisor.shutdown().cancel();
                return Err(e);
            }
        };
        let fatal = CancellationToken::new();
        let (h, f, stop) = (handle.clone(), fatal.clone(), supervisor.shutdown().clone());
        supervisor.spawn("loop.watchdog", move || watch_loop(h.clone(), f.clone(), stop.clone()));
        let m = handle.snapshot().mission;
        tracing::info!(
            http = %http_addr,
            controller = m.controller.name(),
            object_x = m.mission.object.x,
            object_z = m.mission.object.z,
            cruise_speed = m.mission.cruise_speed,
            altitude = m.mission.altitude,
            "serving"
        );
        Ok(Self {
            http_addr,
            handle,
            supervisor,
            thread,
            fatal,
            streams,
            mavlink,
            lockstep_udp,
            recorder,
            foxglove,
            zenoh_listen: cfg.zenoh.listen.clone(),
        })
    }

    /// Cancelled when the simulation loop has died: the server can only shut down.
    pub fn fatal(&self) -> &CancellationToken {
        &self.fatal
    }

    /// Stops the simulation loop and leaves the services running (health then reports the loop
    /// stopped, and the watchdog ends the server as for a loop that died).
    pub fn stop_loop(&self) {
        self.thread.request_stop();
    }

    /// Where the HTTP API listens.
    pub fn http_addr(&self) -> SocketAddr {
        self.http_addr
    }

    /// The Zenoh endpoints listened on (empty when Zenoh is off).
    pub fn zenoh_listen(&self) -> &[String] {
        if self.streams.is_some() { &self.zenoh_listen } else { &[] }
    }

    /// The MAVLink UDP address (`None` when MAVLink is off).
    pub fn mavlink_addr(&self) -> Option<std::net::SocketAddr> {
        self.mavlink.as_ref().map(Mavlink::local_addr)
    }

    /// The UDP lockstep address (`None` when it is off).
    pub fn lockstep_udp_addr(&self) -> Option<SocketAddr> {
        self.lockstep_udp.as_ref().map(LockstepUdp::local_addr)
    }

    /// Where the live Foxglove view listens (`None` when it is off).
    pub fn foxglove_addr(&self) -> Option<SocketAddr> {
        self.foxglove.as_ref().map(FoxgloveView::local_addr)
    }

    /// The MAVLink TCP listening addresses.
    pub fn mavlink_tcp_addrs(&self) -> &[std::net::SocketAddr] {
        self.mavlink.as_ref().map_or(&[], Mavlink::tcp_addrs)
    }

    /// The loop's handle.
    pub fn handle(&self) -> &Handle {
        &self.handle
    }

    /// Stops the services, then the loop; returns the final snapshot.
    pub async fn shutdown(self) -> Arc<Snapshot> {
        self.supervisor.shutdown().cancel();
        self.supervisor.join(DRAIN_TIMEOUT * 2).await;
        if let Some(streams) = self.streams {
            streams.close().await;
        }
        if let Some(m) = self.mavlink {
            m.close();
        }
        if let Some(r) = self.recorder {
            r.close();
        }
        if let Some(f) = self.foxglove {
            f.close().await;
        }
        let thread = self.thread;
        let last = tokio::task::spawn_blocking(move || thread.stop()).await.expect("join the loop thread");
        let s = last.to_state();
        tracing::info!(
            run = s.run,
            sim_time = s.sim_time,
            steps = s.loop_stats.steps,
            mode = ?s.mode,
            phase = s.phase.name(),
            exit = s.exit_status.as_ref().map(mluas_protocol::ExitStatus::name).unwrap_or("none"),
            x = s.chain.position.x,
            z = s.chain.position.z,
            real_time_factor = s.loop_stats.real_time_factor_total,
            lateness_p99_us = s.loop_stats.lateness.p99_us,
            overruns = s.loop_stats.overruns,
            "stopped"
        );
        last
    }
}

/// Ends the server when the simulation loop's thread has ended while the server was not shutting
/// down (the fatal failure): logs it and cancels `fatal`.
async fn watch_loop(handle: Handle, fatal: CancellationToken, shutdown: CancellationToken) {
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = shutdown.cancelled() => return,
        }
        if handle.liveness().finished {
            tracing::error!("the simulation loop has stopped: shutting the server down");
            fatal.cancel();
            return shutdown.cancelled().await; // done: not to be restarted before the shutdown
        }
    }
}

/// The HTTP listener's metric source.
#[derive(Debug)]
struct HttpCollector(Arc<HttpStats>);

impl prometheus_client::collector::Collector for HttpCollector {
    fn encode(&self, mut e: prometheus_client::encoding::DescriptorEncoder) -> std::fmt::Result {
        use std::sync::atomic::Ordering::Relaxed;
        let s = &self.0;
        crate::metrics::gauge(
            &mut e,
            "http_connections",
            "HTTP connections open",
            None,
            s.open.load(Relaxed) as f64,
        )?;
        crate::metrics::counter(
            &mut e,
            "http_connections_refused",
            "HTTP connections refused: max_connections open",
            s.refused.load(Relaxed),
        )?;
        crate::metrics::counter(
            &mut e,
            "http_connections_evicted",
            "HTTP connections closed before their first request to make room for a new one",
            s.evicted.load(Relaxed),
        )?;
        crate::metrics::counter(
            &mut e,
            "http_header_timeouts",
            "HTTP connections closed by the header-read or idle timeout",
            s.timed_out.load(Relaxed),
        )?;
        crate::metrics::counter(
            &mut e,
            "http_handler_panics",
            "HTTP handlers that panicked (answered 500)",
            s.panics.load(Relaxed),
        )
    }
}

/// One log line per mission, phase change, pick, miss and exit status.
async fn log_notices(handle: Handle, shutdown: CancellationToken) {
    let mut notices = handle.notices(&shutdown, Listener::Logger);
    while let Some(heard) = notices.next().await {
        match heard {
            Heard::Notice(BusEvent::Mission { mission: m }) => tracing::info!(
                run = m.run,
                start = ?m.start,
                controller = m.controller.name(),
                object_x = m.mission.object.x,
                object_z = m.mission.object.z,
                cruise_speed = m.mission.cruise_speed,
                altitude = m.mission.altitude,
                grasp_time = m.grasp_time,
                "mission"
            ),
            Heard::Notice(BusEvent::Failsafe { run, active, sim_time, reason }) => {
                tracing::warn!(run, active, sim_time, %reason, "lockstep failsafe");
            }
            Heard::Notice(BusEvent::Run { run, event }) => {
                let detail = serde_json::to_string(&event).unwrap_or_default();
                tracing::info!(run, kind = event.kind(), %detail, "event");
            }
            Heard::Lagged(k) => tracing::warn!(missed = k, "the logger fell behind the event stream"),
        }
    }
}

/// Runs `cfg` until SIGINT or SIGTERM (or the loop dies: [`LoopDied`]); prints one JSON line on
/// stdout once serving.
pub async fn run_until_signal(cfg: Config) -> anyhow::Result<()> {
    let server = Server::start(cfg).await?;
    let mut ready = serde_json::json!({
        "event": "ready",
        "http": format!("http://{}", server.http_addr()),
        "zenoh": server.zenoh_listen(),
        "mavlink": server.mavlink_addr().map(|a| format!("udp://{a}")),
        "mavlink_tcp": server.mavlink_tcp_addrs().iter().map(|a| format!("tcp://{a}")).collect::<Vec<_>>(),
        "lockstep_udp": server.lockstep_udp_addr().map(|a| format!("udp://{a}")),
    });
    if let Some(a) = server.foxglove_addr() {
        ready["foxglove"] = format!("ws://{a}").into(); // only when on: the line `serve` prints by default stays
    }
    println!("{ready}");
    let fatal = server.fatal().clone();
    tokio::select! {
        () = wait_for_signal() => tracing::info!("signal received, stopping"),
        () = fatal.cancelled() => {}
    }
    server.shutdown().await;
    if fatal.is_cancelled() { Err(LoopDied.into()) } else { Ok(()) }
}

/// Returns at SIGINT or SIGTERM.
pub(crate) async fn wait_for_signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
    }
}
