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
//!   counter per vehicle; optional MAVLink 2 signing ([`signing`]); the `.tlog` ([`tlog`])
//!   and the MCAP recording's `/mavlink/...` topics ([`link::FrameLogs`]).
//! - [`telemetry`]: what each vehicle streams and at which rates, from [`vehicle`]'s message
//!   builders, the [`battery`] model and the [`world`] mapping.
//! - [`flavour`]: how the vehicles declare themselves (PX4 by default, or ArduPilot): autopilot
//!   type, mode numbers, mode commands and the standard-modes answers, together.
//! - [`statustext`]: the run's events as STATUSTEXT (MAVLink 2 chunks past 50 characters).
//! - [`dispatch`]: each received frame to its handler: [`commands`] (every COMMAND_LONG /
//!   COMMAND_INT acked by the addressed vehicle, UNSUPPORTED for anything not handled, ids unknown
//!   to the dialect included), [`params`], [`mission`] (upload, download, clear; [`plan`] what a
//!   mission's items mean), [`ftp`] (refused),
//!   [`timesync`], SETUP_SIGNING, MAV_CMD_INJECT_FAILURE ([`failure`]), geofences ([`fence`]) and
//!   offboard setpoints ([`offboard`]). A datagram with no
//!   valid MAVLink 1 or 2 frame is dropped and counted.
//! - [`impairment`]: what injected link faults (loss, latency, link down) do to frames, both ways.
//!
//! The four MAVs are one rigid system: a command to any of them acts on the chain (documented per
//! command in [`commands`]).

pub mod battery;
pub mod commands;
pub mod dispatch;
pub mod failure;
pub mod fence;
pub mod flavour;
pub mod follow;
pub mod ftp;
pub mod impairment;
pub mod link;
pub mod mission;
pub mod number;
pub mod offboard;
pub mod params;
pub mod peers;
pub mod plan;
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
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use ::mavlink::Message;
use ::mavlink::dialects::ardupilotmega as apm;
use tokio::net::UdpSocket;
use tokio_util::sync::CancellationToken;

use crate::config::MavlinkConfig;
use crate::config::access::AccessConfig;
use crate::metrics::Metrics;
use crate::realtime::Handle;
use crate::supervise::Supervisor;
use impairment::Fate;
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
    /// The parameters that are this interface's own (Return's altitude, failure injection).
    pub settings: params::Settings,
    /// The offboard setpoints heard.
    pub offboard: offboard::Offboard,
    /// The loop.
    pub handle: Handle,
}

/// Replies one datagram (or one TCP read) may draw, bytes, at least: a full parameter list of the
/// four vehicles is 0.9 KiB (1.2 KiB signed).
pub const REPLY_BUDGET: usize = 2048;
/// ...and at most this many times its own size beyond that.
pub const REPLY_FACTOR: usize = 4;
/// Datagrams a UDP peer may have waiting for its command worker.
const WORKER_QUEUE: usize = 32;

/// Who sent the frames being handled, and how many bytes of replies they may still draw: at most
/// max([`REPLY_BUDGET`], [`REPLY_FACTOR`] × the datagram's size), so that one datagram packed with
/// requests cannot make the server send many times its size (replies past it are dropped and
/// counted).
#[derive(Debug)]
pub struct Asker {
    /// The peer, to reply to.
    pub key: peers::PeerKey,
    budget: AtomicUsize,
}

impl Asker {
    /// The sender of `len` bytes.
    pub fn new(key: peers::PeerKey, len: usize) -> Self {
        Self { key, budget: AtomicUsize::new(REPLY_BUDGET.max(REPLY_FACTOR.saturating_mul(len))) }
    }

    /// Takes `bytes` from the budget; false (and nothing taken) if it does not hold them.
    fn spend(&self, bytes: usize) -> bool {
        self.budget.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |b| b.checked_sub(bytes)).is_ok()
    }
}

/// A datagram's admitted frames, for its peer's command worker.
pub struct Job {
    /// The frames, in order, with what each may do.
    pub frames: Vec<(::mavlink::MAVLinkMessageRaw, link::Admission)>,
    /// Who sent them.
    pub asker: Asker,
    /// When to handle them (an injected uplink latency), if not at once.
    pub due: Option<tokio::time::Instant>,
}

