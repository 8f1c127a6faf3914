//! The lockstep transport over UDP, for the controllers flight-software people already have: one
//! datagram each way per control tick, as ArduPilot's JSON SITL interface does (its port, 9002, by
//! default). No Zenoh on the controller's side: a socket and a JSON parser are all it needs.
//!
//! **The wire** (`docs/reference/lockstep.md`): each datagram is one message, as JSON or in the
//! binary layout of [`mluas_protocol::binary`].
//! - Controller → server: a [`ControlCommand`](mluas_protocol::streams::ControlCommand), read as
//!   the Zenoh transport reads it ([`crate::realtime::read_answer`]). `seq` 0 answers nothing: it
//!   is a hello, which asks for the requests. A controller silent for [`PEER_TIMEOUT`] is told no
//!   more, so an idle one says hello every second or so.
//! - Server → controller: each [`ControlRequest`](mluas_protocol::streams::ControlRequest), sent
//!   by the loop's thread itself to every controller heard from (at most [`MAX_PEERS`]; a new
//!   one takes the place of the one heard from longest ago), in the encoding of the last datagram
//!   it sent.
//!
//! The answers are read by a thread blocked on the socket (under the supervisor, through
//! `spawn_blocking`): a datagram wakes it, and it wakes the loop, with no async task between.
//!
//! The numbering, the owner binding (the first controller that answers a run flies it; another's
//! answers are refused and counted) and the failsafe (the request re-sent every timeout) are the
//! external controller's (`crate::realtime`), the same as over Zenoh. A malformed datagram is
//! dropped and counted and registers no one. UDP lockstep has no authentication: it serves open
//! access only (a protected server turns it off).
//!
//! **Owns:** the socket and the set of controllers heard. **Must not touch:** the simulation.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use std::net::UdpSocket;

use arc_swap::ArcSwap;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;
use socket2::SockRef;
use tokio_util::sync::CancellationToken;

use crate::config::LockstepConfig;
use crate::metrics::{Metrics, counter, gauge};
use crate::realtime::{Attached, Encodings, Handle, Payloads, RequestSink, Transports, read_answer};
use crate::supervise::Supervisor;

/// Most controllers told the requests at once.
pub const MAX_PEERS: usize = 8;
/// A controller not heard from for this long is told no more.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(5);
/// The longest datagram read; a longer one is cut, so it does not parse, and is dropped.
const MAX_DATAGRAM: usize = 2048;
/// How often silent controllers are forgotten.
const PRUNE_EVERY: Duration = Duration::from_secs(1);
/// Longest the reading thread waits for a datagram before it looks at the stop and the pruning.
const READ_TIMEOUT: Duration = Duration::from_millis(100);

/// The running UDP lockstep transport: dropping it detaches it from the loop and stops its reader
/// (a thread cannot be dropped as a task is: a server dropped without its shutdown, as a failed
/// test drops it, would otherwise leave it reading, and its runtime waiting for it).
pub struct LockstepUdp {
    local: SocketAddr,
    _attached: Attached,
    _stop: tokio_util::sync::DropGuard,
}

impl LockstepUdp {
    /// Binds `cfg.udp_listen`, attaches the transport to the loop's lockstep link and starts the
    /// thread that reads the answers (a supervised task); its counters go to `metrics`.
    pub fn start(
        cfg: &LockstepConfig,
        handle: Handle,
        transports: &Arc<Transports>,
        metrics: &mut Metrics,
        supervisor: &Supervisor,
    ) -> anyhow::Result<Self> {
        let listen = cfg.udp_listen;
        let socket = UdpSocket::bind(listen)
            .map_err(|e| anyhow::anyhow!("lockstep.udp_listen: cannot listen on {listen}: {e}"))?;
        // The reader blocks (a while at most); the loop's sends never do (`MSG_DONTWAIT`).
        socket.set_read_timeout(Some(READ_TIMEOUT))?;
        let local = socket.local_addr()?;
        let socket = Arc::new(socket);
        let stats = Arc::new(UdpStats::default());
        let peers = Arc::new(Peers::default());
        let sink = Sink { socket: socket.clone(), peers: peers.clone(), stats: stats.clone() };
        metrics.register(Box::new(UdpCollector(stats.clone(), peers.clone())));
        let stop = supervisor.shutdown().child_token();
        let reader = Reader { socket, handle, peers, stats, stop: stop.clone() };
        supervisor.spawn("lockstep.udp", move || {
            let reader = reader.clone();
            async move {
                // A panic of the thread is the task's: the supervisor counts it and restarts.
                if let Err(e) = tokio::task::spawn_blocking(move || reader.run()).await
                    && e.is_panic()
                {
                    std::panic::resume_unwind(e.into_panic());
                }
            }
        });
        tracing::info!(listen = %local, "lockstep over UDP");
        Ok(Self { local, _attached: transports.attach(sink), _stop: stop.drop_guard() })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }
}

