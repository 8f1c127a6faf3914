//! The link: how frames leave and arrive. One UDP socket for every UDP peer, the TCP clients'
//! queues ([`super::peers`]), signing, the telemetry log and the link's counters.
//!
//! A message is serialised once; each peer gets it framed with its own next sequence number for
//! the sending vehicle (ground stations count loss per system id), signed when signing is on. A
//! broadcast goes to every peer; a reply ([`Link::send_to`]) to the asker alone. Sending never
//! waits: a full socket buffer or client queue drops the frame, as UDP would, and counts it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkVersion, Message, MessageData};
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;
use tokio::net::UdpSocket;

use super::impairment::{Fate, Impairment, Target};
use super::peers::{Delivery, PeerKey, Peers};
use super::signing::{Signing, Verdict};
use super::tlog::Tlog;
use crate::metrics::counter;
use crate::recording::Recorder;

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
    /// Frames dropped for a UDP peer: the socket's send buffer was full.
    pub udp_dropped: AtomicU64,
    /// Replies not sent: the datagram that asked had used its reply budget.
    pub replies_dropped: AtomicU64,
    /// Datagrams dropped: their peer's command worker had a full queue.
    pub worker_dropped: AtomicU64,
    /// Peers forgotten after [`super::peers::PEER_TIMEOUT`] of silence.
    pub peers_expired: AtomicU64,
    /// TCP clients refused: a full house, none of them idle.
    pub tcp_refused: AtomicU64,
    /// Protected access: unsigned frames that asked for a change, refused.
    pub unsigned_changes_refused: AtomicU64,
    /// Frames dropped with signing on: MAVLink 1 or unsigned MAVLink 2.
    pub unsigned_rejected: AtomicU64,
    /// Frames dropped with signing on: a wrong signature or a replayed timestamp.
    pub bad_signature: AtomicU64,
    /// Frames lost to an injected link fault (down, lossy, or too many held back), both ways.
    pub link_fault_dropped: AtomicU64,
    /// Frames delayed by an injected link fault, both ways.
    pub link_fault_delayed: AtomicU64,
}

/// What an admitted frame may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Anything (signed with the key, or no key is set in open access).
    Trusted,
    /// Protected access, an unsigned frame: what changes nothing is handled, a change refused.
    ReadOnly,
}

/// The socket, the peers, signing and the log.
pub struct Link {
    /// The UDP socket.
    pub socket: UdpSocket,
    /// Everyone who gets frames, each numbering them itself.
    pub peers: Peers,
    /// MAVLink 2 signing.
    pub signing: Signing,
    base: u8,
    /// Counters (shared with `/metrics`).
    pub stats: Arc<LinkStats>,
    logs: FrameLogs,
    /// Protected access (signing cannot be turned off; unsigned frames may only read).
    pub protected: bool,
    /// Protected: unsigned frames that change nothing are handled.
    unsigned_reads: bool,
    /// What the injected link faults do to frames.
    pub impairment: Impairment,
}

/// Where every frame sent and received goes: the tlog and the MCAP recording, each when on.
#[derive(Default)]
pub struct FrameLogs {
    /// The telemetry log (`mavlink.tlog`).
    pub tlog: Option<Tlog>,
    /// The MCAP recording (`record.path`).
    pub recorder: Option<Arc<Recorder>>,
}

impl FrameLogs {
    fn on(&self) -> bool {
        self.tlog.is_some() || self.recorder.is_some()
    }

    /// Queues `frame` for each (never waits).
    fn write(&self, frame: &[u8]) {
        if let Some(tlog) = &self.tlog {
            tlog.write(frame);
        }
        if let Some(rec) = &self.recorder {
            rec.frame(frame);
        }
    }
}

/// Frames `payload` of message `msg_id` as MAVLink 2 from `header`. With `signed`, the signed
/// flag is set and the 13 signature bytes are left zero for [`Signing::sign`].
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
#[cfg(test)]
pub fn encode(header: MavHeader, msg: &apm::MavMessage, signed: bool) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let n = msg.ser(MavlinkVersion::V2, &mut payload);
    frame(header, msg.message_id(), &payload[..n], signed)
}

impl Link {
    /// A link on `socket` for the four vehicles from system id `base`, sending to `outputs` and
    /// to every peer it hears from.
    pub fn new(
        socket: UdpSocket,
        outputs: &[SocketAddr],
        base: u8,
        signing: Signing,
        logs: FrameLogs,
        access: crate::config::access::AccessConfig,
    ) -> Self {
        Self {
            socket,
            peers: Peers::with_outputs(outputs),
            signing,
            base,
            stats: Arc::default(),
            logs,
            protected: access.protected(),
            unsigned_reads: access.mavlink_unsigned_reads,
            impairment: Impairment::default(),
        }
    }

