//! The link: how frames leave and arrive. One UDP socket for every UDP peer, the TCP clients'
//! queues, one sequence counter per vehicle, signing, the telemetry log and the link's counters.
//!
//! A frame is serialised once, with its vehicle's next sequence number, signed when signing is on,
//! and the same bytes go to every peer (ground stations count loss per system id, so each vehicle
//! numbers its own frames). Sending never waits: a full socket buffer or client queue drops the
//! frame, as UDP would.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkVersion, Message};
use prometheus_client::collector::Collector;
use prometheus_client::encoding::DescriptorEncoder;
use tokio::net::UdpSocket;

use super::peers::{TcpClients, UdpPeers};
use super::signing::{Signing, Verdict};
use super::tlog::Tlog;
use crate::metrics::counter;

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
    /// The UDP socket.
    pub socket: UdpSocket,
    outputs: Vec<SocketAddr>,
    /// UDP peers: every address that has sent a valid frame.
    pub peers: UdpPeers,
    /// TCP clients' send queues.
    pub tcp: TcpClients,
    /// The per-vehicle sequence counters. Held while a frame is numbered, signed and sent, so
    /// frames leave in sequence and signature-timestamp order.
    seq: Mutex<[u8; 4]>,
    /// MAVLink 2 signing.
    pub signing: Signing,
    base: u8,
    /// Counters (shared with `/metrics`).
    pub stats: Arc<LinkStats>,
    tlog: Option<Tlog>,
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
pub fn encode(header: MavHeader, msg: &apm::MavMessage, signed: bool) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let n = msg.ser(MavlinkVersion::V2, &mut payload);
    frame(header, msg.message_id(), &payload[..n], signed)
}

impl Link {
    /// A link on `socket` for the four vehicles from system id `base`.
    pub fn new(
        socket: UdpSocket,
        outputs: Vec<SocketAddr>,
        base: u8,
        signing: Signing,
        tlog: Option<Tlog>,
    ) -> Self {
        Self {
            socket,
            outputs,
            peers: UdpPeers::default(),
            tcp: TcpClients::default(),
            seq: Mutex::new([0; 4]),
            signing,
            base,
            stats: Arc::new(LinkStats::default()),
            tlog,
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
        let mut payload = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut payload);
        self.send_raw(i, msg.message_id(), &payload[..n]);
    }

    /// Sends a raw payload of message `msg_id` from vehicle `i`: numbered with the vehicle's next
    /// sequence number, signed when signing is on, and sent to every output and peer without
    /// waiting.
    pub fn send_raw(&self, i: usize, msg_id: u32, payload: &[u8]) {
        let mut seq = self.seq.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let header = MavHeader { system_id: u32::from(self.sysid(i)), component_id: 1, sequence: seq[i] };
        seq[i] = seq[i].wrapping_add(1);
        let signed = self.signing.enabled();
        let mut bytes = frame(header, msg_id, payload, signed);
        if signed {
            self.signing.sign(&mut bytes);
        }
        self.stats.sent.fetch_add(1, Ordering::Relaxed);
        self.log(&bytes);
        for addr in self.outputs.iter().chain(self.peers.list().iter()) {
            // Best effort, as UDP: a ground station that is not there yet loses nothing of ours.
            let _ = self.socket.try_send_to(&bytes, *addr);
        }
        let dropped = self.tcp.send(bytes);
        if dropped > 0 {
            self.stats.tcp_dropped.fetch_add(dropped, Ordering::Relaxed);
        }
    }

    /// Admits a received frame: logs it, and checks it against the signing policy. `false`:
    /// dropped and counted, not to be handled.
    pub fn admit(&self, raw: &MAVLinkMessageRaw) -> bool {
        self.log(match raw {
            MAVLinkMessageRaw::V1(f) => f.raw_bytes(),
            MAVLinkMessageRaw::V2(f) => f.raw_bytes(),
        });
        let (counter, admitted) = match self.signing.check(raw) {
            Verdict::Accept => (&self.stats.received, true),
            Verdict::Unsigned => (&self.stats.unsigned_rejected, false),
            Verdict::BadSignature => (&self.stats.bad_signature, false),
        };
        counter.fetch_add(1, Ordering::Relaxed);
        admitted
    }

    /// Makes `addr` a UDP peer, unless it is an output already.
    pub fn add_peer(&self, addr: SocketAddr) {
        if !self.outputs.contains(&addr) {
            self.peers.add(addr);
        }
    }

    fn log(&self, frame: &[u8]) {
        if let Some(tlog) = &self.tlog {
            tlog.write(frame);
        }
    }

    /// Flushes the telemetry log, if there is one.
    pub fn flush_log(&self) {
        if let Some(tlog) = &self.tlog {
            tlog.flush();
        }
    }
}

/// The link's metric source.
#[derive(Debug)]
pub struct LinkCollector(pub Arc<LinkStats>);

impl Collector for LinkCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let m = &self.0;
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        counter(&mut e, "mavlink_frames_sent", "MAVLink frames sent", get(&m.sent))?;
        counter(&mut e, "mavlink_frames_received", "Valid MAVLink frames received", get(&m.received))?;
        counter(&mut e, "mavlink_malformed", "Datagrams dropped: no valid MAVLink frame", get(&m.malformed))?;
        counter(
            &mut e,
            "mavlink_tcp_discarded_bytes",
            "TCP stream bytes in no valid MAVLink frame",
            get(&m.tcp_discarded_bytes),
        )?;
        counter(&mut e, "mavlink_tcp_dropped", "Frames dropped for a slow TCP client", get(&m.tcp_dropped))?;
        counter(
            &mut e,
            "mavlink_unsigned_rejected",
            "Frames dropped with signing on: unsigned or MAVLink 1",
            get(&m.unsigned_rejected),
        )?;
        counter(
            &mut e,
            "mavlink_bad_signature",
            "Frames dropped with signing on: wrong signature or replayed timestamp",
            get(&m.bad_signature),
        )?;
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
