//! Runs driven over the HTTP API against a real server on an ephemeral loopback port: wind and
//! faults, pausing and stepping (the same steps, the same numbers as headless), missions flown and
//! picked, on the event stream too.

use std::time::{Duration, Instant};

use mluas_protocol::ControllerKind;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::RunMode;
use mluas_server::config::Config;
use mluas_sim::scenario::RunLength;
use mluas_sim::simulation::{Simulation, StepOutcome};
use serde_json::{Value, json};

mod common;
use common::{Api, problem};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wind_and_faults_set_over_http_change_the_run_as_the_same_from_the_config() {
    let api = Api::start(|c| c.serve.paused = true).await;
    let wind = json!({"mean_speed": 3.0, "direction": 180.0, "turbulence": "light", "seed": 4});
    let fault = json!({"at": 2.0, "until": 4.0, "kind": "motor", "mav": 4, "thrust_scale": 0.7});
    let set = api.client.put(api.url("/api/v1/wind")).json(&wind).send().await.unwrap();
    assert_eq!(set.status(), 200);
    let added = api.post("/api/v1/faults", Some(fault.clone())).await;
    assert_eq!(added.status(), 201);
    assert_eq!(added.headers()["location"], "/api/v1/faults/1");
    let record: Value = added.json().await.unwrap();
    assert_eq!((record["id"].as_u64(), record["phase"].as_str()), (Some(1), Some("pending")));
    let st: SimStatus =
        api.post("/api/v1/sim/step", Some(json!({"steps": 3000}))).await.json().await.unwrap();
    assert_eq!(st.steps, 3000);
    let s = api.state().await;
    assert_eq!(s.faults[0].phase, mluas_protocol::FaultPhase::Active);
    assert!((s.mavs[3].thrust_applied - 0.7 * s.mavs[3].thrust).abs() < 1e-12, "{:?}", s.mavs[3]);
    assert!(s.wind.velocity[0] < -2.0, "a 3 m/s headwind with light turbulence: {:?}", s.wind.velocity);

    // The same wind and fault from the configuration: the same numbers, bit for bit.
    let mut cfg = Config::default().scenario;
    cfg.wind = serde_json::from_value(wind).unwrap();
    cfg.faults = vec![serde_json::from_value(fault).unwrap()];
    let length = RunLength::settling(Config::default().serve.duration).unwrap();
    let mut sim = Simulation::new(cfg, length).unwrap();
    for _ in 0..3000 {
        assert_eq!(sim.step(&mut |_| {}), StepOutcome::Stepped);
    }
    let q = sim.plant().state().q;
    assert_eq!([s.chain.position.x, s.chain.position.z], [q[0], q[1]]);
    assert_eq!(s.chain.position.theta, [q[2], q[3], q[4]]);

    // Clearing: one by number (404 for a number the run has not), then all; bad faults are named.
    let cleared: Value =
        api.client.delete(api.url("/api/v1/faults/1")).send().await.unwrap().json().await.unwrap();
    assert_eq!(cleared["cleared"], 1);
    problem(api.client.delete(api.url("/api/v1/faults/99")).send().await.unwrap(), 404).await;
    let p = problem(api.client.delete(api.url("/api/v1/faults/x")).send().await.unwrap(), 422).await;
    assert_eq!(p.field.as_deref(), Some("id"));
    for (body, field) in [
        (json!({"kind": "motor", "mav": 9, "thrust_scale": 0.5}), "mav"),
        (json!({"kind": "motor", "mav": 1, "thrust_scale": 1.5}), "thrust_scale"),
        // (A past `at` acts now, as PX4's injection does; a past `until` cannot.)
        (json!({"kind": "motor", "mav": 1, "thrust_scale": 0.5, "at": 1.0, "until": 2.0}), "until"),
        (json!({"kind": "link_loss", "rate": 0.5, "until": 1.0}), "until"),
    ] {
        let p = problem(api.post("/api/v1/faults", Some(body.clone())).await, 422).await;
        assert_eq!(p.field.as_deref(), Some(field), "{body}: {p:?}");
    }
    let p = problem(
        api.client.put(api.url("/api/v1/wind")).json(&json!({"mean_speed": 80})).send().await.unwrap(),
        422,
    )
    .await;
    assert_eq!(p.field.as_deref(), Some("mean_speed"));
    let listed: Vec<Value> = api.get("/api/v1/faults").await.json().await.unwrap();
    assert_eq!(listed.len(), 1, "refused faults are not kept: {listed:?}");
    api.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_step_resume_reset_and_the_same_steps_give_the_same_numbers() {
    let api = Api::start(|c| c.serve.paused = true).await;
    let st: SimStatus =
        api.post("/api/v1/sim/step", Some(json!({"steps": 2500}))).await.json().await.unwrap();
    assert_eq!((st.steps, st.mode), (2500, RunMode::Paused));
    let st: SimStatus = api.post("/api/v1/sim/step", None).await.json().await.unwrap();
    assert_eq!(st.steps, 2501);
    let s = api.state().await;
    assert_eq!(s.steps, 2501);
    // The served simulation is the headless one: same config, same steps, same numbers, bit for bit.
    let length = RunLength::settling(Config::default().serve.duration).unwrap();
    let mut sim = Simulation::new(Config::default().scenario, length).unwrap();
    for _ in 0..2501 {
        assert_eq!(sim.step(&mut |_| {}), StepOutcome::Stepped);
    }
    let q = sim.plant().state().q;
    assert_eq!([s.chain.position.x, s.chain.position.z], [q[0], q[1]]);
    assert_eq!(s.chain.position.theta, [q[2], q[3], q[4]]);

    problem(api.post("/api/v1/sim/pause", None).await, 409).await;
    let st: SimStatus = api.post("/api/v1/sim/resume", None).await.json().await.unwrap();
    assert_eq!(st.mode, RunMode::Running);
    let p = problem(api.post("/api/v1/sim/step", None).await, 409).await;
    assert!(p.rule.unwrap().contains("paused"));
    problem(api.post("/api/v1/sim/resume", None).await, 409).await;
    let moving = api.wait_for(Duration::from_secs(5), |s| s.steps > 2700).await;
    assert!(moving.steps > 2700, "real time advances: {}", moving.steps);
    let st: SimStatus = api.post("/api/v1/sim/pause", None).await.json().await.unwrap();
    let held = api.state().await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(api.state().await.steps, held.steps, "paused holds");
    assert_eq!(held.steps, st.steps);

    let st: SimStatus = api.post("/api/v1/sim/reset", None).await.json().await.unwrap();
    assert_eq!((st.run, st.steps, st.mode), (2, 0, RunMode::Paused));
    assert_eq!(api.state().await.chain.position.z, 0.0);
    api.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_is_flown_picked_and_reported_on_the_event_stream() {
    let api = Api::start(|c| {
        c.serve.time_scale = 100.0;
        c.serve.paused = true;
        c.scenario.controller = ControllerKind::Pd;
    })
    .await;
    let mut events = api.get("/api/v1/events?rate=5").await;
    assert_eq!(events.headers()["content-type"], "text/event-stream");
    let mission =
        json!({"object": {"x": 14.0, "z": 0.3}, "cruise_speed": 0.3, "altitude": 6.5, "controller": "aismc"});
    let resp = api.post("/api/v1/mission", Some(mission)).await;
    assert_eq!(resp.status(), 202);
    let m: ActiveMission = resp.json().await.unwrap();
    assert_eq!((m.run, m.start, m.controller), (2, MissionStart::NewRun, ControllerKind::Aismc));
    assert_eq!((m.mission.object.x, m.mission.altitude, m.mission.cruise_speed), (14.0, 6.5, 0.3));
    let got: ActiveMission = api.get("/api/v1/mission").await.json().await.unwrap();
    assert_eq!(got, m);
    // Re-planning in flight keeps the reference continuous and refuses a controller change: 5 s of
    // the reach phase stepped while paused (running at 100×, a loaded machine's late pause could land
    // past the point where the new plan's swoop still fits, and the re-plan would rightly be refused).
    let st: SimStatus =
        api.post("/api/v1/sim/step", Some(json!({"steps": 5000}))).await.json().await.unwrap();
    assert!((st.sim_time - 5.0).abs() < 1e-9, "{}", st.sim_time);
    let s = api.state().await;
    let p = problem(api.post("/api/v1/mission", Some(json!({"controller": "pd"}))).await, 409).await;
    assert_eq!(p.field.as_deref(), Some("controller"));
    let resp = api.post("/api/v1/mission", Some(json!({"object": {"x": 15.0, "z": 0.3}}))).await;
    assert_eq!(resp.status(), 202);
    let re: ActiveMission = resp.json().await.unwrap();
    assert_eq!((re.run, re.start, re.mission.cruise_speed), (2, MissionStart::Replanned, 0.3));
    assert!(re.start_time >= s.sim_time);
    let after = api.state().await;
    assert!((after.reference.position.x - after.chain.position.x).abs() < 0.1, "no jump in x^d");
    api.post("/api/v1/sim/resume", None).await;

    let done = api.wait_for(Duration::from_secs(20), |s| s.mode == RunMode::Ended).await;
    assert_eq!(
        done.exit_status.as_ref().map(mluas_protocol::ExitStatus::name),
        Some("completed"),
        "{:?}",
        done.exit_status
    );
    assert_eq!(done.payloads.iter().filter(|p| p.attached).count(), 3);

    let mut text = String::new();
    let until = Instant::now() + Duration::from_secs(5);
    while !text.contains("event: exit") && Instant::now() < until {
        match tokio::time::timeout(Duration::from_secs(1), events.chunk()).await {
            Ok(Ok(Some(chunk))) => text.push_str(&String::from_utf8_lossy(&chunk)),
            _ => break,
        }
    }
    for name in ["event: state", "event: mission", "event: phase_change", "event: pick", "event: exit"] {
        assert!(text.contains(name), "{name} missing from the stream");
    }
    assert!(!text.contains("NaN") && !text.contains("inf"));
    // After the run, a mission starts a new one.
    let resp = api.post("/api/v1/mission", Some(json!({"controller": "pd"}))).await;
    let m: ActiveMission = resp.json().await.unwrap();
    assert_eq!((m.run, m.start, m.controller), (3, MissionStart::NewRun, ControllerKind::Pd));
    let t0 = Instant::now();
    api.server.shutdown().await;
    assert!(t0.elapsed() < Duration::from_secs(1), "shutdown with an open stream took {:?}", t0.elapsed());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_of_moving_objects_is_planned_to_their_intercept_and_picked() {
    let api = Api::start(|c| {
        c.serve.time_scale = 100.0;
        c.serve.paused = true;
    })
    .await;
    // A bad motion is refused with its field, and the active mission is untouched.
    let fast =
        json!({"object_motions": [{"kind": "rest"}, {"kind": "velocity", "vx": 9.0}, {"kind": "rest"}]});
    let p = problem(api.post("/api/v1/mission", Some(fast)).await, 422).await;
    assert_eq!(p.field.as_deref(), Some("object_motions[1]"), "{p:?}");
    let steps: Vec<Value> = (1..=17).map(|k| json!({"t": k, "dx": 0.01 * f64::from(k)})).collect();
    let long =
        json!({"object_motions": [{"kind": "rest"}, {"kind": "path", "waypoints": steps}, {"kind": "rest"}]});
    let p = problem(api.post("/api/v1/mission", Some(long)).await, 422).await;
    assert!(p.detail.contains("1 to 16 waypoints"), "{p:?}");
    let velocity = |vx: f64| json!([{"kind": "velocity", "vx": vx}, {"kind": "velocity", "vx": vx}, {"kind": "velocity", "vx": vx}]);
    let away = json!({"object": {"x": 0.0, "z": 0.5}, "object_motions": velocity(0.3)});
    let p = problem(api.post("/api/v1/mission", Some(away)).await, 422).await;
    assert_eq!(p.field.as_deref(), Some("object_motions[1]"), "{p:?}");
    assert!(p.detail.contains("no intercept"), "{p:?}");
    assert_eq!(api.state().await.mission.object.x, 12.5);

    // Objects 7.5 m out, moving away at 0.1 m/s: the cruise at 0.25 m/s meets them at 50 s, 12.5 m.
    let mission = json!({"object": {"x": 7.5, "z": 0.5}, "object_motions": velocity(0.1)});
    let resp = api.post("/api/v1/mission", Some(mission)).await;
    assert_eq!(resp.status(), 202);
    let m: ActiveMission = resp.json().await.unwrap();
    assert!((m.grasp_time - 50.0).abs() < 1e-6, "{}", m.grasp_time);
    assert!((m.objects[1].x - 12.5).abs() < 1e-6, "the predicted intercept: {:?}", m.objects[1]);
    let st: SimStatus =
        api.post("/api/v1/sim/step", Some(json!({"steps": 10_000}))).await.json().await.unwrap();
    assert!((st.sim_time - 10.0).abs() < 1e-9);
    let s = api.state().await;
    let object = s.payloads[1].object.expect("still waiting");
    assert!((object.x - 8.5).abs() < 1e-9, "moved 0.1 m/s × 10 s: {object:?}");
    assert_eq!(s.payloads[1].object_velocity.map(|v| v.x), Some(0.1));
    api.post("/api/v1/sim/resume", None).await;
    let done = api.wait_for(Duration::from_secs(20), |s| s.mode == RunMode::Ended).await;
    assert_eq!(done.exit_status.as_ref().map(mluas_protocol::ExitStatus::name), Some("completed"));
    assert_eq!(done.payloads.iter().filter(|p| p.attached).count(), 3, "all three picked");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn manoeuvres_fly_over_http_and_a_bad_one_names_its_field() {
    let api = Api::start(|c| {
        c.serve.paused = true;
        c.serve.time_scale = 10.0;
    })
    .await;
    api.post("/api/v1/sim/step", Some(json!({"steps": 5000}))).await.error_for_status().unwrap();
    let p = problem(
        api.post("/api/v1/sim/manoeuvre", Some(json!({"kind": "goto", "x": 3.0, "z": 0.2}))).await,
        422,
    )
    .await;
    assert_eq!(p.field.as_deref(), Some("z"), "{p:?}");
    assert!(p.rule.unwrap().contains("payloads hang clear"));
    problem(api.post("/api/v1/sim/manoeuvre", Some(json!({"kind": "hover"}))).await, 422).await;
    let st: SimStatus = api
        .post("/api/v1/sim/manoeuvre", Some(json!({"kind": "goto", "x": 2.0, "z": 5.0})))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(st.mode, RunMode::Paused, "a manoeuvre does not resume by itself");
    api.post("/api/v1/sim/step", Some(json!({"steps": 1}))).await.error_for_status().unwrap();
    assert_eq!(api.state().await.phase, mluas_protocol::Phase::Reposition);
    api.post("/api/v1/sim/manoeuvre", Some(json!({"kind": "land"}))).await.error_for_status().unwrap();
    api.post("/api/v1/sim/resume", None).await.error_for_status().unwrap();
    let end = api.wait_for(Duration::from_secs(20), |s| s.mode == RunMode::Ended).await;
    assert!(
        matches!(end.exit_status, Some(mluas_protocol::ExitStatus::Landed { .. })),
        "{:?}",
        end.exit_status
    );
    let p = problem(api.post("/api/v1/sim/manoeuvre", Some(json!({"kind": "land"}))).await, 409).await;
    assert!(p.rule.unwrap().contains("ended"));
    api.server.shutdown().await;
}