/// A controller heard from: where it is and whether it reads the binary layout (it wrote its last
/// datagram in it).
type Peer = (SocketAddr, bool);

/// The controllers heard from: who is told the requests, and in which encoding.
#[derive(Default)]
struct Peers {
    /// (controller, last heard), at most [`MAX_PEERS`]; only the reading task changes it.
    heard: Mutex<Vec<(Peer, Instant)>>,
    /// The controllers, as the loop's thread reads them (never locked).
    told: ArcSwap<Vec<Peer>>,
}

impl Peers {
    /// `addr` was heard at `now`, writing `binary` or JSON: kept (in that encoding from now), or
    /// added (in the place of the one heard from longest ago when the set is full).
    fn heard(&self, addr: SocketAddr, binary: bool, now: Instant) {
        let mut heard = self.heard.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(p) = heard.iter_mut().find(|((a, _), _)| *a == addr) {
            let changed = p.0.1 != binary;
            *p = ((addr, binary), now);
            if changed {
                self.told.store(Arc::new(heard.iter().map(|(p, _)| *p).collect()));
            }
            return;
        }
        if heard.len() >= MAX_PEERS
            && let Some(oldest) = heard.iter().enumerate().min_by_key(|(_, (_, t))| *t).map(|(k, _)| k)
        {
            heard.swap_remove(oldest);
        }
        heard.push(((addr, binary), now));
        self.told.store(Arc::new(heard.iter().map(|(p, _)| *p).collect()));
    }

    /// Forgets the controllers silent for [`PEER_TIMEOUT`] at `now`.
    fn prune(&self, now: Instant) {
        let mut heard = self.heard.lock().unwrap_or_else(PoisonError::into_inner);
        let before = heard.len();
        heard.retain(|(_, t)| now.saturating_duration_since(*t) < PEER_TIMEOUT);
        if heard.len() != before {
            self.told.store(Arc::new(heard.iter().map(|(p, _)| *p).collect()));
        }
    }
}

/// The transport's side of the loop's link: each request to every controller heard, in its
/// encoding.
struct Sink {
    socket: Arc<UdpSocket>,
    peers: Arc<Peers>,
    stats: Arc<UdpStats>,
}

impl RequestSink for Sink {
    fn wants(&self) -> Encodings {
        let told = self.peers.told.load();
        Encodings { json: told.iter().any(|(_, b)| !b), binary: told.iter().any(|(_, b)| *b) }
    }

