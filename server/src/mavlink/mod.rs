//! The MAVLink ground-station interface: the four MAVs as four vehicles (system ids `base`..
//! `base + 3`, component 1) on one MAVLink 2 UDP endpoint, as PX4/ArduPilot SITL instances look to
//! QGroundControl, MAVProxy and pymavlink.
//!
//! - One UDP socket, bound to `mavlink.udp_listen`, sends every frame to each configured output
//!   (default `127.0.0.1:14550`, where ground stations listen) and to every peer that has sent it a
//!   datagram; a TCP listener (`mavlink.tcp_listen`, default `127.0.0.1:5760` as ArduPilot SITL's
//!   SERIAL0, [`tcp`]) serves stream clients the same frames. Each ground station gets every stream.
//! - **One sequence counter per vehicle** (ground stations count loss per system id): a frame is
//!   serialised once, with its vehicle's next sequence number, and the same bytes go to every peer.
//! - Telemetry per vehicle at the rates of [`vehicle`] (`SET_MESSAGE_INTERVAL` and
//!   `REQUEST_DATA_STREAM` change them), events as STATUSTEXT (MAVLink 2 chunks past 50
//!   characters), SYSTEM_TIME stamping each state with the wall time the loop captured it.
//! - Every COMMAND_LONG / COMMAND_INT to one of ours gets a COMMAND_ACK from the addressed vehicle
//!   (target 0: from all four), UNSUPPORTED for anything not handled, command ids unknown to the
//!   dialect included (the command id is read from the raw payload, the ACK written raw).
//! - Parameters ([`params`]): PARAM_REQUEST_LIST / READ / SET on real, settable parameters.
//! - The mission protocol ([`mission`]): upload, download and clear, mapped onto the sim's mission.
//! - A datagram with no valid MAVLink 1 or 2 frame is dropped and counted.
//! - Optional MAVLink 2 signing ([`signing`]): with a passphrase, everything sent is signed and
//!   unsigned or wrongly signed frames are dropped and counted.
//! - Optionally, every frame sent and received goes to a `.tlog`, flushed at shutdown.
//!
//! The four MAVs are one rigid system: a command to any of them acts on the chain (documented per
//! command in [`commands`]).

pub mod commands;
pub mod mission;
pub mod params;
pub mod signing;
pub mod tcp;
pub mod vehicle;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MavHeader, MavlinkVersion, Message};
use mluas_protocol::state::State;
use mluas_protocol::streams::BusEvent;
use serde::{Deserialize, Serialize};
use tokio::net::UdpSocket;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::realtime::Handle;
use vehicle::Home;

/// The MAVLink interface (`[mavlink]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// Serve MAVLink at all.
    pub enabled: bool,
    /// System id of MAV 1 (MAVs 1–4 are `system_id_base` .. `system_id_base + 3`).
    pub system_id_base: u8,
    /// Local UDP address: ground stations and scripts may send here.
    pub udp_listen: SocketAddr,
    /// Where every frame is sent (QGroundControl and MAVProxy listen on 14550).
    pub outputs: Vec<SocketAddr>,
    /// Local TCP addresses for stream clients (`[]`: none).
    pub tcp_listen: Vec<SocketAddr>,
    /// MAVLink 2 signing passphrase (its SHA-256 is the key); none: signing off until a ground
    /// station sends SETUP_SIGNING.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signing_passphrase: Option<String>,
    /// Where the sim's origin is in the world, and its heading.
    pub home: Home,
    /// Write every frame sent and received to this telemetry log (`.tlog`, as MAVProxy and
    /// QGroundControl write them: each frame after its 8-byte big-endian Unix time in µs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tlog: Option<std::path::PathBuf>,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            system_id_base: 1,
            udp_listen: SocketAddr::from(([127, 0, 0, 1], 14560)),
            outputs: vec![SocketAddr::from(([127, 0, 0, 1], 14550))],
            tcp_listen: vec![SocketAddr::from(([127, 0, 0, 1], 5760))],
            signing_passphrase: None,
            home: Home::default(),
            tlog: None,
        }
    }
}