/// The size on the wire of `msg` (signed when signing is on), bytes.
fn wire_size(msg: &apm::MavMessage, signed: bool) -> usize {
    let mut payload = [0u8; 255];
    msg.ser(::mavlink::MavlinkVersion::V2, &mut payload) + 12 + if signed { 13 } else { 0 }
}

impl Vehicles {
    /// Sends `msg` from vehicle `i` to the asker alone, if its budget holds it.
    pub fn reply(&self, asker: &Asker, i: usize, msg: &apm::MavMessage) {
        if self.charge(asker, msg) {
            self.link.send_to(asker.key, i, msg);
        }
    }

    /// Sends `msg` from vehicle `i` to every peer (a change every ground station should see),
    /// charged to the asker's budget like a reply.
    pub fn announce(&self, asker: &Asker, i: usize, msg: &apm::MavMessage) {
        if self.charge(asker, msg) {
            self.link.send(i, msg);
        }
    }

    fn charge(&self, asker: &Asker, msg: &apm::MavMessage) -> bool {
        let ok = asker.spend(wire_size(msg, self.link.signing.enabled()));
        if !ok {
            self.link.stats.replies_dropped.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }
}

/// The running MAVLink interface.
pub struct Mavlink {
    vehicles: Arc<Vehicles>,
    local: SocketAddr,
    tcp_local: Vec<SocketAddr>,
}

impl Mavlink {
    /// Binds the sockets and starts the telemetry, receive, status-text and TCP tasks under
    /// `supervisor`; the link's counters go to `metrics`, and every frame sent and received to the
    /// tlog and to `recorder` (the MCAP recording), each when on.
    pub async fn start(
        cfg: &MavlinkConfig,
        handle: Handle,
        f_max: f64,
        access: AccessConfig,
        recorder: Option<Arc<crate::recording::Recorder>>,
        metrics: &mut Metrics,
        supervisor: &Supervisor,
    ) -> anyhow::Result<Self> {
        let socket = UdpSocket::bind(cfg.udp_listen)
            .await
            .map_err(|e| anyhow::anyhow!("mavlink.udp_listen: cannot bind {}: {e}", cfg.udp_listen))?;
        let local = socket.local_addr()?;
        let tlog = cfg.tlog.as_deref().map(|p| tlog::Tlog::create(p, cfg.tlog_max_bytes)).transpose()?;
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
        let logs = link::FrameLogs { tlog, recorder };
        let link = Link::new(socket, &cfg.outputs, cfg.system_id_base, signing, logs, access);
        metrics.register(Box::new(LinkCollector(link.stats.clone(), link.log_dropped())));
        let vehicles = Arc::new(Vehicles {
            link,
            telemetry: telemetry::Telemetry::new(f_max, cfg.flavour),
            missions: mission::Missions::default(),
            texts: statustext::Texts::default(),
            home: cfg.home,
            settings: params::Settings::default(),
            offboard: offboard::Offboard::default(),
            handle,
        });
        let stop = supervisor.shutdown();
        let (v, s) = (vehicles.clone(), stop.clone());
        supervisor.spawn("mavlink.telemetry", move || telemetry::stream(v.clone(), s.clone()));
        let (v, sup) = (vehicles.clone(), supervisor.clone());
        supervisor.spawn("mavlink.receive", move || receive(v.clone(), sup.clone()));
        let (v, s) = (vehicles.clone(), stop.clone());
        supervisor.spawn("mavlink.delayed", move || impairment::release(v.clone(), s.clone()));
        let (v, s) = (vehicles.clone(), stop.clone());
        supervisor.spawn("mavlink.statustext", move || statustext::stream(v.clone(), s.clone()));
        let (v, s) = (vehicles.clone(), stop.clone());
        supervisor.spawn("mavlink.offboard", move || offboard::watch(v.clone(), s.clone()));
        for (k, l) in tcp_listeners.into_iter().enumerate() {
            let (l, v, sup) = (Arc::new(l), vehicles.clone(), supervisor.clone());
            supervisor
                .spawn(format!("mavlink.tcp{k}"), move || tcp::listen(l.clone(), v.clone(), sup.clone()));
        }
        tracing::info!(udp = %local, tcp = ?tcp_local, outputs = ?cfg.outputs,
            system_ids = ?(cfg.system_id_base..cfg.system_id_base + 4),
            signing = vehicles.link.signing.enabled(), flavour = ?cfg.flavour, "mavlink up");
        Ok(Self { vehicles, local, tcp_local })
    }