    /// The vehicle index 0..4 of system id `sysid`, if it is one of ours.
    pub fn vehicle(&self, sysid: u8) -> Option<usize> {
        sysid.checked_sub(self.base).map(usize::from).filter(|&i| i < 4)
    }

    /// The system id of vehicle `i` (0..4).
    pub fn sysid(&self, i: usize) -> u8 {
        self.base + i as u8
    }

    /// The vehicles a message with `target` addresses (0: all four).
    pub fn targets(&self, target: u8) -> Vec<usize> {
        if target == 0 { (0..4).collect() } else { self.vehicle(target).into_iter().collect() }
    }

    /// Sends `msg` from vehicle `i` to every output and peer.
    pub fn send(&self, i: usize, msg: &apm::MavMessage) {
        self.deliver(i, msg, None);
    }

    /// Sends `msg` from vehicle `i` to peer `to` alone (a reply to what it asked).
    pub fn send_to(&self, to: PeerKey, i: usize, msg: &apm::MavMessage) {
        self.deliver(i, msg, Some(to));
    }

    fn deliver(&self, i: usize, msg: &apm::MavMessage, to: Option<PeerKey>) {
        let mut payload = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut payload);
        self.deliver_raw(i, msg.message_id(), &payload[..n], to);
    }

    /// Sends a raw payload of message `msg_id` from vehicle `i` to every peer (`to`: `None`) or to
    /// one: framed for each with its next sequence number, signed when signing is on, without
    /// waiting.
    pub fn deliver_raw(&self, i: usize, msg_id: u32, payload: &[u8], to: Option<PeerKey>) {
        let signed = self.signing.enabled();
        let build = |seq: u8| {
            let header = MavHeader { system_id: u32::from(self.sysid(i)), component_id: 1, sequence: seq };
            let mut bytes = frame(header, msg_id, payload, signed);
            if signed {
                self.signing.sign(&mut bytes);
            }
            bytes
        };
        self.stats.sent.fetch_add(1, Ordering::Relaxed);
        let verdict = self.impaired(true);
        let mut log = |seq: u8| self.logs.write(&build(seq));
        self.peers.each(
            i,
            to,
            |seq, delivery| match (verdict, delivery) {
                // Lost on the (injected) lossy link: its number with it, as a radio loses frames.
                (Fate::Drop, _) => true,
                (Fate::Delay(d), delivery) => {
                    let to = match delivery {
                        Delivery::Udp(addr) => Target::Udp(addr),
                        Delivery::Tcp(outbox) => Target::Tcp(outbox.clone()),
                    };
                    if !self.impairment.hold(d, build(seq).into(), to) {
                        self.stats.link_fault_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    true
                }
                // Best effort, as UDP: a ground station that is not there yet loses nothing of ours.
                (Fate::Pass, Delivery::Udp(addr)) => match self.socket.try_send_to(&build(seq), addr) {
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        self.stats.udp_dropped.fetch_add(1, Ordering::Relaxed);
                        false
                    }
                    // Sent, or refused by the network (no one listening there yet): numbered.
                    _ => true,
                },
                (Fate::Pass, Delivery::Tcp(outbox)) => {
                    let queued = outbox.try_send(build(seq).into()).is_ok();
                    if !queued {
                        self.stats.tcp_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    queued
                }
            },
            self.logs.on().then_some(&mut log as &mut dyn FnMut(u8)),
        );
    }

    /// The injected link faults' verdict on a frame sent (`downlink`) or received, counted.
    pub fn impaired(&self, downlink: bool) -> Fate {
        let verdict = self.impairment.judge(downlink);
        match verdict {
            Fate::Drop => self.stats.link_fault_dropped.fetch_add(1, Ordering::Relaxed),
            Fate::Delay(_) => self.stats.link_fault_delayed.fetch_add(1, Ordering::Relaxed),
            Fate::Pass => 0,
        };
        verdict
    }

    /// Admits a received frame: logs it (SETUP_SIGNING excepted: it carries the key), and checks
    /// it against the signing policy of the access model ([`crate::config::access`]). `None`: dropped and
    /// counted, not to be handled.
    pub fn admit(&self, raw: &MAVLinkMessageRaw) -> Option<Admission> {
        let bytes = match raw {
            MAVLinkMessageRaw::V1(f) => f.raw_bytes(),
            MAVLinkMessageRaw::V2(f) => f.raw_bytes(),
        };
        if raw.message_id() != apm::SETUP_SIGNING_DATA::ID {
            self.logs.write(bytes);
        }
        let (counter, admission) = match self.signing.check(raw) {
            Verdict::Signed => (&self.stats.received, Some(Admission::Trusted)),
            Verdict::Unsigned if !self.signing.enabled() => (&self.stats.received, Some(Admission::Trusted)),
            Verdict::Unsigned if self.protected && self.unsigned_reads => {
                (&self.stats.received, Some(Admission::ReadOnly))
            }
            Verdict::Unsigned => (&self.stats.unsigned_rejected, None),
            Verdict::BadSignature => (&self.stats.bad_signature, None),
        };
        counter.fetch_add(1, Ordering::Relaxed);
        admission
    }

    /// Writes out and closes the telemetry log, if there is one.
    pub fn close_log(&self) {
        if let Some(tlog) = &self.logs.tlog {
            tlog.close();
        }
    }

    /// The counter of records the telemetry log dropped (its queue was full).
    pub fn log_dropped(&self) -> Arc<AtomicU64> {
        self.logs.tlog.as_ref().map_or_else(Arc::default, |t| t.dropped.clone())
    }
}

