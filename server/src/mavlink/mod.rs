//! The MAVLink ground-station interface: the four MAVs as four vehicles (system ids `base`..
//! `base + 3`, component 1) on one MAVLink 2 UDP endpoint, as PX4/ArduPilot SITL instances look to
//! QGroundControl, MAVProxy and pymavlink.
//!
//! **Owns:** the UDP socket, the TCP listeners and everything said on them. **Must not touch:**
//! the simulation (it reads snapshots, hears notices and queues commands) or another interface.
//!
//! - [`link`]: one UDP socket sends every frame to each configured output (default
//!   `127.0.0.1:14550`, where ground stations listen) and to every peer that has sent it a valid
//!   datagram ([`peers`]); a TCP listener (`mavlink.tcp_listen`, default `127.0.0.1:5760` as
//!   ArduPilot SITL's SERIAL0, [`tcp`]) serves stream clients the same frames. One sequence
//!   counter per vehicle; optional MAVLink 2 signing ([`signing`]); the `.tlog` ([`tlog`]).
//! - [`telemetry`]: what each vehicle streams and at which rates, from [`vehicle`]'s message
//!   builders, the [`battery`] model and the [`world`] mapping.
//! - [`statustext`]: the run's events as STATUSTEXT (MAVLink 2 chunks past 50 characters).
//! - [`dispatch`]: each received frame to its handler: [`commands`] (every COMMAND_LONG /
//!   COMMAND_INT acked by the addressed vehicle, UNSUPPORTED for anything not handled, ids unknown
//!   to the dialect included), [`params`], [`mission`] (upload, download, clear), [`ftp`] (refused),
//!   [`timesync`], SETUP_SIGNING. A datagram with no valid MAVLink 1 or 2 frame is dropped and counted.
//!
//! The four MAVs are one rigid system: a command to any of them acts on the chain (documented per
//! command in [`commands`]).

pub mod battery;
pub mod commands;
pub mod dispatch;
pub mod ftp;
pub mod link;
pub mod mission;
pub mod params;
pub mod peers;
pub mod signing;
pub mod statustext;
pub mod tcp;
pub mod telemetry;
pub mod timesync;
pub mod tlog;
pub mod vehicle;
pub mod world;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use ::mavlink::dialects::ardupilotmega as apm;
use tokio::net::UdpSocket;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::config::MavlinkConfig;
use crate::metrics::Metrics;
use crate::realtime::Handle;
use link::{Link, LinkCollector};
use world::Home;

/// The four vehicles as the handlers see them: the link, what they stream, the plans, the texts,
/// the world mapping and the loop.
pub struct Vehicles {
    /// Framing, peers, signing, the log and the counters.
    pub link: Link,
    /// Rates and batteries.
    pub telemetry: telemetry::Telemetry,
    /// Uploaded plans.
    pub missions: mission::Missions,
    /// STATUSTEXT ids.
    pub texts: statustext::Texts,
    /// Where the sim is in the world.
    pub home: Home,
    /// The loop.
    pub handle: Handle,
}

/// The running MAVLink interface.
pub struct Mavlink {
    vehicles: Arc<Vehicles>,
    local: SocketAddr,
    tcp_local: Vec<SocketAddr>,
    tasks: Vec<JoinHandle<()>>,
}

impl Mavlink {
    /// Binds the sockets and starts the telemetry, receive, status-text and TCP tasks; the link's
    /// counters go to `metrics`.
    pub async fn start(
        cfg: &MavlinkConfig,
        handle: Handle,
        f_max: f64,
        metrics: &mut Metrics,
        shutdown: CancellationToken,
    ) -> anyhow::Result<Self> {
        let socket = UdpSocket::bind(cfg.udp_listen)
            .await
            .map_err(|e| anyhow::anyhow!("mavlink.udp_listen: cannot bind {}: {e}", cfg.udp_listen))?;
        let local = socket.local_addr()?;
        let tlog = cfg.tlog.as_deref().map(tlog::Tlog::create).transpose()?;
        let mut tcp_listeners = Vec::new();
        for addr in &cfg.tcp_listen {
            let l = tokio::net::TcpListener::bind(addr)
                .await
                .map_err(|e| anyhow::anyhow!("mavlink.tcp_listen: cannot bind {addr}: {e}"))?;
            tcp_listeners.push(l);
        }
        let tcp_local =
            tcp_listeners.iter().map(tokio::net::TcpListener::local_addr).collect::<Result<Vec<_>, _>>()?;
        let signing =
            signing::Signing::new(cfg.signing_passphrase.as_deref().map(signing::key_from_passphrase));
        let link = Link::new(socket, cfg.outputs.clone(), cfg.system_id_base, signing, tlog);
        metrics.register(Box::new(LinkCollector(link.stats.clone())));
        let vehicles = Arc::new(Vehicles {
            link,
            telemetry: telemetry::Telemetry::new(f_max),
            missions: mission::Missions::default(),
            texts: statustext::Texts::default(),
            home: cfg.home,
            handle,
        });
        let mut tasks = vec![
            tokio::spawn(telemetry::stream(vehicles.clone(), shutdown.clone())),
            tokio::spawn(receive(vehicles.clone(), shutdown.clone())),
            tokio::spawn(statustext::stream(vehicles.clone(), shutdown.clone())),
        ];
        for l in tcp_listeners {
            tasks.push(tokio::spawn(tcp::listen(l, vehicles.clone(), shutdown.clone())));
        }
        tracing::info!(udp = %local, tcp = ?tcp_local, outputs = ?cfg.outputs,
            system_ids = ?(cfg.system_id_base..cfg.system_id_base + 4),
            signing = vehicles.link.signing.enabled(), "mavlink up");
        Ok(Self { vehicles, local, tcp_local, tasks })
    }

    /// The local UDP address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The local TCP listening addresses.
    pub fn tcp_addrs(&self) -> &[SocketAddr] {
        &self.tcp_local
    }

    /// Waits for the tasks (the shutdown token must be cancelled), then flushes the telemetry log.
    pub async fn close(self) {
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_millis(200), t).await;
        }
        self.vehicles.link.flush_log();
    }
}

/// The UDP receive task: every frame of every datagram admitted (signing) is handled; a datagram
/// with no valid frame is counted; a sender with an admitted frame becomes a peer.
async fn receive(v: Arc<Vehicles>, shutdown: CancellationToken) {
    let mut buf = vec![0u8; 2048];
    loop {
        let (n, from) = tokio::select! {
            r = v.link.socket.recv_from(&mut buf) => match r {
                Ok(x) => x,
                Err(_) => continue, // e.g. ICMP port unreachable reported on the socket
            },
            () = shutdown.cancelled() => return,
        };
        let mut reader = ::mavlink::MavlinkReader::new(&buf[..n]);
        let (mut frames, mut admitted) = (0, 0);
        while let Ok(raw) = reader.read_any_raw_message::<apm::MavMessage>() {
            frames += 1;
            if v.link.admit(&raw) {
                admitted += 1;
                dispatch::handle_frame(&v, &raw).await;
            }
        }
        if frames == 0 {
            v.link.stats.malformed.fetch_add(1, Ordering::Relaxed);
        } else if admitted > 0 {
            v.link.add_peer(from);
        }
    }
}
