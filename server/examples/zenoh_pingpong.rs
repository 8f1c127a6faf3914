//! The floor under every lockstep figure: a bare Zenoh request/answer ping-pong between two
//! processes, with the lockstep link's configuration and QoS and its payload sizes, and nothing
//! else (no simulation, no loop thread, no async hop, no JSON).
//!
//! `ping` plays the server: a peer listening on ENDPOINT that publishes a request of BYTES bytes
//! (blocking congestion control, real-time priority, express, as the lockstep requests) and waits
//! for its answer before the next. `pong` plays a controller: a client connecting to ENDPOINT that
//! answers each request at once with ANSWER bytes. `ping` prints the round trips per second and
//! their p50 and p99 as one JSON line (`benchmarks/zenoh_streams.py` reads it).
//!
//! ```sh
//! cargo run --release --example zenoh_pingpong -- ping tcp/127.0.0.1:7448 [seconds] [bytes]
//! cargo run --release --example zenoh_pingpong -- pong tcp/127.0.0.1:7448 [answer-bytes]
//! ```

use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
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

fn ping(endpoint: &str, seconds: f64, bytes: usize) -> anyhow::Result<()> {
    let s = session("peer", ("listen/endpoints", endpoint))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<()>(1);
    let _answers = s
        .declare_subscriber(ANSWER)
        .callback(move |_| {
            let _ = tx.try_send(());
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let requests = publisher(&s, REQUEST)?;
    let payload = zenoh::bytes::ZBytes::from(vec![b'x'; bytes]);
    // Until the controller's answers come back (it connects when it will).
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        requests.put(payload.clone()).wait().map_err(|e| anyhow!("{e}"))?;
        if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
        anyhow::ensure!(Instant::now() < until, "no answer from a pong within 20 s");
    }
    let mut rtt = Vec::with_capacity(1 << 20);
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        requests.put(payload.clone()).wait().map_err(|e| anyhow!("{e}"))?;
        rx.recv_timeout(Duration::from_secs(1)).context("an answer lost")?;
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
    let _ = s.close().wait();
    Ok(())
}

fn pong(endpoint: &str, bytes: usize) -> anyhow::Result<()> {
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
    match args.first().map(String::as_str) {
        Some("ping") => ping(&endpoint, arg(2, "5").parse()?, arg(3, "1500").parse()?),
        Some("pong") => pong(&endpoint, arg(2, "120").parse()?),
        _ => Err(anyhow!("usage: zenoh_pingpong ping|pong ENDPOINT [...]")),
    }
}
