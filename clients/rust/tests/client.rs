//! The Rust client against the real server, in-process on an ephemeral loopback port.

use std::time::Duration;

use mluas_client::{Client, Error, MissionRequest, ObjectLocation};
use mluas_protocol::state::RunMode;
use mluas_server::config::Config;
use mluas_server::serve::Server;

async fn server(edit: impl FnOnce(&mut Config)) -> (Server, Client) {
    let mut cfg = Config::default();
    cfg.http.listen = "127.0.0.1:0".parse().unwrap();
    cfg.zenoh.enabled = false;
    cfg.mavlink.enabled = false;
    cfg.lockstep.udp_listen = "127.0.0.1:0".parse().unwrap();
    edit(&mut cfg);
    let server = Server::start(cfg).await.expect("server starts");
    let client = Client::new(&format!("http://{}", server.http_addr()));
    (server, client)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_flies_to_three_picks_and_completes() {
    let (server, sim) = server(|c| {
        c.serve.time_scale = 25.0;
        c.serve.paused = true;
    })
    .await;
    assert_eq!(sim.health().await.unwrap().status, mluas_protocol::api::HealthStatus::Ok);
    let req = MissionRequest {
        object: Some(ObjectLocation { x: 12.0, z: 0.4 }),
        cruise_speed: Some(0.3),
        altitude: Some(6.5),
        ..Default::default()
    };
    let active = sim.send_mission(&req).await.unwrap();
    assert_eq!(active.mission.object, ObjectLocation { x: 12.0, z: 0.4 });
    assert_eq!(sim.mission().await.unwrap().mission.altitude, 6.5);
    sim.resume().await.unwrap();
    let end = sim.wait_until(Duration::from_secs(60), |s| s.exit_status.is_some()).await.unwrap();
    assert_eq!(end.exit_status.unwrap().name(), "completed");
    assert_eq!(end.payloads.iter().filter(|p| p.attached).count(), 3);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refusals_carry_the_problem_and_controls_work() {
    let (server, sim) = server(|c| c.serve.paused = true).await;
    let bad = MissionRequest { cruise_speed: Some(-1.0), ..Default::default() };
    match sim.send_mission(&bad).await {
        Err(Error::Problem(p)) => {
            assert_eq!((p.status, p.field.as_deref()), (422, Some("cruise_speed")));
            assert!(p.rule.is_some());
        }
        other => panic!("expected a problem, got {other:?}"),
    }
    assert!(matches!(sim.pause().await, Err(Error::Problem(p)) if p.status == 409));
    assert_eq!(sim.step(25).await.unwrap().steps, 25);
    assert_eq!(sim.resume().await.unwrap().mode, RunMode::Running);
    let timed_out = sim.wait_until(Duration::from_millis(100), |s| s.sim_time > 1e6).await;
    assert!(matches!(timed_out, Err(Error::Timeout(s)) if s.sim_time < 1e6));
    sim.pause().await.unwrap();
    assert_eq!(sim.reset().await.unwrap().run, 2);
    server.shutdown().await;
}
