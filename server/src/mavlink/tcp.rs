//! MAVLink over TCP, as ArduPilot SITL serves its SERIAL0 on 5760: each connected client gets every
//! frame the UDP endpoint sends, and what it sends is handled as a UDP datagram's frames are.
//!
//! The byte stream is framed by the crate's incremental [`MavlinkReader`] (it keeps a partial frame
//! between reads and resynchronises on the next start marker after garbage). The bytes that were in
//! no valid frame are counted in `mluas_mavlink_tcp_discarded_bytes_total`: as a lower bound while
//! the stream is open (the last 280 bytes may still be a frame in progress), exactly at its close.
//! Each client has a bounded send queue; a client too slow to drain it loses frames (counted), never
//! the others' or the loop's time. The clients are a bounded set ([`super::peers`]): idle ones time
//! out and give way to new ones.

use std::io::Read;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use ::mavlink::MavlinkReader;
use ::mavlink::consts::MAX_FRAME_SIZE;
use ::mavlink::dialects::ardupilotmega as apm;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_util::sync::CancellationToken;

use super::peers::PeerKey;
use super::{Asker, Vehicles, dispatch};
use crate::supervise::Supervisor;

/// Frames queued for one client before it starts losing them (about 2 s of default telemetry).
const QUEUE: usize = 512;

/// Accepts clients until shutdown. A full house ([`super::peers::MAX_PEERS`]) gives way to a new
/// client only if one has been idle for [`super::peers::IDLE_EVICT`]; otherwise the new one is
/// closed at once (and counted).
pub async fn listen(listener: Arc<TcpListener>, v: Arc<Vehicles>, supervisor: Supervisor) {
    let shutdown = supervisor.shutdown().clone();
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!(error = %e, "mavlink tcp: accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => return,
        };
        let (tx, rx) = tokio::sync::mpsc::channel(QUEUE);
        let close = shutdown.child_token();
        let Ok(key) = v.link.peers.add_tcp(tx, close.clone(), Instant::now()) else {
            v.link.stats.tcp_refused.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(%peer, "mavlink tcp: a full house of clients, none idle; connection closed");
            continue;
        };
        tracing::info!(%peer, "mavlink tcp: client connected");
        let _ = stream.set_nodelay(true);
        supervisor.watch("mavlink.tcp_client", client(stream, peer, key, rx, v.clone(), close));
    }
}

/// The bytes received so far, served to the [`MavlinkReader`] until they run out
/// (`WouldBlock`: the reader keeps its partial frame and is fed again after the next read).
#[derive(Default)]
struct Received {
    bytes: Vec<u8>,
    at: usize,
}

impl Read for Received {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let rest = &self.bytes[self.at..];
        if rest.is_empty() {
            return Err(std::io::ErrorKind::WouldBlock.into());
        }
        let n = rest.len().min(out.len());
        out[..n].copy_from_slice(&rest[..n]);
        self.at += n;
        Ok(n)
    }
}

/// One client: its queue written out, what it sends read and handled in order (each read with its
/// own reply budget), until it closes, is closed (idle for [`super::peers::PEER_TIMEOUT`], or
/// giving way) or the server stops.
async fn client(
    stream: TcpStream,
    peer: SocketAddr,
    key: PeerKey,
    mut outbox: tokio::sync::mpsc::Receiver<Arc<[u8]>>,
    v: Arc<Vehicles>,
    close: CancellationToken,
) {
    let (mut rd, mut wr) = stream.into_split();
    let link = &v.link;
    let send = async {
        while let Some(frame) = outbox.recv().await {
            if wr.write_all(&frame).await.is_err() {
                return;
            }
        }
    };
    let (mut total, mut framed, mut discarded) = (0u64, 0u64, 0u64);
    let receive = async {
        let mut reader = MavlinkReader::new(Received::default());
        let mut buf = vec![0u8; 4096];
        loop {
            let n = match rd.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            total += n as u64;
            let src = reader.get_mut();
            src.bytes.clear();
            src.at = 0;
            src.bytes.extend_from_slice(&buf[..n]);
            let asker = Asker::new(key, n);
            let mut heard = false;
            while let Ok(raw) = reader.read_any_raw_message::<apm::MavMessage>() {
                framed += match &raw {
                    ::mavlink::MAVLinkMessageRaw::V1(f) => f.raw_bytes().len(),
                    ::mavlink::MAVLinkMessageRaw::V2(f) => f.raw_bytes().len(),
                } as u64;
                if let Some(admission) = link.admit(&raw) {
                    if !heard {
                        link.peers.heard(key, Instant::now());
                        heard = true;
                    }
                    dispatch::handle_frame(&v, &asker, &raw, admission).await;
                }
            }
            let surely = (total - framed).saturating_sub(MAX_FRAME_SIZE as u64);
            if surely > discarded {
                link.stats.tcp_discarded_bytes.fetch_add(surely - discarded, Ordering::Relaxed);
                discarded = surely;
            }
        }
    };
    tokio::select! {
        () = send => {}
        () = receive => {}
        () = close.cancelled() => {}
    }
    link.peers.remove(key);
    link.stats.tcp_discarded_bytes.fetch_add((total - framed).saturating_sub(discarded), Ordering::Relaxed);
    tracing::info!(%peer, "mavlink tcp: client gone");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_are_served_until_they_run_out_then_the_reader_would_block() {
        let mut r = Received { bytes: vec![1, 2, 3, 4, 5], at: 0 };
        let mut out = [0u8; 3];
        assert_eq!(r.read(&mut out).unwrap(), 3);
        assert_eq!(out, [1, 2, 3]);
        assert_eq!(r.read(&mut out).unwrap(), 2);
        assert_eq!(&out[..2], &[4, 5]);
        assert_eq!(r.read(&mut out).unwrap_err().kind(), std::io::ErrorKind::WouldBlock);
        const { assert!(QUEUE >= 64) };
    }
}