    fn send(&self, request: &Payloads<'_>) {
        let socket = SockRef::from(&*self.socket);
        for &(addr, binary) in self.peers.told.load().iter() {
            let payload = if binary { request.binary } else { request.json };
            // Empty: it changed encoding since the request was written; the failsafe re-sends.
            let sent = !payload.is_empty()
                && socket.send_to_with_flags(payload, &addr.into(), libc::MSG_DONTWAIT).is_ok();
            let counter = if sent { &self.stats.sent } else { &self.stats.send_failed };
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The reading thread's share: every datagram read, a controller's answer to the loop, a hello
/// registering its sender, anything else dropped and counted.
#[derive(Clone)]
struct Reader {
    socket: Arc<UdpSocket>,
    handle: Handle,
    peers: Arc<Peers>,
    stats: Arc<UdpStats>,
    stop: CancellationToken,
}

impl Reader {
    /// Reads until the server stops.
    fn run(&self) {
        let mut buf = [0u8; MAX_DATAGRAM];
        let mut pruned = Instant::now();
        while !self.stop.is_cancelled() {
            let got = self.socket.recv_from(&mut buf);
            let now = Instant::now();
            if now.duration_since(pruned) >= PRUNE_EVERY {
                self.peers.prune(now);
                pruned = now;
            }
            // Timed out, or an ICMP "port unreachable" for an earlier send (a controller gone),
            // which Linux reports on the next read: nothing was received.
            let Ok((n, from)) = got else { continue };
            self.stats.received.fetch_add(1, Ordering::Relaxed);
            match read_answer(&buf[..n]) {
                Ok(cmd) => {
                    self.peers.heard(from, mluas_protocol::binary::is_binary(&buf[..n]), now);
                    if cmd.seq != 0 {
                        self.handle.send_control(cmd);
                    }
                }
                Err(e) => {
                    self.stats.rejected.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(%from, problem = %e.0.detail, "lockstep datagram dropped");
                }
            }
        }
    }
}

/// The transport's counters.
#[derive(Debug, Default)]
struct UdpStats {
    received: AtomicU64,
    rejected: AtomicU64,
    sent: AtomicU64,
    send_failed: AtomicU64,
}

/// The UDP lockstep transport's metric source.
struct UdpCollector(Arc<UdpStats>, Arc<Peers>);

impl std::fmt::Debug for UdpCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("UdpCollector")
    }
}

impl Collector for UdpCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let s = &self.0;
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        counter(&mut e, "lockstep_udp_received", "UDP lockstep datagrams received", n(&s.received))?;
        counter(
            &mut e,
            "lockstep_udp_rejected",
            "UDP lockstep datagrams dropped: not a control command (bad JSON or binary layout, wrong shape, too long)",
            n(&s.rejected),
        )?;
        counter(&mut e, "lockstep_udp_sent", "UDP lockstep requests sent (one per controller)", n(&s.sent))?;
        counter(
            &mut e,
            "lockstep_udp_send_failed",
            "UDP lockstep requests that could not be sent",
            n(&s.send_failed),
        )?;
        let peers = self.1.told.load().len() as f64;
        gauge(&mut e, "lockstep_udp_controllers", "Controllers the UDP lockstep requests go to", None, peers)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mluas_protocol::streams::ControlRequest;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn the_controllers_told_are_bounded_refreshed_and_forgotten_when_silent() {
        let peers = Peers::default();
        let t0 = Instant::now();
        for k in 0..MAX_PEERS as u16 {
            peers.heard(addr(1000 + k), false, t0 + Duration::from_millis(k.into()));
        }
        peers.heard(addr(1000), true, t0 + Duration::from_secs(1));
        peers.heard(addr(2000), false, t0 + Duration::from_secs(2));
        let told = peers.told.load();
        assert_eq!(told.len(), MAX_PEERS);
        assert!(told.contains(&(addr(2000), false)), "added");
        assert!(told.contains(&(addr(1000), true)), "refreshed, so kept, in the encoding it wrote last");
        assert!(!told.iter().any(|(a, _)| *a == addr(1001)), "the one heard from longest ago made room");
        peers.prune(t0 + Duration::from_secs(1) + PEER_TIMEOUT);
        assert_eq!(**peers.told.load(), [(addr(2000), false)], "the silent ones are forgotten");
    }

    #[test]
    fn dropping_the_transport_stops_its_reader_so_its_runtime_can_end() {
        // A server dropped without its shutdown (a failed test's): the supervisor never stops.
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
        let (handle, _thread) = crate::realtime::paused_loop(None);
        let (supervisor, mut metrics) =
            (Supervisor::new(CancellationToken::new()), Metrics::new(handle.clone()));
        let cfg = LockstepConfig { udp_listen: addr(0), ..LockstepConfig::default() };
        let udp = rt
            .block_on(async { LockstepUdp::start(&cfg, handle, &Arc::default(), &mut metrics, &supervisor) })
            .unwrap();
        std::thread::sleep(Duration::from_millis(200)); // the reader is reading
        drop(udp);
        let t0 = Instant::now();
        rt.shutdown_timeout(Duration::from_secs(5)); // returns at the timeout if a thread still runs
        assert!(
            t0.elapsed() < Duration::from_secs(4),
            "the reader outlived its transport: {:?}",
            t0.elapsed()
        );
    }

