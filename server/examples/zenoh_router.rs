//! A Zenoh router for tests and local deployments without `zenohd`: the Zenoh library in router
//! mode, multicast scouting off, listening on the endpoint given (default `tcp/127.0.0.1:7447`).
//! Like `zenohd`, it starts from `--config FILE` (JSON5) and takes `--cfg KEY:VALUE` changes
//! (VALUE is JSON5), so the router of a protected deployment (docs/zenoh/protected.json5) can be
//! tried here as it runs in docker/compose.yaml. Prints `ready` on stdout once listening; stops on
//! SIGINT/SIGTERM or when stdin closes.
//!
//! `cargo run --release --example zenoh_router -- tcp/127.0.0.1:7447`

use std::path::PathBuf;

use clap::Parser;

/// A Zenoh router.
#[derive(Parser)]
struct Args {
    /// The endpoint to listen on.
    #[arg(default_value = "tcp/127.0.0.1:7447")]
    listen: String,
    /// A Zenoh JSON5 configuration file to start from.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// A configuration change, `KEY:VALUE` with VALUE in JSON5 (repeatable), as `zenohd --cfg`.
    #[arg(long, value_name = "KEY:VALUE")]
    cfg: Vec<String>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut c = match &args.config {
        Some(path) => {
            zenoh::Config::from_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        None => zenoh::Config::default(),
    };
    let mut changes = vec![
        ("mode".to_string(), "\"router\"".to_string()),
        ("listen/endpoints".into(), serde_json::to_string(&[&args.listen])?),
        ("scouting/multicast/enabled".into(), "false".into()),
    ];
    for change in &args.cfg {
        let (key, value) =
            change.split_once(':').ok_or_else(|| anyhow::anyhow!("--cfg {change}: not KEY:VALUE"))?;
        changes.push((key.into(), value.into()));
    }
    for (key, value) in &changes {
        c.insert_json5(key, value).map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
    }
    let session = zenoh::open(c).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("ready {}", args.listen);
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
