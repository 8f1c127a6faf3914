//! Who gets the frames: the UDP peers (every address that has sent a valid frame) and the TCP
//! clients' send queues, each a bounded set.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::mpsc;

/// Most peers (ground stations that sent us something) served at once, per transport.
pub const MAX_PEERS: usize = 16;

/// The UDP peers.
#[derive(Default)]
pub struct UdpPeers {
    peers: Mutex<Vec<SocketAddr>>,
}

impl UdpPeers {
    /// Adds `addr`, if there is room.
    pub fn add(&self, addr: SocketAddr) {
        let mut peers = self.peers.lock().unwrap_or_else(PoisonError::into_inner);
        if !peers.contains(&addr) && peers.len() < MAX_PEERS {
            peers.push(addr);
        }
    }

    /// The peers now.
    pub fn list(&self) -> Vec<SocketAddr> {
        self.peers.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }
}

/// A TCP client's queue of frames to write.
pub type Outbox = mpsc::Sender<Arc<[u8]>>;

/// The TCP clients.
#[derive(Default)]
pub struct TcpClients {
    clients: Mutex<Vec<Outbox>>,
}

impl TcpClients {
    /// Registers a client's queue, if there is room for one more.
    pub fn add(&self, tx: Outbox) -> bool {
        let mut clients = self.clients.lock().unwrap_or_else(PoisonError::into_inner);
        clients.retain(|c| !c.is_closed());
        let room = clients.len() < MAX_PEERS;
        if room {
            clients.push(tx);
        }
        room
    }

    /// Queues `frame` for every client; the number of clients whose queue was full (they lose it).
    pub fn send(&self, frame: Vec<u8>) -> u64 {
        let mut clients = self.clients.lock().unwrap_or_else(PoisonError::into_inner);
        clients.retain(|c| !c.is_closed());
        if clients.is_empty() {
            return 0;
        }
        let shared: Arc<[u8]> = frame.into();
        clients.iter().filter(|c| c.try_send(shared.clone()).is_err()).count() as u64
    }
}