    /// A paused loop with the UDP transport attached, and a controller's socket connected to it.
    async fn rig()
    -> (LockstepUdp, Handle, Metrics, Supervisor, crate::realtime::LoopThread, tokio::net::UdpSocket) {
        let transports = Arc::new(Transports::default());
        let link = crate::realtime::LockstepLink {
            transports: transports.clone(),
            timeout: Duration::from_secs(5),
            spin: Duration::ZERO,
        };
        let (handle, thread) = crate::realtime::paused_loop(Some(link));
        let supervisor = Supervisor::new(CancellationToken::new());
        let mut metrics = Metrics::new(handle.clone());
        let cfg = LockstepConfig { udp_listen: addr(0), ..LockstepConfig::default() };
        let udp = LockstepUdp::start(&cfg, handle.clone(), &transports, &mut metrics, &supervisor).unwrap();
        let ctl = tokio::net::UdpSocket::bind(addr(0)).await.unwrap();
        ctl.connect(udp.local_addr()).await.unwrap();
        (udp, handle, metrics, supervisor, thread, ctl)
    }

    async fn recv(ctl: &tokio::net::UdpSocket) -> Vec<u8> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = tokio::time::timeout(Duration::from_secs(5), ctl.recv(&mut buf)).await.unwrap().unwrap();
        buf[..n].to_vec()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_hello_gets_the_requests_an_answer_steps_the_run_and_garbage_is_counted() {
        let (_udp, handle, metrics, supervisor, _thread, ctl) = rig().await;
        ctl.send(b"{not json").await.unwrap();
        ctl.send(br#"{"seq": 0, "u": [0, 0, 0, 0, 0]}"#).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        handle.request(crate::realtime::Command::Resume).await.unwrap();
        let next = async || serde_json::from_slice::<ControlRequest>(&recv(&ctl).await).unwrap();
        let req = next().await;
        assert_eq!((req.seq, req.run), (1, 1));
        let answer = serde_json::json!({"seq": req.seq, "u": [0.0, 30.0, 0.0, 0.0, 0.0]});
        ctl.send(answer.to_string().as_bytes()).await.unwrap();
        assert_eq!(next().await.seq, 2, "answered: the run stepped and asks for the next tick");
        let text = metrics.encode();
        assert!(text.contains("mluas_lockstep_udp_rejected_total 1"), "{text}");
        assert!(text.contains("mluas_lockstep_udp_controllers 1"), "{text}");
        supervisor.shutdown().cancel();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_controller_writing_binary_is_sent_binary_and_its_binary_answer_steps_the_run() {
        use mluas_protocol::binary;
        use mluas_protocol::streams::ControlCommand;
        let (_udp, handle, metrics, supervisor, _thread, ctl) = rig().await;
        let command = |seq, controller: &str| {
            let mut b = Vec::new();
            binary::write_command(
                &ControlCommand { seq, u: [0.0, 30.0, 0.0, 0.0, 0.0], controller: Some(controller.into()) },
                &mut b,
            );
            b
        };
        let mut bad = command(0, "pilot");
        bad[4] = 9; // version 9
        ctl.send(&bad).await.unwrap();
        ctl.send(&command(0, "pilot")).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        handle.request(crate::realtime::Command::Resume).await.unwrap();
        let req = binary::read_request(&recv(&ctl).await).expect("a binary request");
        assert_eq!((req.seq, req.run), (1, 1));
        ctl.send(&command(req.seq, "pilot")).await.unwrap();
        let next = binary::read_request(&recv(&ctl).await).unwrap();
        assert_eq!(
            (next.seq, next.controller.as_deref()),
            (2, Some("pilot")),
            "stepped; bound to the binary answerer"
        );
        // A JSON datagram from the same controller: JSON from then on.
        let answer =
            serde_json::json!({"seq": next.seq, "u": [0.0, 30.0, 0.0, 0.0, 0.0], "controller": "pilot"});
        ctl.send(answer.to_string().as_bytes()).await.unwrap();
        let third: ControlRequest = serde_json::from_slice(&recv(&ctl).await).expect("JSON again");
        assert_eq!(third.seq, 3);
        let text = metrics.encode();
        assert!(text.contains("mluas_lockstep_udp_rejected_total 1"), "the wrong version is counted: {text}");
        supervisor.shutdown().cancel();
    }
}
