//! The live view's front door: the address users connect to, in front of the Foxglove SDK's
//! WebSocket server (which listens on loopback only and bounds nothing). It holds at most
//! `foxglove.max_clients` connections (one more is closed at once and counted), and closes a
//! connection whose WebSocket handshake has not been answered within `foxglove.handshake_timeout`
//! (a client that never finishes its request cannot hold a place). Past the handshake it copies
//! bytes both ways until either side closes.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::Relaxed};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_util::sync::CancellationToken;

/// What the door has done, for `/metrics`.
#[derive(Debug, Default)]
pub struct DoorStats {
    /// Connections open.
    pub open: AtomicUsize,
    /// Connections refused: `max_clients` were open.
    pub refused: AtomicU64,
    /// Connections closed because their handshake took longer than the timeout.
    pub timed_out: AtomicU64,
}

/// The door's bounds.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections open at most.
    pub max_clients: usize,
    /// The longest a handshake may take.
    pub handshake_timeout: Duration,
}

impl Limits {
    /// The bounds `[foxglove]` sets.
    pub fn of(cfg: &crate::config::FoxgloveConfig) -> Self {
        Self {
            max_clients: cfg.max_clients,
            handshake_timeout: Duration::from_secs_f64(cfg.handshake_timeout),
        }
    }
}

/// One place among `max_clients`, given back when the connection ends.
struct Place(Arc<DoorStats>);

impl Drop for Place {
    fn drop(&mut self) {
        self.0.open.fetch_sub(1, Relaxed);
    }
}

/// The supervised task: accepts on `front` and joins each connection to the server at `inner`.
pub async fn serve(
    front: Arc<TcpListener>,
    inner: SocketAddr,
    limits: Limits,
    stats: Arc<DoorStats>,
    shutdown: CancellationToken,
) {
    loop {
        let accepted = tokio::select! {
            a = front.accept() => a,
            () = shutdown.cancelled() => return,
        };
        let Ok((client, _)) = accepted else {
            // Out of descriptors, say: try again shortly rather than spin.
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        if stats.open.fetch_add(1, Relaxed) >= limits.max_clients {
            stats.open.fetch_sub(1, Relaxed);
            stats.refused.fetch_add(1, Relaxed);
            continue; // dropped: closed at once
        }
        let place = Place(stats.clone());
        let stop = shutdown.clone();
        tokio::spawn(async move {
            tokio::select! {
                () = join(client, inner, limits.handshake_timeout, &place.0) => {}
                () = stop.cancelled() => {}
            }
            drop(place);
        });
    }
}

/// Copies between `client` and the server at `inner` until either closes; closes both if the
/// server's first bytes (its handshake answer) have not come within `timeout`.
async fn join(client: TcpStream, inner: SocketAddr, timeout: Duration, stats: &DoorStats) {
    let Ok(server) = TcpStream::connect(inner).await else { return };
    let _ = (client.set_nodelay(true), server.set_nodelay(true));
    let (mut from_client, mut to_client) = client.into_split();
    let (mut from_server, mut to_server) = server.into_split();
    let upstream = tokio::io::copy(&mut from_client, &mut to_server);
    let downstream = async {
        let mut buf = vec![0u8; 16 * 1024];
        match tokio::time::timeout(timeout, from_server.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => {
                if to_client.write_all(&buf[..n]).await.is_ok() {
                    let _ = tokio::io::copy(&mut from_server, &mut to_client).await;
                }
            }
            Ok(_) => {}
            Err(_) => {
                stats.timed_out.fetch_add(1, Relaxed);
            }
        }
    };
    tokio::select! {
        _ = upstream => {}
        () = downstream => {}
    }
}
