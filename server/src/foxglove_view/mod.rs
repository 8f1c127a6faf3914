//! `serve --foxglove ADDR` (`[foxglove]`): the live view in Foxglove, over the Foxglove WebSocket
//! protocol (the `foxglove` SDK's server), on the topics of `mluas_record` (the same a recording
//! has): the chain state, each MAV, each payload, the controller, the mission and the events as
//! JSON, and the chain drawn as a 3-D scene, its frames and the MAVs' poses in Foxglove's
//! well-known schemas. Message times are sim time, and the server's time (the `time` capability)
//! is the latest sample's, so Foxglove's clock follows the sim at any pace.
//!
//! A supervised task follows the loop ([`crate::follow`]) at `foxglove.rate` and logs each sample
//! on the SDK's channels; a message is encoded only for a channel some client subscribes to. The
//! SDK queues at most `foxglove.backlog` messages per client, dropping the oldest, so a slow client
//! loses messages and never slows the loop or another client. The SDK's server listens on loopback;
//! users connect to [`door`], which bounds the connections. [`params`]: the mission and time scale
//! as parameters, under the access model.

pub(crate) mod door;
mod params;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::websocket::{Capability, ChannelView, Client, Parameter, ServerListener};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use mluas_record::{Channels, Item, Setup};
use tokio_util::sync::CancellationToken;

use crate::config::FoxgloveConfig;
use crate::follow::{Followed, follow};
use crate::metrics::Metrics;
use crate::realtime::{Handle, Listener};
use crate::supervise::Supervisor;
pub use params::Access;
use params::Parameters;

/// How often every parameter's value is sent to the clients that subscribe to it (besides after
/// each set and each mission), so a change made elsewhere (HTTP, MAVLink) shows.
const PARAMETERS_EVERY: Duration = Duration::from_secs(1);

/// The SDK's server, shared by the feed and the parameters, and what the view has done.
pub struct Live {
    server: Mutex<Option<WebSocketServerHandle>>,
    /// A client subscribed to `/mission` or `/scene`: the mission (and its swoop) is sent again.
    resend: AtomicBool,
    /// Parameter sets refused.
    refused: AtomicU64,
    /// Notices the feed missed.
    lagged: AtomicU64,
}

impl Live {
    fn with(&self, f: impl FnOnce(&WebSocketServerHandle)) {
        if let Some(s) = self.server.lock().ok().as_ref().and_then(|s| s.as_ref()) {
            f(s);
        }
    }

    /// Sends `values` to the clients that subscribe to them.
    fn publish_parameters(&self, values: Vec<Parameter>) {
        self.with(|s| s.publish_parameter_values(values));
    }

    fn refused(&self) {
        self.refused.fetch_add(1, Relaxed);
    }
}

/// Resends the mission to a client that subscribes to where it is drawn.
struct Subscriptions(Arc<Live>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if matches!(channel.topic(), "/mission" | "/scene") {
            self.0.resend.store(true, Relaxed);
        }
    }
}

/// The running view.
pub struct FoxgloveView {
    addr: SocketAddr,
    live: Arc<Live>,
    /// Kept alive as long as the view: its channels hang off it.
    _ctx: Arc<Context>,
}

