//! `replay FILE.mcap`: a recording served to the dashboard and to Foxglove, with play, pause,
//! speed and seek.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;
use mluas_server::config::FoxgloveConfig;
use mluas_server::replay::{ReplayConfig, run_until_signal};

/// `replay`'s flags.
#[derive(Args)]
pub struct Replay {
    /// The recording (`run --record`, `serve --record`, `convert`, or any MCAP file).
    #[arg(value_name = "FILE.mcap")]
    file: PathBuf,
    /// Where Foxglove connects (its "Foxglove WebSocket" connection).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8765", env = "MLUAS_FOXGLOVE")]
    foxglove: SocketAddr,
    /// Where the dashboard is served (`http://ADDR/`), from the same playhead.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080", env = "MLUAS_HTTP_LISTEN")]
    http: SocketAddr,
    /// Serve Foxglove only, no dashboard.
    #[arg(long)]
    no_dashboard: bool,
    /// × real time, in (0, 1000]; Foxglove's speed menu and the dashboard's time scale change it.
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    speed: f64,
    /// Start paused at the first message (Foxglove's play button or the dashboard's Resume starts it).
    #[arg(long)]
    paused: bool,
    /// Connections at most; one more is closed at once [config: foxglove.max_clients].
    #[arg(long, value_name = "N", default_value_t = FoxgloveConfig::default().max_clients)]
    max_clients: usize,
}

/// Serves the recording until SIGINT or SIGTERM.
pub fn replay(r: &Replay) -> anyhow::Result<()> {
    let bounds = FoxgloveConfig { max_clients: r.max_clients, ..FoxgloveConfig::default() };
    let cfg = ReplayConfig {
        file: r.file.clone(),
        listen: r.foxglove,
        http: (!r.no_dashboard).then_some(r.http),
        speed: r.speed,
        paused: r.paused,
        bounds,
    };
    crate::serve::runtime()?.block_on(run_until_signal(cfg))
}