/// Most peers (ground stations that sent us something) served at once, per transport.
const MAX_PEERS: usize = 16;
/// The scheduler's tick.
const TICK: Duration = Duration::from_millis(10);

/// Telemetry messages and their default rates, Hz.
pub const DEFAULT_RATES: [(u32, f64); 14] = [
    (0, 1.0),   // HEARTBEAT
    (1, 1.0),   // SYS_STATUS
    (2, 1.0),   // SYSTEM_TIME
    (147, 1.0), // BATTERY_STATUS
    (42, 1.0),  // MISSION_CURRENT
    (251, 4.0), // NAMED_VALUE_FLOAT: THETA1..3, BETA1..3 (from MAV 1)
    (24, 5.0),  // GPS_RAW_INT
    (30, 20.0), // ATTITUDE
    (32, 10.0), // LOCAL_POSITION_NED
    (33, 10.0), // GLOBAL_POSITION_INT
    (36, 4.0),  // SERVO_OUTPUT_RAW (thrust)
    (74, 4.0),  // VFR_HUD
    (242, 0.5), // HOME_POSITION
    (245, 1.0), // EXTENDED_SYS_STATE
];

/// Counters of the interface.
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Frames sent (each counted once, however many peers got it).
    pub sent: AtomicU64,
    /// Valid frames received.
    pub received: AtomicU64,
    /// Datagrams dropped: no valid MAVLink frame in them.
    pub malformed: AtomicU64,
    /// Bytes of TCP streams that were in no valid frame (skipped while resynchronising).
    pub tcp_discarded_bytes: AtomicU64,
    /// Frames dropped for a TCP client whose send queue was full (a slow reader).
    pub tcp_dropped: AtomicU64,
    /// Frames dropped with signing on: MAVLink 1 or unsigned MAVLink 2.
    pub unsigned_rejected: AtomicU64,
    /// Frames dropped with signing on: a wrong signature or a replayed timestamp.
    pub bad_signature: AtomicU64,
}

/// The socket, the peers and the per-vehicle sequence counters.
pub struct Link {
    socket: UdpSocket,
    outputs: Vec<SocketAddr>,
    peers: Mutex<Vec<SocketAddr>>,
    /// TCP clients' send queues.
    tcp_clients: Mutex<Vec<tokio::sync::mpsc::Sender<Arc<[u8]>>>>,
    /// The per-vehicle sequence counters. Held while a frame is numbered, signed and sent, so
    /// frames leave in sequence and signature-timestamp order.
    seq: Mutex<[u8; 4]>,
    /// MAVLink 2 signing.
    pub signing: signing::Signing,
    base: u8,
    /// Message intervals (same for the four vehicles: one rigid system), by message id.
    intervals: Mutex<HashMap<u32, Duration>>,
    /// Counters (shared with `/metrics`).
    pub stats: Arc<LinkStats>,
    home: Home,
    f_max: f64,
    plans: Mutex<mission::Plans>,
    batteries: Mutex<[vehicle::Battery; 4]>,
    /// Ids of chunked STATUSTEXTs handed out so far.
    text_ids: std::sync::atomic::AtomicU32,
    tlog: Option<Mutex<std::io::BufWriter<std::fs::File>>>,
}

/// Frames `payload` of message `msg_id` as MAVLink 2 from `header`. With `signed`, the signed
/// flag is set and the 13 signature bytes are left zero for [`signing::Signing::sign`].
pub fn frame(header: MavHeader, msg_id: u32, payload: &[u8], signed: bool) -> Vec<u8> {
    // MAVLink 2 truncates trailing zero bytes of the payload (at least one byte stays).
    let len = payload.iter().rposition(|&b| b != 0).map_or(1, |i| i + 1);
    let mut out = Vec::with_capacity(25 + len);
    let id = msg_id.to_le_bytes();
    out.extend_from_slice(&[
        0xFD,
        len as u8,
        u8::from(signed) * ::mavlink::consts::v2::IFLAG_SIGNED,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
    ]);
    out.extend_from_slice(&id[..3]);
    out.extend_from_slice(&payload[..len]);
    let crc = ::mavlink::calculate_crc(&out[1..], apm::MavMessage::extra_crc(msg_id));
    out.extend_from_slice(&crc.to_le_bytes());
    if signed {
        out.resize(out.len() + ::mavlink::consts::v2::SIGNATURE_SIZE, 0);
    }
    out
}

