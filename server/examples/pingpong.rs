//! The floor under every lockstep figure: a bare request/answer ping-pong between two processes,
//! with one lockstep transport's configuration and its payload sizes, and nothing else (no
//! simulation, no loop thread, no JSON).
//!
//! ENDPOINT chooses the transport. A Zenoh endpoint (`tcp/127.0.0.1:7448`): `ping` plays the
//! server, a peer listening there that publishes a request of BYTES bytes (real-time priority,
//! express, as the lockstep requests) and waits for its answer before the next; `pong` plays a
//! controller, a client connecting there that answers each request at once with ANSWER bytes.
//! `udp://127.0.0.1:9102`: `pong` binds it and answers each datagram with one of ANSWER bytes;
//! `ping` sends its datagrams there. `ping` prints the round trips per second and their p50 and
//! p99 as one JSON line (`benchmarks/lockstep.py` reads it).
//!
//! ```sh
//! cargo run --release --example pingpong -- ping tcp/127.0.0.1:7448 [seconds] [bytes]
//! cargo run --release --example pingpong -- pong tcp/127.0.0.1:7448 [answer-bytes]
//! ```

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const REQUEST: &str = "mluas/bench/pingpong/request";
const ANSWER: &str = "mluas/bench/pingpong/answer";

fn session(mode: &str, endpoints: (&str, &str)) -> anyhow::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", format!("\"{mode}\"")),
        (endpoints.0, serde_json::to_string(&[endpoints.1])?),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).map_err(|e| anyhow!("{k}: {e}"))?;
    }
    zenoh::open(c).wait().map_err(|e| anyhow!("{e}"))
}

fn publisher(s: &zenoh::Session, key: &'static str) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    s.declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("{e}"))
}

/// One side's view of a ping-pong: send a request, wait for the answer.
trait Exchange {
    fn send(&mut self) -> anyhow::Result<()>;
    /// Whether the answer came within `timeout`.
    fn answered(&mut self, timeout: Duration) -> bool;
}

struct ZenohPing {
    requests: zenoh::pubsub::Publisher<'static>,
    payload: zenoh::bytes::ZBytes,
    answers: std::sync::mpsc::Receiver<()>,
    _session: zenoh::Session,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Exchange for ZenohPing {
    fn send(&mut self) -> anyhow::Result<()> {
        self.requests.put(self.payload.clone()).wait().map_err(|e| anyhow!("{e}"))
    }
    fn answered(&mut self, timeout: Duration) -> bool {
        self.answers.recv_timeout(timeout).is_ok()
    }
}

fn zenoh_ping(endpoint: &str, bytes: usize) -> anyhow::Result<ZenohPing> {
    let s = session("peer", ("listen/endpoints", endpoint))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<()>(1);
    let subscriber = s
        .declare_subscriber(ANSWER)
        .callback(move |_| {
            let _ = tx.try_send(());
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let requests = publisher(&s, REQUEST)?;
    let payload = zenoh::bytes::ZBytes::from(vec![b'x'; bytes]);
    Ok(ZenohPing { requests, payload, answers: rx, _session: s, _subscriber: subscriber })
}

struct UdpPing {
    socket: UdpSocket,
    payload: Vec<u8>,
    buf: Vec<u8>,
}

impl Exchange for UdpPing {
    fn send(&mut self) -> anyhow::Result<()> {
        // Refused (no pong yet) is an unanswered request, as a lost one.
        let _ = self.socket.send(&self.payload);
        Ok(())
    }
    fn answered(&mut self, timeout: Duration) -> bool {
        self.socket.set_read_timeout(Some(timeout)).is_ok() && self.socket.recv(&mut self.buf).is_ok()
    }
}

fn ping(link: &mut dyn Exchange, seconds: f64, bytes: usize) -> anyhow::Result<()> {
    // Until the controller's answers come back (it connects when it will).
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        link.send()?;
        if link.answered(Duration::from_millis(100)) {
            break;
        }
        anyhow::ensure!(Instant::now() < until, "no answer from a pong within 20 s");
    }
    let mut rtt = Vec::with_capacity(1 << 20);
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        link.send()?;
        anyhow::ensure!(link.answered(Duration::from_secs(1)), "an answer lost");
        rtt.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let elapsed = t0.elapsed().as_secs_f64();
    rtt.sort_by(f64::total_cmp);
    let pct = |q: f64| rtt[((rtt.len() as f64 * q) as usize).min(rtt.len() - 1)];
    println!(
        "{}",
        serde_json::json!({
            "round_trips_per_s": rtt.len() as f64 / elapsed,
            "p50_us": pct(0.5),
            "p99_us": pct(0.99),
            "bytes": bytes,
        })
    );
    Ok(())
}

fn udp_pong(addr: &str, bytes: usize) -> anyhow::Result<()> {
    let socket = UdpSocket::bind(addr)?;
    let (mut buf, payload) = (vec![0u8; 65536], vec![b'y'; bytes]);
    loop {
        let (_, from) = socket.recv_from(&mut buf)?;
        socket.send_to(&payload, from)?;
    }
}

fn zenoh_pong(endpoint: &str, bytes: usize) -> anyhow::Result<()> {
    let s = session("client", ("connect/endpoints", endpoint))?;
    let answers = publisher(&s, ANSWER)?;
    let payload = zenoh::bytes::ZBytes::from(vec![b'y'; bytes]);
    let _requests = s
        .declare_subscriber(REQUEST)
        .callback(move |_| {
            let _ = answers.put(payload.clone()).wait();
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    // Until the benchmark stops it.
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.to_string());
    let endpoint = arg(1, "tcp/127.0.0.1:7448");
    let udp = endpoint.strip_prefix("udp://");
    match (args.first().map(String::as_str), udp) {
        (Some("ping"), _) => {
            let (seconds, bytes) = (arg(2, "5").parse()?, arg(3, "1500").parse()?);
            let mut link: Box<dyn Exchange> = match udp {
                Some(addr) => {
                    let socket = UdpSocket::bind("127.0.0.1:0")?;
                    socket.connect(addr)?;
                    Box::new(UdpPing { socket, payload: vec![b'x'; bytes], buf: vec![0; 65536] })
                }
                None => Box::new(zenoh_ping(&endpoint, bytes)?),
            };
            ping(link.as_mut(), seconds, bytes)
        }
        (Some("pong"), Some(addr)) => udp_pong(addr, arg(2, "120").parse()?),
        (Some("pong"), None) => zenoh_pong(&endpoint, arg(2, "120").parse()?),
        _ => Err(anyhow!("usage: pingpong ping|pong ENDPOINT [...]")),
    }
}
