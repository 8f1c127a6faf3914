//! Who gets the frames, each a bounded set: the configured UDP outputs (fixed), the UDP peers
//! (every address that has sent a valid frame) and the TCP clients. Each peer numbers every
//! vehicle's frames itself, so a reply sent to one peer alone leaves no gap in another's sequence
//! (ground stations count loss per system id), as each link of a real autopilot does.
//!
//! Bounds, so that no client locks the others out:
//! - at most [`MAX_PEERS`] UDP peers: a new one takes the place of the one heard from longest ago,
//!   so a new ground station always gets its streams;
//! - at most [`MAX_PEERS`] TCP clients: a new one takes the place of the one silent longest if it
//!   has been silent for [`IDLE_EVICT`], otherwise it is refused (a flood of connections cannot
//!   push out ground stations that talk);
//! - a UDP peer or TCP client silent for [`PEER_TIMEOUT`] is forgotten (closed). Ground stations
//!   send a HEARTBEAT every second; a script that only listens must send something now and then.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use super::Job;

/// Most UDP peers, and most TCP clients, served at once.
pub const MAX_PEERS: usize = 16;
/// A peer silent this long is forgotten.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(30);
/// A full house of TCP clients gives way to a new one only if one has been silent this long.
pub const IDLE_EVICT: Duration = Duration::from_secs(5);

/// A peer, as handlers name it to reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PeerKey {
    /// A UDP address (an output or a peer).
    Udp(SocketAddr),
    /// A TCP client, by its connection number.
    Tcp(u64),
}

/// A TCP client's queue of frames to write.
pub type Outbox = mpsc::Sender<Arc<[u8]>>;

/// Where a peer's frames go.
enum Route {
    Udp(SocketAddr),
    Tcp { outbox: Outbox, close: CancellationToken },
}

struct Peer {
    key: PeerKey,
    route: Route,
    /// Next sequence number of each vehicle's frames to this peer.
    seq: [u8; 4],
    last_heard: Instant,
    /// A configured output: never expires.
    fixed: bool,
    /// The peer's command worker (UDP peers).
    worker: Option<mpsc::Sender<Job>>,
}

/// One frame's delivery to one peer.
pub enum Delivery<'a> {
    /// Send to this address.
    Udp(SocketAddr),
    /// Queue for this client.
    Tcp(&'a Outbox),
}

#[derive(Default)]
struct Inner {
    peers: Vec<Peer>,
    next_tcp: u64,
    /// The telemetry log's own numbering.
    log_seq: [u8; 4],
}

/// Every peer, behind one lock.
#[derive(Default)]
pub struct Peers {
    inner: Mutex<Inner>,
}

/// Why a TCP client was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Full;