/// Serialises a message as MAVLink 2 from `header` (see [`frame`] for `signed`).
pub fn encode(header: MavHeader, msg: &apm::MavMessage, signed: bool) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let n = msg.ser(MavlinkVersion::V2, &mut payload);
    frame(header, msg.message_id(), &payload[..n], signed)
}

impl Link {
    /// The vehicle index 0..4 of system id `sysid`, if it is one of ours.
    pub fn vehicle(&self, sysid: u8) -> Option<usize> {
        sysid.checked_sub(self.base).map(usize::from).filter(|&i| i < 4)
    }

    /// The system id of vehicle `i` (0..4).
    pub fn sysid(&self, i: usize) -> u8 {
        self.base + i as u8
    }

    /// Sends `msg` from vehicle `i` to every output and peer.
    pub fn send(&self, i: usize, msg: &apm::MavMessage) {
        let mut payload = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut payload);
        self.send_raw(i, msg.message_id(), &payload[..n]);
    }

    /// Sends a raw payload of message `msg_id` from vehicle `i`: numbered with the vehicle's next
    /// sequence number, signed when signing is on, and sent to every output and peer without
    /// waiting (a full socket buffer or client queue drops the frame, as UDP would).
    pub fn send_raw(&self, i: usize, msg_id: u32, payload: &[u8]) {
        let mut seq = self.seq.lock().unwrap_or_else(|e| e.into_inner());
        let header = MavHeader { system_id: u32::from(self.sysid(i)), component_id: 1, sequence: seq[i] };
        seq[i] = seq[i].wrapping_add(1);
        let signed = self.signing.enabled();
        let mut bytes = frame(header, msg_id, payload, signed);
        if signed {
            self.signing.sign(&mut bytes);
        }
        self.stats.sent.fetch_add(1, Ordering::Relaxed);
        self.log(&bytes);
        let peers = self.peers.lock().unwrap_or_else(|e| e.into_inner()).clone();
        for addr in self.outputs.iter().chain(peers.iter()) {
            // Best effort, as UDP: a ground station that is not there yet loses nothing of ours.
            let _ = self.socket.try_send_to(&bytes, *addr);
        }
        let mut clients = self.tcp_clients.lock().unwrap_or_else(|e| e.into_inner());
        clients.retain(|c| !c.is_closed());
        if !clients.is_empty() {
            let shared: Arc<[u8]> = bytes.into();
            for c in clients.iter() {
                if c.try_send(shared.clone()).is_err() {
                    self.stats.tcp_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    /// Registers a TCP client's send queue, if there is room for one more.
    pub fn add_tcp_client(&self, tx: tokio::sync::mpsc::Sender<Arc<[u8]>>) -> bool {
        let mut clients = self.tcp_clients.lock().unwrap_or_else(|e| e.into_inner());
        clients.retain(|c| !c.is_closed());
        let room = clients.len() < MAX_PEERS;
        if room {
            clients.push(tx);
        }
        room
    }

    /// Admits a received frame: logs it, and checks it against the signing policy. `false`:
    /// dropped and counted, not to be handled.
    pub fn admit(&self, raw: &::mavlink::MAVLinkMessageRaw) -> bool {
        self.log(match raw {
            ::mavlink::MAVLinkMessageRaw::V1(f) => f.raw_bytes(),
            ::mavlink::MAVLinkMessageRaw::V2(f) => f.raw_bytes(),
        });
        let (counter, admitted) = match self.signing.check(raw) {
            signing::Verdict::Accept => (&self.stats.received, true),
            signing::Verdict::Unsigned => (&self.stats.unsigned_rejected, false),
            signing::Verdict::BadSignature => (&self.stats.bad_signature, false),
        };
        counter.fetch_add(1, Ordering::Relaxed);
        admitted
    }

    /// Appends a frame to the telemetry log, if there is one.
    fn log(&self, frame: &[u8]) {
        if let Some(tlog) = &self.tlog {
            use std::io::Write;
            let us = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros() as u64);
            let mut w = tlog.lock().unwrap_or_else(|e| e.into_inner());
            if w.write_all(&us.to_be_bytes()).and_then(|()| w.write_all(frame)).is_err() {
                tracing::warn!("mavlink tlog: write failed");
            }
        }
    }

    fn add_peer(&self, addr: SocketAddr) {
        if self.outputs.contains(&addr) {
            return;
        }
        let mut peers = self.peers.lock().unwrap_or_else(|e| e.into_inner());
        if !peers.contains(&addr) && peers.len() < MAX_PEERS {
            peers.push(addr);
        }
    }

    /// The plan state (upload in progress, stored plan).
    pub fn plans(&self) -> std::sync::MutexGuard<'_, mission::Plans> {
        self.plans.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the interval of message `id` (`None`: stop sending it).
    pub fn set_interval(&self, id: u32, interval: Option<Duration>) {
        let mut map = self.intervals.lock().unwrap_or_else(|e| e.into_inner());
        match interval {
            Some(d) => map.insert(id, d),
            None => map.remove(&id),
        };
    }

    /// Whether message `id` is a telemetry message we can stream.
    pub fn is_telemetry(id: u32) -> bool {
        DEFAULT_RATES.iter().any(|(m, _)| *m == id)
    }

    /// The telemetry messages `id` of vehicle `i` in state `s` (none, one, or for
    /// NAMED_VALUE_FLOAT the chain's six values from MAV 1).
    pub fn telemetry(&self, id: u32, s: &State, i: usize) -> Vec<apm::MavMessage> {
        match id {
            251 if i == 0 => vehicle::chain_values(s),
            251 => Vec::new(),
            1 | 147 => {
                let r = self.batteries.lock().unwrap_or_else(|e| e.into_inner())[i].update(s, &s.mavs[i]);
                vec![if id == 1 { vehicle::sys_status(s, &r) } else { vehicle::battery_status(&r) }]
            }
            42 => vec![vehicle::mission_current(s)],
            _ => self.one_message(id, s, i).into_iter().collect(),
        }
    }

    fn one_message(&self, id: u32, s: &State, i: usize) -> Option<apm::MavMessage> {
        let m = &s.mavs[i];
        let h = &self.home;
        Some(match id {
            0 => vehicle::heartbeat(s),
            2 => vehicle::system_time(s),
            24 => vehicle::gps_raw(h, s, m),
            30 => vehicle::attitude(h, s, m),
            32 => vehicle::local_position(h, s, m),
            33 => vehicle::global_position(h, s, m),
            36 => vehicle::thrust_output(s, m, self.f_max),
            74 => vehicle::vfr_hud(h, m, self.f_max),
            242 => vehicle::home_position(h, s),
            245 => vehicle::extended_sys_state(s),
            _ => return None,
        })
    }
}

/// The running MAVLink interface.
pub struct Mavlink {
    /// The link (for its counters).
    pub link: Arc<Link>,
    local: SocketAddr,
    tcp_local: Vec<SocketAddr>,
    tasks: Vec<JoinHandle<()>>,
}

impl Mavlink {
    /// Binds the socket and starts the telemetry, receive and event tasks.
    pub async fn start(
        cfg: &MavlinkConfig,
        handle: Handle,
        f_max: f64,
        shutdown: CancellationToken,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            cfg.system_id_base >= 1 && cfg.system_id_base <= 251,
            "mavlink.system_id_base: must be in [1, 251] so that the four ids avoid 0 and 252–255 (got {})",
            cfg.system_id_base
        );
        let socket = UdpSocket::bind(cfg.udp_listen)
            .await
            .map_err(|e| anyhow::anyhow!("mavlink.udp_listen: cannot bind {}: {e}", cfg.udp_listen))?;
        let local = socket.local_addr()?;
        let tlog = match &cfg.tlog {
            Some(path) => Some(Mutex::new(std::io::BufWriter::new(
                std::fs::File::create(path)
                    .map_err(|e| anyhow::anyhow!("mavlink.tlog: cannot create {}: {e}", path.display()))?,
            ))),
            None => None,
        };
        let mut tcp_listeners = Vec::new();
        for addr in &cfg.tcp_listen {
            let l = tokio::net::TcpListener::bind(addr)
                .await
                .map_err(|e| anyhow::anyhow!("mavlink.tcp_listen: cannot bind {addr}: {e}"))?;
            tcp_listeners.push(l);
        }
        let tcp_local = tcp_listeners.iter().map(|l| l.local_addr()).collect::<Result<Vec<_>, _>>()?;
        let intervals =
            DEFAULT_RATES.iter().map(|&(id, hz)| (id, Duration::from_secs_f64(1.0 / hz))).collect();
        let link = Arc::new(Link {
            socket,
            outputs: cfg.outputs.clone(),
            peers: Mutex::new(Vec::new()),
            tcp_clients: Mutex::new(Vec::new()),
            seq: Mutex::new([0; 4]),
            signing: signing::Signing::new(
                cfg.signing_passphrase.as_deref().map(signing::key_from_passphrase),
            ),
            base: cfg.system_id_base,
            intervals: Mutex::new(intervals),
            stats: Arc::new(LinkStats::default()),
            home: cfg.home,
            f_max,
            plans: Mutex::new(mission::Plans::default()),
            batteries: Mutex::new(Default::default()),
            text_ids: Default::default(),
            tlog,
        });
        let mut tasks = vec![
            tokio::spawn(telemetry(link.clone(), handle.clone(), shutdown.clone())),
            tokio::spawn(receive(link.clone(), handle.clone(), shutdown.clone())),
            tokio::spawn(status_texts(link.clone(), handle.clone(), shutdown.clone())),
        ];
        for l in tcp_listeners {
            tasks.push(tokio::spawn(tcp::listen(l, link.clone(), handle.clone(), shutdown.clone())));
        }
        tracing::info!(udp = %local, tcp = ?tcp_local, outputs = ?cfg.outputs,
            system_ids = ?(cfg.system_id_base..cfg.system_id_base + 4), signing = link.signing.enabled(), "mavlink up");
        Ok(Self { link, local, tcp_local, tasks })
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
        if let Some(tlog) = &self.link.tlog {
            use std::io::Write;
            let mut w = tlog.lock().unwrap_or_else(|e| e.into_inner());
            if let Err(e) = w.flush() {
                tracing::warn!(error = %e, "mavlink tlog: flush failed");
            }
        }
    }
}

/// Whether a message sent every `every` is due on scheduler tick `k` when the previous pass was on
/// tick `prev` (none: this is the first). Messages are due on the multiples of their interval in
/// ticks, so those of equal interval always go out together, from one state, whatever ticks a
/// stalled scheduler skips; a stall sends a late message once, not once per missed multiple.
fn due_on(prev: Option<u64>, k: u64, every: Duration) -> bool {
    let n = ((every.as_nanos() + TICK.as_nanos() / 2) / TICK.as_nanos()).max(1) as u64;
    prev.is_none_or(|p| k / n > p / n)
}

async fn telemetry(link: Arc<Link>, handle: Handle, shutdown: CancellationToken) {
    let start = Instant::now();
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut prev = None;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = shutdown.cancelled() => return,
        }
        let k = (start.elapsed().as_nanos() / TICK.as_nanos()) as u64;
        let due: Vec<u32> = {
            let intervals = link.intervals.lock().unwrap_or_else(|e| e.into_inner());
            intervals.iter().filter(|&(_, &every)| due_on(prev, k, every)).map(|(&id, _)| id).collect()
        };
        prev = Some(k);
        if due.is_empty() {
            continue;
        }
        let s = handle.snapshot().to_state();
        for id in due {
            for i in 0..4 {
                for msg in link.telemetry(id, &s, i) {
                    link.send(i, &msg);
                }
            }
        }
    }
}