    /// The local UDP address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The local TCP listening addresses.
    pub fn tcp_addrs(&self) -> &[SocketAddr] {
        &self.tcp_local
    }

    /// Writes out and closes the telemetry log (the tasks have stopped with the supervisor).
    pub fn close(self) {
        self.vehicles.link.close_log();
    }
}

/// The UDP receive task: every frame of every datagram checked against the signing policy; a
/// datagram with no valid frame is counted; the admitted frames of the others go to their peer's
/// command worker, which handles them in order. So the receive path never waits on the loop: a
/// slow command holds up its own ground station, not the others (a full worker queue drops the
/// datagram, counted).
async fn receive(v: Arc<Vehicles>, supervisor: Supervisor) {
    let shutdown = supervisor.shutdown().clone();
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
        let (mut frames, mut admitted) = (0, Vec::new());
        while let Ok(raw) = reader.read_any_raw_message::<apm::MavMessage>() {
            frames += 1;
            if let Some(admission) = v.link.admit(&raw) {
                admitted.push((raw, admission));
            }
        }
        if frames == 0 {
            v.link.stats.malformed.fetch_add(1, Ordering::Relaxed);
        }
        if admitted.is_empty() {
            continue;
        }
        let due = match v.link.impaired(false) {
            Fate::Drop => continue,
            Fate::Delay(d) => Some(tokio::time::Instant::now() + d),
            Fate::Pass => None,
        };
        let worker = v.link.peers.heard_udp(from, Instant::now(), || {
            let (tx, rx) = tokio::sync::mpsc::channel(WORKER_QUEUE);
            supervisor.watch("mavlink.peer_worker", work(v.clone(), rx, shutdown.clone()));
            tx
        });
        let job = Job { frames: admitted, asker: Asker::new(peers::PeerKey::Udp(from), n), due };
        if worker.try_send(job).is_err() {
            v.link.stats.worker_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A UDP peer's command worker: its datagrams' frames, handled in order.
async fn work(v: Arc<Vehicles>, mut jobs: tokio::sync::mpsc::Receiver<Job>, shutdown: CancellationToken) {
    loop {
        let job = tokio::select! {
            j = jobs.recv() => j,
            () = shutdown.cancelled() => return,
        };
        let Some(job) = job else { return }; // the peer was forgotten
        if let Some(due) = job.due {
            tokio::select! {
                () = tokio::time::sleep_until(due) => {}
                () = shutdown.cancelled() => return,
            }
        }
        for (raw, admission) in &job.frames {
            dispatch::handle_frame(&v, &job.asker, raw, *admission).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The state of the paper scenario's first run at t = 0, as every service reads it.
    pub(crate) fn paper_state() -> mluas_protocol::state::State {
        let cfg = mluas_sim::scenario::ScenarioConfig::default();
        let length = mluas_sim::scenario::RunLength::fixed(10.0).unwrap();
        let sim = mluas_sim::simulation::Simulation::new(cfg, length).unwrap();
        let mission = mluas_sim::wire::active_mission(&sim, 1, mluas_protocol::mission::MissionStart::NewRun);
        let state = crate::snapshot::LoopState {
            run: 1,
            mode: mluas_protocol::state::RunMode::Paused,
            clock: crate::realtime::Pace::Scaled(1.0).clock(),
            mission,
            stats: Default::default(),
            paced_by_controller: false,
        };
        crate::snapshot::Snapshot::capture(&sim, state).to_state()
    }

    #[test]
    fn an_askers_budget_is_spent_and_never_overdrawn() {
        let key = peers::PeerKey::Tcp(1);
        let a = Asker::new(key, 10);
        assert!(a.spend(REPLY_BUDGET - 100), "a small datagram still has the floor budget");
        assert!(!a.spend(101), "past the budget: refused");
        assert!(a.spend(100), "and nothing was taken by the refusal");
        let big = Asker::new(key, 1000);
        assert!(big.spend(REPLY_FACTOR * 1000) && !big.spend(1), "a large one: its factor");
    }

    #[test]
    fn a_signed_frame_is_thirteen_bytes_longer() {
        let msg = vehicle::heartbeat(&paper_state(), flavour::Flavour::Px4, false);
        let (plain, signed) = (wire_size(&msg, false), wire_size(&msg, true));
        assert_eq!(signed - plain, 13);
        assert!((12 + 1..=12 + 9).contains(&plain), "HEARTBEAT: 9 bytes of payload at most: {plain}");
    }
}
