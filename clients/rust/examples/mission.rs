//! Sends a mission to a running server and waits for the end of the run, printing each pick.
//!
//! ```sh
//! cargo run --release -p mluas-client --example mission -- --url http://127.0.0.1:8080 --object 12.5,0.5
//! ```

use std::time::Duration;

use clap::Parser;
use mluas_client::{Client, MissionRequest, ObjectLocation};

/// Sends a mission and waits for the end of the run.
#[derive(Parser)]
struct Args {
    /// The server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    url: String,
    /// Object location x_o,z_o, m.
    #[arg(long, default_value = "12.5,0.5", value_parser = pair)]
    object: (f64, f64),
    /// Cruise speed v_h, m/s.
    #[arg(long, default_value_t = 0.25)]
    speed: f64,
    /// Cruise altitude A_z, m.
    #[arg(long, default_value_t = 7.0)]
    altitude: f64,
    /// How long to wait, s.
    #[arg(long, default_value_t = 300.0)]
    timeout: f64,
}

fn pair(s: &str) -> Result<(f64, f64), String> {
    let (x, z) = s.split_once(',').ok_or("expected X,Z")?;
    Ok((x.trim().parse().map_err(|e| format!("x: {e}"))?, z.trim().parse().map_err(|e| format!("z: {e}"))?))
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), mluas_client::Error> {
    let args = Args::parse();
    let sim = Client::new(&args.url);
    let req = MissionRequest {
        object: Some(ObjectLocation { x: args.object.0, z: args.object.1 }),
        cruise_speed: Some(args.speed),
        altitude: Some(args.altitude),
        ..Default::default()
    };
    let active = sim.send_mission(&req).await?;
    println!("mission: run {}, swoop {:.1}–{:.1} s", active.run, active.swoop_start, active.swoop_end);
    let end = sim.wait_until(Duration::from_secs_f64(args.timeout), |s| s.exit_status.is_some()).await?;
    let picks = end.payloads.iter().filter(|p| p.attached).count();
    println!(
        "run ended at t = {:.1} s: {:?}, {picks} picks",
        end.sim_time,
        end.exit_status.as_ref().map(mluas_protocol::events::ExitStatus::name)
    );
    Ok(())
}
