//! An external lockstep controller in Rust over UDP (no Zenoh): the paper's PD law (§V) answering
//! each `ControlRequest` datagram with a `ControlCommand` datagram, as ArduPilot's JSON SITL
//! backends answer theirs. Says hello (`seq` 0) at start and whenever a second passes without a
//! request, so the server keeps it on its list. Prints the request rate it sustains once a second.
//!
//! `cargo run --release --example lockstep_udp_pd -- [127.0.0.1:9002] [seconds]`

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use mluas_protocol::streams::ControlCommand;

#[path = "support/controller.rs"]
mod support;
use support::{Wire, pd};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let server = args.next().unwrap_or_else(|| "127.0.0.1:9002".into());
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let wire = Wire::named(args.next().as_deref())?;
    let name = format!("lockstep_udp_pd-{}", std::process::id());
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    socket.connect(&server)?;
    socket.set_read_timeout(Some(Duration::from_secs(1)))?;
    let mut hello = Vec::new();
    wire.write(&ControlCommand { seq: 0, u: [0.0; 5], controller: Some(name.clone()) }, &mut hello);
    let _ = socket.send(&hello);
    let (t0, mut last_print, mut answered) = (Instant::now(), Instant::now(), 0u64);
    let mut buf = [0u8; 2048];
    let mut answer = Vec::with_capacity(256);
    while t0.elapsed().as_secs_f64() < seconds {
        match socket.recv(&mut buf) {
            Ok(n) => {
                if let Some(r) = wire.read(&buf[..n]) {
                    let cmd = ControlCommand { seq: r.seq, u: pd(&r), controller: Some(name.clone()) };
                    wire.write(&cmd, &mut answer);
                    let _ = socket.send(&answer);
                    answered += 1;
                }
            }
            // Silent for a second (or the server is not up yet: refused): hello again.
            Err(_) => {
                let _ = socket.send(&hello);
            }
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            println!("answered {answered} requests, {:.0}/s", answered as f64 / t0.elapsed().as_secs_f64());
        }
    }
    Ok(())
}