/// The link's metric source: its counters, and the telemetry log's dropped records.
#[derive(Debug)]
pub struct LinkCollector(pub Arc<LinkStats>, pub Arc<AtomicU64>);

impl Collector for LinkCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let m = &self.0;
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let rows = [
            ("mavlink_frames_sent", "MAVLink frames sent", get(&m.sent)),
            ("mavlink_frames_received", "Valid MAVLink frames received", get(&m.received)),
            ("mavlink_malformed", "Datagrams dropped: no valid MAVLink frame", get(&m.malformed)),
            (
                "mavlink_tcp_discarded_bytes",
                "TCP stream bytes in no valid MAVLink frame",
                get(&m.tcp_discarded_bytes),
            ),
            ("mavlink_tcp_dropped", "Frames dropped for a slow TCP client", get(&m.tcp_dropped)),
            (
                "mavlink_unsigned_rejected",
                "Frames dropped with signing on: unsigned or MAVLink 1",
                get(&m.unsigned_rejected),
            ),
            (
                "mavlink_bad_signature",
                "Frames dropped with signing on: wrong signature or replayed timestamp",
                get(&m.bad_signature),
            ),
            (
                "mavlink_link_fault_dropped",
                "Frames lost to an injected link fault (down, lossy, or too many held back)",
                get(&m.link_fault_dropped),
            ),
            (
                "mavlink_link_fault_delayed",
                "Frames delayed by an injected link fault",
                get(&m.link_fault_delayed),
            ),
            ("mavlink_udp_dropped", "Frames dropped: a UDP send buffer was full", get(&m.udp_dropped)),
            (
                "mavlink_replies_dropped",
                "Replies not sent: the asking datagram had used its reply budget",
                get(&m.replies_dropped),
            ),
            (
                "mavlink_worker_dropped",
                "Datagrams dropped: their peer's command queue was full",
                get(&m.worker_dropped),
            ),
            ("mavlink_peers_expired", "Peers forgotten after 30 s of silence", get(&m.peers_expired)),
            ("mavlink_tcp_refused", "TCP clients refused: a full house, none idle", get(&m.tcp_refused)),
            (
                "mavlink_unsigned_changes_refused",
                "Protected access: unsigned frames that asked for a change, refused",
                get(&m.unsigned_changes_refused),
            ),
            (
                "mavlink_tlog_dropped",
                "Telemetry-log records dropped: its queue was full",
                self.1.load(Ordering::Relaxed),
            ),
        ];
        for (name, help, value) in rows {
            counter(&mut e, name, help, value)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_carry_the_crc_the_dialect_expects() {
        let msg = apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        let bytes = encode(MavHeader { system_id: 2, component_id: 1, sequence: 9 }, &msg, false);
        let mut r = ::mavlink::MavlinkReader::new(&bytes[..]);
        let (h, m) = r.read_any_message::<apm::MavMessage>().unwrap();
        assert_eq!((h.system_id, h.component_id, h.sequence), (2, 1, 9));
        assert_eq!(m, msg);
    }
}
