//! `replay FILE.mcap`: a recording served to Foxglove over its WebSocket protocol, with the
//! `PlaybackControl` capability (Foxglove's play, pause, speed and seek bar drive it) and the
//! `time` capability (the server's time is the playhead's). Every channel of the file is served as
//! recorded (topic, encoding, schema, bytes, log times), so any MCAP file replays, not only ours.
//!
//! A thread (the player) sends each message when the playhead reaches its log time. After a seek,
//! and to a client that subscribes, it sends what shows that moment first: each channel's last
//! message before it, and the swoop drawn with the last mission ([`Tape::latched`]). The SDK's
//! server listens on loopback behind the live view's door ([`crate::foxglove_view::door`]), so the
//! same `[foxglove]` bounds hold: at most `max_clients` connections, `handshake_timeout`, and
//! `backlog` messages queued per client (a slow client loses messages, never slows the others).
//! Anyone who can connect can pause or seek for everyone, as in Foxglove's own shared playback.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use foxglove::websocket::{
    Capability, ChannelView, Client, PlaybackCommand, PlaybackControlRequest, PlaybackState, PlaybackStatus,
    ServerListener,
};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use mluas_record::playback::{MAX_SPEED, Status};
use mluas_record::{Playhead, Tape};
use tokio_util::sync::CancellationToken;

use crate::config::FoxgloveConfig;
use crate::foxglove_view::door;
use crate::supervise::Supervisor;

/// The longest the player sleeps while playing; the server's time is sent about this often.
const TICK: Duration = Duration::from_millis(50);

/// The shortest the player sleeps while playing: at a high speed, what falls due in this long is
/// sent together.
const BATCH: Duration = Duration::from_millis(1);

/// After a seek, what shows the new moment is sent this much later, once the seek's playback state
/// (which makes Foxglove clear what it shows) has gone out: the SDK sends its control and data
/// queues in no set order.
const AFTER_SEEK: Duration = Duration::from_millis(50);

/// The topic whose last message anchors what a seek sends again (with what was drawn with it).
const ANCHOR: &str = "/mission";

/// What `replay` is asked to do.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// The recording.
    pub file: PathBuf,
    /// Where Foxglove connects.
    pub listen: SocketAddr,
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
}

/// The playhead and the player's news, under one lock.
struct Head {
    playhead: Playhead,
    /// The next message to send.
    next: usize,
    /// Send what shows the playhead's moment once the wall clock reaches this, ns.
    relatch_at: Option<u64>,
    /// The end has been told to the clients.
    told_end: bool,
    /// Something changed since the player last looked.
    changed: bool,
}

/// What the player, the SDK's listener and the command share.
struct Deck {
    tape: Tape,
    channels: Vec<Arc<RawChannel>>,
    head: Mutex<Head>,
    wake: Condvar,
    epoch: Instant,
    stop: AtomicBool,
    server: Mutex<Option<WebSocketServerHandle>>,
}

impl Deck {
    fn now(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn head(&self) -> MutexGuard<'_, Head> {
        self.head.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn send(&self, k: usize, sink: Option<foxglove::SinkId>) {
        let m = &self.tape.messages[k];
        let meta = PartialMetadata::with_log_time(m.log_time);
        self.channels[m.track].log_with_meta_to_sink(&m.data, meta, sink);
    }

    fn with_server(&self, f: impl FnOnce(&WebSocketServerHandle)) {
        if let Some(s) = self.server.lock().ok().as_ref().and_then(|s| s.as_ref()) {
            f(s);
        }
    }

    fn state(head: &Head, now: u64, did_seek: bool) -> PlaybackState {
        let status = match head.playhead.status(now) {
            Status::Playing => PlaybackStatus::Playing,
            Status::Paused => PlaybackStatus::Paused,
            Status::Ended => PlaybackStatus::Ended,
        };
        #[allow(clippy::cast_possible_truncation)] // a speed in (0, 1000]
        let playback_speed = head.playhead.speed() as f32;
        PlaybackState {
            status,
            current_time: head.playhead.time(now),
            playback_speed,
            did_seek,
            request_id: None,
        }
    }
}

/// Foxglove's play, pause, speed and seek; and a new subscriber's first view.
struct Controls(Arc<Deck>);

impl ServerListener for Controls {
    fn on_playback_control_request(&self, request: PlaybackControlRequest) -> Option<PlaybackState> {
        let deck = &self.0;
        let now = deck.now();
        let mut head = deck.head();
        match request.playback_command {
            PlaybackCommand::Play => head.playhead.play(f64::from(request.playback_speed), now),
            PlaybackCommand::Pause => head.playhead.pause(now),
        }
        if let Some(t) = request.seek_time {
            let at = head.playhead.seek(t, now);
            head.next = deck.tape.index_at(at);
            head.relatch_at = Some(now.saturating_add(AFTER_SEEK.as_nanos() as u64));
        }
        head.told_end = head.playhead.status(now) == Status::Ended;
        head.changed = true;
        deck.wake.notify_one();
        Some(Deck::state(&head, now, request.seek_time.is_some()))
    }

    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let deck = &self.0;
        let Some(track) = deck.channels.iter().position(|c| c.id() == channel.id()) else { return };
        let next = deck.head().next;
        for k in deck.tape.latched(next, ANCHOR) {
            if deck.tape.messages[k].track == track {
                deck.send(k, client.sink_id());
            }
        }
    }
}

