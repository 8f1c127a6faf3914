//! `replay FILE.mcap`: a recording served to the dashboard ([`http`]: its API from the playhead)
//! and to Foxglove over its WebSocket protocol, one playhead for both ([`deck`]), with the
//! `PlaybackControl` capability (Foxglove's play, pause, speed and seek bar drive it) and the
//! `time` capability (the server's time is the playhead's). Every channel of the file is served as
//! recorded (topic, encoding, schema, bytes, log times), so any MCAP file replays, not only ours.
//!
//! A thread (the [`player`]) sends each message when the playhead reaches its log time. After a
//! seek, and to a client that subscribes, it sends what shows that moment first: each channel's
//! last message before it, and the swoop drawn with the last mission ([`Tape::latched`]). The SDK's
//! server listens on loopback behind the live view's door ([`crate::foxglove_view::door`]), so the
//! same `[foxglove]` bounds hold: at most `max_clients` connections, `handshake_timeout`, and
//! `backlog` messages queued per client (a slow client loses messages, never slows the others).
//! Anyone who can connect can pause or seek for everyone, as in Foxglove's own shared playback.

mod deck;
mod http;
mod player;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use foxglove::websocket::Capability;
use foxglove::{Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use mluas_record::playback::MAX_SPEED;
use mluas_record::{Moments, Playhead, Tape};
use tokio_util::sync::CancellationToken;

use crate::config::{FoxgloveConfig, HttpConfig};
use crate::foxglove_view::door;
use crate::supervise::Supervisor;
use deck::{Deck, Head};
use player::{Controls, player};

/// What `replay` is asked to do.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// The recording.
    pub file: PathBuf,
    /// Where Foxglove connects.
    pub listen: SocketAddr,
    /// Where the dashboard is served (none: Foxglove only).
    pub http: Option<SocketAddr>,
    /// × real time, in (0, 1000].
    pub speed: f64,
    /// Start paused at the first message.
    pub paused: bool,
    /// The connection bounds (`listen` and `rate` are not used).
    pub bounds: FoxgloveConfig,
}

impl ReplayConfig {
    /// Checks the speed and the bounds.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.speed.is_finite() && self.speed > 0.0 && self.speed <= MAX_SPEED,
            "--speed: must be in (0, {MAX_SPEED}] (got {})",
            self.speed
        );
        self.bounds.validate()
    }

    /// The dashboard's bounds: the live server's defaults.
    fn http_limits() -> HttpConfig {
        HttpConfig::default()
    }
}

/// The running replay.
pub struct Replay {
    addr: SocketAddr,
    dashboard: Option<SocketAddr>,
    deck: Arc<Deck>,
    player: Option<std::thread::JoinHandle<()>>,
    /// The door's and the dashboard's tasks.
    supervisor: Supervisor,
    _ctx: Arc<Context>,
}

impl Replay {
    /// Serves `tape` as `cfg` says. Must be called inside a tokio runtime.
    pub async fn start(cfg: &ReplayConfig, tape: Tape) -> anyhow::Result<Self> {
        cfg.validate()?;
        let front = tokio::net::TcpListener::bind(cfg.listen)
            .await
            .map_err(|e| anyhow::anyhow!("--foxglove: cannot listen on {}: {e}", cfg.listen))?;
        let addr = front.local_addr()?;
        let http = match cfg.http {
            Some(a) => Some(
                tokio::net::TcpListener::bind(a)
                    .await
                    .map_err(|e| anyhow::anyhow!("--http: cannot listen on {a}: {e}"))?,
            ),
            None => None,
        };
        let ctx = Context::new();
        let channels = channels(&ctx, &tape, cfg)?;
        let span = tape.span();
        let moments = Moments::of(&tape);
        if moments.is_none() && http.is_some() {
            tracing::warn!(file = %cfg.file.display(), "not an mluas recording (no /chain/state): Foxglove shows it, the dashboard cannot");
        }
        let head = Head {
            playhead: Playhead::new(span, cfg.speed, !cfg.paused, 0),
            next: 0,
            relatch_at: None,
            told_end: false,
            changed: false,
            seeks: 0,
        };
        let deck = Arc::new(Deck {
            tape,
            moments,
            channels,
            head: Mutex::new(head),
            wake: Condvar::new(),
            epoch: Instant::now(),
            stop: AtomicBool::new(false),
            server: Mutex::new(None),
        });
        let server = WebSocketServer::new()
            .name("mluas replay")
            .context(&ctx)
            .bind("127.0.0.1", 0)
            .capabilities([Capability::Time])
            .playback_time_range(span.0, span.1)
            .listener(Arc::new(Controls(deck.clone())))
            .message_backlog_size(cfg.bounds.backlog)
            .start()
            .await
            .map_err(|e| anyhow::anyhow!("replay: the WebSocket server did not start: {e}"))?;
        let inner = SocketAddr::from(([127, 0, 0, 1], server.port()));
        *deck.server.lock().map_err(|_| anyhow::anyhow!("replay: poisoned"))? = Some(server);
        let limits = door::Limits::of(&cfg.bounds);
        let supervisor = Supervisor::new(CancellationToken::new());
        let (front, stats, stop) =
            (Arc::new(front), Arc::new(door::DoorStats::default()), supervisor.shutdown().clone());
        supervisor.spawn("replay.accept", move || {
            door::serve(front.clone(), inner, limits, stats.clone(), stop.clone())
        });
        let dashboard = match http.filter(|_| deck.moments.is_some()) {
            Some(listener) => Some(serve_dashboard(listener, &deck, cfg, &supervisor)?),
            None => None,
        };
        let d = deck.clone();
        let player = std::thread::Builder::new().name("mluas-replay".into()).spawn(move || player(&d))?;
        Ok(Self { addr, dashboard, deck, player: Some(player), supervisor, _ctx: ctx })
    }