async fn receive(link: Arc<Link>, handle: Handle, shutdown: CancellationToken) {
    let mut buf = vec![0u8; 2048];
    loop {
        let (n, from) = tokio::select! {
            r = link.socket.recv_from(&mut buf) => match r {
                Ok(x) => x,
                Err(_) => continue, // e.g. ICMP port unreachable reported on the socket
            },
            () = shutdown.cancelled() => return,
        };
        let mut reader = ::mavlink::MavlinkReader::new(&buf[..n]);
        let (mut frames, mut admitted) = (0, 0);
        while let Ok(raw) = reader.read_any_raw_message::<apm::MavMessage>() {
            frames += 1;
            if link.admit(&raw) {
                admitted += 1;
                commands::handle_frame(&link, &handle, &raw).await;
            }
        }
        if frames == 0 {
            link.stats.malformed.fetch_add(1, Ordering::Relaxed);
        } else if admitted > 0 {
            link.add_peer(from);
        }
    }
}

async fn status_texts(link: Arc<Link>, handle: Handle, shutdown: CancellationToken) {
    let mut rx = handle.subscribe();
    loop {
        let notice = tokio::select! {
            n = rx.recv() => n,
            () = shutdown.cancelled() => return,
        };
        let Ok(notice) = notice else { continue };
        let (severity, text) = match &notice {
            BusEvent::Run { event, .. } => {
                let sev = match event {
                    mluas_protocol::Event::Exit { status } if !status.is_success() => {
                        apm::MavSeverity::MAV_SEVERITY_CRITICAL
                    }
                    mluas_protocol::Event::Miss { .. } => apm::MavSeverity::MAV_SEVERITY_WARNING,
                    _ => apm::MavSeverity::MAV_SEVERITY_INFO,
                };
                (sev, event_text(event))
            }
            BusEvent::Mission { mission } => (
                apm::MavSeverity::MAV_SEVERITY_INFO,
                format!(
                    "mission: object x {:.1} z {:.1} v {:.2}",
                    mission.mission.object.x, mission.mission.object.z, mission.mission.cruise_speed
                ),
            ),
            BusEvent::Failsafe { active, .. } => (
                if *active {
                    apm::MavSeverity::MAV_SEVERITY_CRITICAL
                } else {
                    apm::MavSeverity::MAV_SEVERITY_NOTICE
                },
                if *active {
                    "failsafe: external controller silent".into()
                } else {
                    "failsafe cleared".into()
                },
            ),
        };
        let msgs = link.status_text(severity, &text);
        // The plan's items (see `mission`): reaching the swoop completes item 1, its end item 2.
        let reached = match &notice {
            BusEvent::Run { event: mluas_protocol::Event::PhaseChange { to, .. }, .. } => match to {
                mluas_protocol::Phase::Swoop => Some(1),
                mluas_protocol::Phase::Stabilise => Some(2),
                mluas_protocol::Phase::Reach => None,
            },
            _ => None,
        };
        for i in 0..4 {
            for msg in &msgs {
                link.send(i, msg);
            }
            if let Some(seq) = reached {
                link.send(i, &apm::MavMessage::MISSION_ITEM_REACHED(apm::MISSION_ITEM_REACHED_DATA { seq }));
            }
        }
    }
}