impl Peers {
    /// The peers of the configured outputs.
    pub fn with_outputs(outputs: &[SocketAddr]) -> Self {
        let now = Instant::now();
        let peers = outputs
            .iter()
            .map(|&a| Peer {
                key: PeerKey::Udp(a),
                route: Route::Udp(a),
                seq: [0; 4],
                last_heard: now,
                fixed: true,
                worker: None,
            })
            .collect();
        Self { inner: Mutex::new(Inner { peers, ..Inner::default() }) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// `addr` sent a valid frame at `now`: it is (or becomes) a peer. A new peer in a full house
    /// takes the place of the one heard from longest ago. Returns its command worker's queue, made
    /// by `spawn` if it has none yet (or its worker has ended).
    pub fn heard_udp(
        &self,
        addr: SocketAddr,
        now: Instant,
        spawn: impl FnOnce() -> mpsc::Sender<Job>,
    ) -> mpsc::Sender<Job> {
        let mut inner = self.lock();
        let key = PeerKey::Udp(addr);
        let at = match inner.peers.iter().position(|p| p.key == key) {
            Some(k) => k,
            None => {
                let learned = |p: &Peer| !p.fixed && matches!(p.route, Route::Udp(_));
                if inner.peers.iter().filter(|p| learned(p)).count() >= MAX_PEERS
                    && let Some(oldest) = inner
                        .peers
                        .iter()
                        .enumerate()
                        .filter(|(_, p)| learned(p))
                        .min_by_key(|(_, p)| p.last_heard)
                        .map(|(k, _)| k)
                {
                    let gone = inner.peers.remove(oldest);
                    tracing::info!(peer = ?gone.key, "mavlink: a new UDP peer takes the place of the one heard from longest ago");
                }
                inner.peers.push(Peer {
                    key,
                    route: Route::Udp(addr),
                    seq: [0; 4],
                    last_heard: now,
                    fixed: false,
                    worker: None,
                });
                inner.peers.len() - 1
            }
        };
        let peer = &mut inner.peers[at];
        peer.last_heard = now;
        match &peer.worker {
            Some(w) if !w.is_closed() => w.clone(),
            _ => {
                let w = spawn();
                peer.worker = Some(w.clone());
                w
            }
        }
    }

    /// A TCP client connects at `now`: its key, or [`Full`] when [`MAX_PEERS`] clients are
    /// connected and none has been silent for [`IDLE_EVICT`] (the one silent longest is closed to
    /// make room if one has).
    pub fn add_tcp(&self, outbox: Outbox, close: CancellationToken, now: Instant) -> Result<PeerKey, Full> {
        let mut inner = self.lock();
        let is_tcp = |p: &Peer| matches!(p.route, Route::Tcp { .. });
        if inner.peers.iter().filter(|p| is_tcp(p)).count() >= MAX_PEERS {
            let idlest = inner
                .peers
                .iter()
                .enumerate()
                .filter(|(_, p)| is_tcp(p))
                .min_by_key(|(_, p)| p.last_heard)
                .map(|(k, p)| (k, now.saturating_duration_since(p.last_heard)));
            match idlest {
                Some((k, silent)) if silent >= IDLE_EVICT => {
                    let gone = inner.peers.remove(k);
                    if let Route::Tcp { close, .. } = gone.route {
                        close.cancel();
                    }
                    tracing::info!(peer = ?gone.key, silent = ?silent, "mavlink tcp: the client silent longest gives way to a new one");
                }
                _ => return Err(Full),
            }
        }
        inner.next_tcp += 1;
        let key = PeerKey::Tcp(inner.next_tcp);
        inner.peers.push(Peer {
            key,
            route: Route::Tcp { outbox, close },
            seq: [0; 4],
            last_heard: now,
            fixed: false,
            worker: None,
        });
        Ok(key)
    }

    /// `key` was heard from at `now`.
    pub fn heard(&self, key: PeerKey, now: Instant) {
        if let Some(p) = self.lock().peers.iter_mut().find(|p| p.key == key) {
            p.last_heard = now;
        }
    }

    /// Forgets `key` (a TCP client that has gone).
    pub fn remove(&self, key: PeerKey) {
        self.lock().peers.retain(|p| p.key != key);
    }

    /// Forgets the peers silent for [`PEER_TIMEOUT`] at `now` (TCP clients are closed); how many.
    pub fn expire(&self, now: Instant) -> usize {
        let mut inner = self.lock();
        let before = inner.peers.len();
        inner.peers.retain(|p| {
            let keep = p.fixed || now.saturating_duration_since(p.last_heard) < PEER_TIMEOUT;
            if !keep {
                if let Route::Tcp { close, .. } = &p.route {
                    close.cancel();
                }
                tracing::info!(peer = ?p.key, "mavlink: peer silent for {PEER_TIMEOUT:?}, forgotten");
            }
            keep
        });
        before - inner.peers.len()
    }

    /// Numbers a frame of vehicle `i` for every peer (`to`: `None`), or for peer `to` alone, and
    /// hands `deliver` each peer's sequence number and route; then numbers the telemetry log's copy
    /// and hands it `log` (when `log` is given). A number is used only when `deliver` says the frame
    /// left (or was lost on the way, as a lossy link loses it): one this server never sent (its
    /// socket's buffer full) is given to the next frame, so each peer's numbers stay contiguous.
    pub fn each(
        &self,
        i: usize,
        to: Option<PeerKey>,
        mut deliver: impl FnMut(u8, Delivery<'_>) -> bool,
        log: Option<&mut dyn FnMut(u8)>,
    ) {
        let mut inner = self.lock();
        for p in inner.peers.iter_mut().filter(|p| to.is_none_or(|k| k == p.key)) {
            let seq = p.seq[i];
            let sent = match &p.route {
                Route::Udp(a) => deliver(seq, Delivery::Udp(*a)),
                Route::Tcp { outbox, .. } => deliver(seq, Delivery::Tcp(outbox)),
            };
            if sent {
                p.seq[i] = seq.wrapping_add(1);
            }
        }
        if let Some(log) = log {
            let seq = inner.log_seq[i];
            inner.log_seq[i] = seq.wrapping_add(1);
            log(seq);
        }
    }

    /// How many peers of each kind: (UDP outputs and peers, TCP clients).
    #[cfg(test)]
    pub fn counts(&self) -> (usize, usize) {
        let inner = self.lock();
        let tcp = inner.peers.iter().filter(|p| matches!(p.route, Route::Tcp { .. })).count();
        (inner.peers.len() - tcp, tcp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    fn worker() -> mpsc::Sender<Job> {
        mpsc::channel(1).0
    }

    #[test]
    fn a_new_udp_peer_takes_the_place_of_the_one_heard_from_longest_ago() {
        let peers = Peers::with_outputs(&[addr(14550)]);
        let t0 = Instant::now();
        for k in 0..20u16 {
            peers.heard_udp(addr(20_000 + k), t0 + Duration::from_millis(u64::from(k)), worker);
        }
        let (udp, _) = peers.counts();
        assert_eq!(udp, 1 + MAX_PEERS, "the output and the 16 latest");
        let mut seen = Vec::new();
        peers.each(
            0,
            None,
            |_, d| {
                if let Delivery::Udp(a) = d {
                    seen.push(a.port());
                }
                true
            },
            None,
        );
        assert!(seen.contains(&14550) && seen.contains(&20_019) && !seen.contains(&20_003), "{seen:?}");
        assert_eq!(peers.expire(t0 + PEER_TIMEOUT + Duration::from_secs(1)), MAX_PEERS, "outputs stay");
    }

    #[test]
    fn each_peer_numbers_its_own_frames_so_a_reply_leaves_no_gap_elsewhere() {
        let peers = Peers::with_outputs(&[addr(1), addr(2)]);
        let mut seqs = Vec::new();
        let mut sent = |s| {
            seqs.push(s);
            true
        };
        peers.each(0, None, |s, _| sent(s), None);
        peers.each(0, Some(PeerKey::Udp(addr(2))), |s, _| sent(s), None);
        peers.each(0, None, |s, _| sent(s), None);
        assert_eq!(seqs, [0, 0, 1, 1, 2], "peer 1 sees 0, 1; peer 2 sees 0, 1, 2");
        // A frame that could not be sent to peer 1 (its socket buffer full) leaves its number free.
        let mut got = Vec::new();
        peers.each(
            0,
            None,
            |s, d| {
                let to_peer_1 = matches!(d, Delivery::Udp(a) if a == addr(1));
                got.push((to_peer_1, s));
                !to_peer_1
            },
            None,
        );
        peers.each(
            0,
            None,
            |s, d| {
                got.push((matches!(d, Delivery::Udp(a) if a == addr(1)), s));
                true
            },
            None,
        );
        assert_eq!(got, [(true, 2), (false, 3), (true, 2), (false, 4)], "peer 1's next frame is 2, no gap");
    }

    #[test]
    fn a_full_house_of_tcp_clients_gives_way_only_to_idle_ones() {
        let peers = Peers::default();
        let t0 = Instant::now();
        let closes: Vec<_> = (0..MAX_PEERS).map(|_| CancellationToken::new()).collect();
        for c in &closes {
            peers.add_tcp(mpsc::channel(1).0, c.clone(), t0).unwrap();
        }
        let fresh = CancellationToken::new();
        assert_eq!(peers.add_tcp(mpsc::channel(1).0, fresh.clone(), t0 + Duration::from_secs(1)), Err(Full));
        peers.heard(PeerKey::Tcp(2), t0 + Duration::from_secs(6));
        assert!(peers.add_tcp(mpsc::channel(1).0, fresh, t0 + IDLE_EVICT + Duration::from_secs(1)).is_ok());
        assert!(closes[0].is_cancelled(), "the first, silent longest, was closed");
        assert!(!closes[1].is_cancelled(), "one that talked stays");
    }
}