    /// Where the dashboard is (none when not asked for, or the file is not an mluas recording).
    pub fn dashboard_addr(&self) -> Option<SocketAddr> {
        self.dashboard
    }

    /// Where Foxglove connects.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The first and last log times, ns.
    pub fn span(&self) -> (u64, u64) {
        self.deck.tape.span()
    }

    /// The recording's messages and channels.
    pub fn size(&self) -> (usize, usize) {
        (self.deck.tape.messages.len(), self.deck.tape.tracks.len())
    }

    /// Stops the player, the door and the SDK's server (its clients are told and closed).
    pub async fn stop(mut self) {
        self.deck.stop.store(true, Relaxed);
        self.deck.wake.notify_one();
        if let Some(p) = self.player.take() {
            let _ = tokio::task::spawn_blocking(move || p.join()).await;
        }
        self.supervisor.shutdown().cancel();
        self.supervisor.join(Duration::from_secs(2)).await;
        let server = self.deck.server.lock().ok().and_then(|mut s| s.take());
        if let Some(done) = server.map(WebSocketServerHandle::stop) {
            done.wait().await;
        }
    }
}

/// A channel for each of the tape's tracks, as recorded.
fn channels(ctx: &Arc<Context>, tape: &Tape, cfg: &ReplayConfig) -> anyhow::Result<Vec<Arc<RawChannel>>> {
    tape.tracks
        .iter()
        .map(|t| {
            let b = ctx.channel_builder(&t.topic).message_encoding(&t.encoding);
            let b = match &t.schema {
                Some((name, encoding, data)) => b.schema(Schema::new(name, encoding, data.clone())),
                None => b,
            };
            b.build_raw().map_err(|e| anyhow::anyhow!("{}: channel {}: {e}", cfg.file.display(), t.topic))
        })
        .collect()
}

/// Serves the dashboard and its API from `deck` on `listener`, as a supervised task.
fn serve_dashboard(
    listener: tokio::net::TcpListener,
    deck: &Arc<Deck>,
    cfg: &ReplayConfig,
    supervisor: &Supervisor,
) -> anyhow::Result<SocketAddr> {
    let addr = listener.local_addr()?;
    let limits = ReplayConfig::http_limits();
    let stats = Arc::new(crate::http::server::HttpStats::default());
    let api = http::Api {
        deck: deck.clone(),
        file: cfg.file.display().to_string(),
        limits: limits.clone(),
        streams: Arc::default(),
        shutdown: supervisor.shutdown().clone(),
    };
    let router = http::router(api).layer(crate::http::server::catch_panic(stats.panics.clone()));
    let bounds = crate::http::server::Limits::of(&limits);
    let (listener, stop) = (Arc::new(listener), supervisor.shutdown().clone());
    supervisor.spawn("replay.http", move || {
        let (l, r, s, stop) = (listener.clone(), router.clone(), stats.clone(), stop.clone());
        crate::http::server::serve(l, r, bounds, s, stop, Duration::from_secs(1))
    });
    Ok(addr)
}

/// Reads `cfg.file`, serves it until SIGINT or SIGTERM; prints one JSON line on stdout once serving.
pub async fn run_until_signal(cfg: ReplayConfig) -> anyhow::Result<()> {
    cfg.validate()?;
    let file = cfg.file.clone();
    let tape = tokio::task::spawn_blocking(move || Tape::read(&file)).await??;
    if tape.torn {
        tracing::warn!(file = %cfg.file.display(), "the recording ends inside a record (its server was stopped hard): replaying what came before");
    }
    let replay = Replay::start(&cfg, tape).await?;
    let ((first, last), (messages, channels)) = (replay.span(), replay.size());
    let ready = serde_json::json!({
        "event": "ready",
        "replay": cfg.file.display().to_string(),
        "foxglove": format!("ws://{}", replay.local_addr()),
        "dashboard": replay.dashboard_addr().map(|a| format!("http://{a}/")),
        "start_ns": first,
        "end_ns": last,
        "messages": messages,
        "channels": channels,
    });
    println!("{ready}");
    crate::serve::wait_for_signal().await;
    replay.stop().await;
    Ok(())
}