/// STATUSTEXT's text field, bytes.
const TEXT_LEN: usize = 50;

/// `text` cut at character boundaries into pieces of at most [`TEXT_LEN`] bytes; when it needs
/// more than one, the last piece is shorter than [`TEXT_LEN`] (an empty one if need be), which is
/// how a receiver knows the text is complete.
fn text_chunks(text: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = text;
    while rest.len() > TEXT_LEN {
        let cut = (0..=TEXT_LEN).rev().find(|&k| rest.is_char_boundary(k)).unwrap_or(0);
        let (head, tail) = rest.split_at(cut);
        out.push(head);
        rest = tail;
    }
    let last_full = rest.len() == TEXT_LEN && !out.is_empty();
    out.push(rest);
    if last_full {
        out.push("");
    }
    out
}

impl Link {
    /// `text` as STATUSTEXT: one message if it fits in 50 bytes, otherwise MAVLink 2 chunks (one
    /// nonzero `id`, `chunk_seq` from 0) that QGroundControl and MAVProxy put back together.
    pub fn status_text(&self, severity: apm::MavSeverity, text: &str) -> Vec<apm::MavMessage> {
        let chunks = text_chunks(text);
        let id = if chunks.len() == 1 {
            0
        } else {
            // Any nonzero id not used recently: the counter, skipping 0 when it wraps.
            let n = self.text_ids.fetch_add(1, Ordering::Relaxed);
            (n % u32::from(u16::MAX)) as u16 + 1
        };
        chunks
            .into_iter()
            .enumerate()
            .map(|(k, chunk)| {
                apm::MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
                    severity,
                    text: chunk.into(),
                    id,
                    chunk_seq: k as u8,
                })
            })
            .collect()
    }

    /// Sends `text` from vehicle `i` as STATUSTEXT ([`Link::status_text`]).
    pub fn send_text(&self, i: usize, severity: apm::MavSeverity, text: &str) {
        for msg in self.status_text(severity, text) {
            self.send(i, &msg);
        }
    }
}

