//! An external lockstep controller in Rust: the paper's PD law with model feed-forward (§V),
//! answering `mluas/v1/{chain}/control/request` on `.../control/command` with the `protocol`
//! crate's types. Prints the request rate it sustains once a second. In `binary` it reads
//! `.../control/request/binary` and answers in the compact binary layout (`mluas_protocol::binary`).
//!
//! `cargo run --release --example lockstep_pd -- [tcp/127.0.0.1:7447] [chain] [seconds] [json|binary]`

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mluas_protocol::streams::{ControlCommand, Keys};
use zenoh::Wait;

#[path = "support/controller.rs"]
mod support;
use support::{Wire, pd};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let connect = args.next().unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let keys = Keys::new(&args.next().unwrap_or_else(|| "default".into()));
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let wire = Wire::named(args.next().as_deref())?;
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| anyhow::anyhow!("{k}: {e}"))
    };
    set(&mut c, "mode", "\"client\"".into())?;
    set(&mut c, "connect/endpoints", serde_json::to_string(&[&connect])?)?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    let session = zenoh::open(c).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = session
        .declare_publisher(keys.control_command())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let answered = Arc::new(AtomicU64::new(0));
    let count = answered.clone();
    let requests = match wire {
        Wire::Json => keys.control_request(),
        Wire::Binary => keys.control_request_binary(),
    };
    let name = format!("lockstep_pd-{}", std::process::id());
    let _sub = session
        .declare_subscriber(requests)
        .callback(move |s| {
            if let Some(r) = wire.read(&s.payload().to_bytes()) {
                let cmd = ControlCommand { seq: r.seq, u: pd(&r), controller: Some(name.clone()) };
                let mut answer = Vec::with_capacity(256);
                wire.write(&cmd, &mut answer);
                let _ = publisher.put(answer).wait();
                count.fetch_add(1, Ordering::Relaxed);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        std::thread::sleep(Duration::from_secs(1));
        let n = answered.load(Ordering::Relaxed);
        println!("answered {n} requests, {:.0}/s", n as f64 / t0.elapsed().as_secs_f64());
    }
    let _ = session.close().wait();
    Ok(())
}