/// The running replay.
pub struct Replay {
    addr: SocketAddr,
    deck: Arc<Deck>,
    player: Option<std::thread::JoinHandle<()>>,
    /// The door's task.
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
        let ctx = Context::new();
        let channels = tape
            .tracks
            .iter()
            .map(|t| {
                let b = ctx.channel_builder(&t.topic).message_encoding(&t.encoding);
                let b = match &t.schema {
                    Some((name, encoding, data)) => b.schema(Schema::new(name, encoding, data.clone())),
                    None => b,
                };
                b.build_raw().map_err(|e| anyhow::anyhow!("{}: channel {}: {e}", cfg.file.display(), t.topic))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let span = tape.span();
        let epoch = Instant::now();
        let head = Head {
            playhead: Playhead::new(span, cfg.speed, !cfg.paused, 0),
            next: 0,
            relatch_at: None,
            told_end: false,
            changed: false,
        };
        let deck = Arc::new(Deck {
            tape,
            channels,
            head: Mutex::new(head),
            wake: Condvar::new(),
            epoch,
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
        let d = deck.clone();
        let player = std::thread::Builder::new().name("mluas-replay".into()).spawn(move || player(&d))?;
        Ok(Self { addr, deck, player: Some(player), supervisor, _ctx: ctx })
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

/// The player thread: [`play`], started again if it panics (logged), until the replay stops.
fn player(deck: &Deck) {
    while std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| play(deck))).is_err() {
        tracing::error!("replay: the player panicked; it starts again where it was");
    }
}

/// Sends what is due, tells the time, sleeps until the next message is due or
/// something changes.
fn play(deck: &Deck) {
    let mut told: Option<u64> = None; // when the time was last sent, wall ns
    while !deck.stop.load(Relaxed) {
        let now = deck.now();
        let mut head = deck.head();
        let news = std::mem::replace(&mut head.changed, false);
        let t = head.playhead.time(now);
        let relatch = head.relatch_at.filter(|&at| now >= at).map(|_| deck.tape.latched(head.next, ANCHOR));
        if relatch.is_some() {
            head.relatch_at = None;
        }
        let due = head.next..deck.tape.index_at(t.saturating_add(1)).max(head.next);
        head.next = due.end;
        let status = head.playhead.status(now);
        let ended =
            status == Status::Ended && !std::mem::replace(&mut head.told_end, status == Status::Ended);
        let state = ended.then(|| Deck::state(&head, now, false));
        let wait = match (status, deck.tape.messages.get(head.next)) {
            (Status::Playing, Some(m)) => {
                let ahead = m.log_time.saturating_sub(t) as f64 / head.playhead.speed();
                Duration::from_nanos(ahead as u64).clamp(BATCH, TICK)
            }
            _ if head.relatch_at.is_some() => AFTER_SEEK,
            _ => TICK * 4,
        };
        drop(head);
        for k in relatch.into_iter().flatten().chain(due) {
            deck.send(k, None);
        }
        // The time goes on the SDK's control queue, which closes a client it fills: at most once a
        // TICK, and at once after a change.
        let tell =
            news || state.is_some() || told.is_none_or(|w| now.saturating_sub(w) >= TICK.as_nanos() as u64);
        deck.with_server(|s| {
            if tell {
                s.broadcast_time(t);
                told = Some(now);
            }
            if let Some(st) = state {
                s.broadcast_playback_state(st);
            }
        });
        let head = deck.head();
        if !head.changed && !deck.stop.load(Relaxed) {
            let _ = deck.wake.wait_timeout(head, wait);
        }
    }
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