/// The STATUSTEXT for an event of the run.
fn event_text(e: &mluas_protocol::Event) -> String {
    use mluas_protocol::Event;
    match e {
        Event::PhaseChange { t, to, .. } => format!("phase {} at t={t:.2}", to.name()),
        Event::Pick { t, hook, .. } => format!("pick hook {hook} at t={t:.2}"),
        Event::Miss { t, hook, closest_distance } => {
            format!("miss hook {hook} at t={t:.2} ({closest_distance:.2} m)")
        }
        Event::Exit { status } => format!("run {}", status.name()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_due_on_the_multiples_of_their_interval_whatever_ticks_are_skipped() {
        let (gps, pos, hb) = (Duration::from_millis(200), Duration::from_millis(100), Duration::from_secs(1));
        let mut prev = None;
        let mut sent = [0u32; 3];
        // 10 s of ticks, with a stall of 0.35 s at 3 s and the scheduler waking one tick late now and then.
        for k in (0..1000u64).filter(|k| !(300..335).contains(k) && k % 7 != 3) {
            let due = [due_on(prev, k, gps), due_on(prev, k, pos), due_on(prev, k, hb)];
            if due[0] {
                assert!(due[1], "tick {k}: every 200 ms is also a 100 ms multiple, so from the same state");
            }
            for (n, d) in sent.iter_mut().zip(due) {
                *n += u32::from(d);
            }
            prev = Some(k);
        }
        // The first pass sends everything; the stall costs the multiples inside it, once each.
        assert_eq!(sent, [1 + 49 - 1, 1 + 99 - 3, 1 + 9], "{sent:?}");
        assert!(!due_on(Some(5), 5, pos), "at most once per tick");
        assert!(due_on(Some(5), 6, Duration::from_millis(1)), "faster than the tick: every tick");
    }

    #[test]
    fn long_texts_are_cut_into_chunks_at_character_boundaries() {
        assert_eq!(text_chunks("short"), ["short"]);
        assert_eq!(text_chunks(&"a".repeat(50)), ["a".repeat(50)], "50 bytes fit in one");
        let long = format!("{}é{}", "a".repeat(49), "b".repeat(60));
        let chunks = text_chunks(&long);
        assert_eq!(chunks.concat(), long);
        assert_eq!(chunks[0].len(), 49, "the two-byte é does not fit in the first 50 bytes");
        assert!(chunks.iter().all(|c| c.len() <= TEXT_LEN));
        assert!(chunks.last().unwrap().len() < TEXT_LEN);
        let exact = "c".repeat(100);
        assert_eq!(text_chunks(&exact), [&exact[..50], &exact[50..], ""], "an empty chunk ends it");
    }
}
