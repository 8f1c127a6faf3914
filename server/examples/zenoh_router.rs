//! A Zenoh router for tests and local deployments without `zenohd`: the Zenoh library in router
//! mode, multicast scouting off, listening on the endpoint given (default `tcp/127.0.0.1:7447`).
//! Prints `ready` on stdout once listening; stops on SIGINT/SIGTERM or when stdin closes.
//!
//! `cargo run --release --example zenoh_router -- tcp/127.0.0.1:7447`

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let listen = std::env::args().nth(1).unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| anyhow::anyhow!("{k}: {e}"))
    };
    set(&mut c, "mode", "\"router\"".into())?;
    set(&mut c, "listen/endpoints", serde_json::to_string(&[&listen])?)?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    let session = zenoh::open(c).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("ready {listen}");
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let stdin_closed = tokio::task::spawn_blocking(|| {
        let mut sink = String::new();
        while std::io::stdin().read_line(&mut sink).is_ok_and(|n| n > 0) {}
    });
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = stdin_closed => {}
    }
    let _ = session.close().await;
    Ok(())
}