impl FoxgloveView {
    /// Binds `listen` (the door), starts the SDK's server on loopback behind it, and the feed.
    /// Must be called inside a tokio runtime.
    pub async fn start(
        cfg: &FoxgloveConfig,
        listen: SocketAddr,
        setup: Setup,
        access: Access,
        handle: &Handle,
        metrics: &mut Metrics,
        supervisor: &Supervisor,
    ) -> anyhow::Result<Self> {
        let front = tokio::net::TcpListener::bind(listen)
            .await
            .map_err(|e| anyhow::anyhow!("foxglove.listen: cannot listen on {listen}: {e}"))?;
        let addr = front.local_addr()?;
        let live = Arc::new(Live {
            server: Mutex::new(None),
            resend: AtomicBool::new(false),
            refused: AtomicU64::new(0),
            lagged: AtomicU64::new(0),
        });
        let ctx = Context::new();
        let params = Parameters::new(handle.clone(), access, live.clone(), tokio::runtime::Handle::current());
        let server = WebSocketServer::new()
            .name("mluas")
            .context(&ctx)
            .bind("127.0.0.1", 0)
            .capabilities([Capability::Time])
            .parameter_handler(Arc::new(params.clone()))
            .listener(Arc::new(Subscriptions(live.clone())))
            .message_backlog_size(cfg.backlog)
            .start()
            .await
            .map_err(|e| anyhow::anyhow!("foxglove: the WebSocket server did not start: {e}"))?;
        let inner = SocketAddr::from(([127, 0, 0, 1], server.port()));
        *live.server.lock().map_err(|_| anyhow::anyhow!("foxglove: poisoned"))? = Some(server);
        let stats = Arc::new(door::DoorStats::default());
        metrics.register(Box::new(FoxgloveCollector { door: stats.clone(), live: live.clone() }));
        let limits = door::Limits::of(cfg);
        let (front, stop) = (Arc::new(front), supervisor.shutdown().clone());
        supervisor.spawn("foxglove.accept", move || {
            door::serve(front.clone(), inner, limits, stats.clone(), stop.clone())
        });
        let period = Duration::from_secs_f64(1.0 / cfg.rate);
        let (h, c, l, stop) = (handle.clone(), ctx.clone(), live.clone(), supervisor.shutdown().clone());
        supervisor.spawn("foxglove", move || {
            feed(h.clone(), Channels::new(&c, setup), l.clone(), params.clone(), period, stop.clone())
        });
        tracing::info!(listen = %addr, "foxglove: live view (ws://{addr}, Foxglove's \"Foxglove WebSocket\" connection)");
        Ok(Self { addr, live, _ctx: ctx })
    }

    /// Where the view listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops the SDK's server (its clients are told and closed).
    pub async fn close(&self) {
        let server = self.live.server.lock().ok().and_then(|mut s| s.take());
        if let Some(done) = server.map(WebSocketServerHandle::stop) {
            done.wait().await;
        }
    }
}

/// The supervised task: what the loop serves, logged on `channels` for the subscribed clients,
/// with the server's time and the parameters kept current.
async fn feed(
    handle: Handle,
    channels: Result<Channels, foxglove::FoxgloveError>,
    live: Arc<Live>,
    params: Parameters,
    period: Duration,
    shutdown: CancellationToken,
) {
    let mut channels = match channels {
        Ok(c) => c,
        Err(e) => return tracing::error!(error = %e, "foxglove: the channels could not be made"),
    };
    let mut mission: Option<Item> = None;
    let mut published = Instant::now();
    follow(&handle, &shutdown, Listener::Foxglove, period, |f| match f {
        Followed::Item(item) => {
            if live.resend.swap(false, Relaxed)
                && let Some(m) = &mission
            {
                channels.log(m);
            }
            channels.log(&item);
            match item {
                Item::Sample { .. } => live.with(|s| s.broadcast_time(channels.latest())),
                Item::Mission(_) => {
                    mission = Some(item);
                    live.publish_parameters(params.values());
                }
                Item::Event { .. } | Item::Frame(_) => {}
            }
            if published.elapsed() >= PARAMETERS_EVERY {
                published = Instant::now();
                live.publish_parameters(params.values());
            }
        }
        Followed::Lagged(k) => {
            live.lagged.fetch_add(k, Relaxed);
        }
    })
    .await;
}

/// The view's metric source.
#[derive(Debug)]
struct FoxgloveCollector {
    door: Arc<door::DoorStats>,
    live: Arc<Live>,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live").finish_non_exhaustive()
    }
}

impl prometheus_client::collector::Collector for FoxgloveCollector {
    fn encode(&self, mut e: prometheus_client::encoding::DescriptorEncoder) -> std::fmt::Result {
        let (d, l) = (&self.door, &self.live);
        let open = d.open.load(Relaxed) as f64;
        crate::metrics::gauge(&mut e, "foxglove_clients", "Foxglove WebSocket connections open", None, open)?;
        let counters = [
            (
                "foxglove_refused",
                "Foxglove connections refused: max_clients were open",
                d.refused.load(Relaxed),
            ),
            (
                "foxglove_handshake_timeouts",
                "Foxglove connections closed: no handshake within handshake_timeout",
                d.timed_out.load(Relaxed),
            ),
            ("foxglove_parameter_refusals", "Foxglove parameter sets refused", l.refused.load(Relaxed)),
            ("foxglove_lagged", "Notices the Foxglove feed missed", l.lagged.load(Relaxed)),
        ];
        for (name, help, v) in counters {
            crate::metrics::counter(&mut e, name, help, v)?;
        }
        Ok(())
    }
}
