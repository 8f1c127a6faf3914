//! The HTTP API against a real server on an ephemeral loopback port: missions, simulation controls,
//! event streams, the OpenAPI document, and every kind of bad input.

use std::time::{Duration, Instant};

use mluas_protocol::api::{Problem, SimStatus};
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::{RunMode, State};
use mluas_protocol::{ControllerKind, Phase};
use mluas_server::config::Config;
use mluas_server::serve::Server;
use mluas_sim::scenario::RunLength;
use mluas_sim::simulation::{Simulation, StepOutcome};
use serde_json::{Value, json};

struct Api {
    server: Server,
    base: String,
    client: reqwest::Client,
}

impl Api {
    async fn start(edit: impl FnOnce(&mut Config)) -> Self {
        let mut cfg = Config::default();
        cfg.http.listen = "127.0.0.1:0".parse().unwrap();
        // These tests are about HTTP (tests/python covers Zenoh and MAVLink): no fixed ports.
        cfg.zenoh.enabled = false;
        cfg.mavlink.enabled = false;
        edit(&mut cfg);
        let server = Server::start(cfg).await.expect("server starts");
        let base = format!("http://{}", server.http_addr());
        Self { server, base, client: reqwest::Client::new() }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    async fn state(&self) -> State {
        self.get("/api/v1/state").await.json().await.unwrap()
    }

    async fn post(&self, path: &str, body: Option<Value>) -> reqwest::Response {
        let mut req = self.client.post(self.url(path));
        if let Some(b) = body {
            req = req.json(&b);
        }
        req.send().await.unwrap()
    }

    async fn raw(
        &self,
        method: reqwest::Method,
        path: &str,
        ctype: &str,
        body: Vec<u8>,
    ) -> reqwest::Response {
        self.client
            .request(method, self.url(path))
            .header("content-type", ctype)
            .body(body)
            .send()
            .await
            .unwrap()
    }

    /// Polls `/api/v1/health` (answered 200 or 503) until `done`.
    async fn wait_for_health(&self, timeout: Duration, done: impl Fn(&Value) -> bool) -> Value {
        let until = Instant::now() + timeout;
        loop {
            let r = self.get("/api/v1/health").await;
            let status = r.status().as_u16();
            let h: Value = r.json().await.unwrap();
            assert_eq!(status == 200, h["status"] == "ok", "200 exactly when ok: {h}");
            if done(&h) {
                return h;
            }
            assert!(Instant::now() < until, "health never got there: {h}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Polls the state until `done` holds or `timeout` passes.
    async fn wait_for(&self, timeout: Duration, done: impl Fn(&State) -> bool) -> State {
        let until = Instant::now() + timeout;
        loop {
            let s = self.state().await;
            if done(&s) || Instant::now() > until {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

async fn problem(resp: reqwest::Response, status: u16) -> Problem {
    assert_eq!(resp.status().as_u16(), status);
    assert_eq!(resp.headers()["content-type"], "application/problem+json");
    let p: Problem = resp.json().await.unwrap();
    assert_eq!(p.status, status);
    assert!(p.kind.starts_with("urn:mluas:problem:"), "{p:?}");
    p
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_state_metrics_and_every_documented_route_exists() {
    let api = Api::start(|c| c.serve.paused = true).await;
    let health: Value = api.get("/api/v1/health").await.json().await.unwrap();
    assert_eq!(health["status"], "ok");
    let s = api.state().await;
    assert_eq!((s.run, s.steps, s.mode, s.phase), (1, 0, RunMode::Paused, Phase::Reach));
    assert_eq!(s.mavs.map(|m| m.index), [1, 2, 3, 4]);
    assert_eq!(s.payloads.map(|p| p.index), [1, 2, 3]);
    assert!(s.payloads.iter().all(|p| !p.attached && p.object.is_some()));
    let metrics = api.get("/metrics").await.text().await.unwrap();
    assert!(metrics.contains("mluas_steps_total 0") && metrics.contains("mluas_tick_lateness_p99_seconds"));

    let doc: Value = api.get("/api/v1/openapi.json").await.json().await.unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"), "{}", doc["openapi"]);
    let paths = doc["paths"].as_object().unwrap();
    let expected = [
        ("/api/v1/health", "get"),
        ("/api/v1/state", "get"),
        ("/api/v1/mission", "get"),
        ("/api/v1/mission", "post"),
        ("/api/v1/sim/pause", "post"),
        ("/api/v1/sim/resume", "post"),
        ("/api/v1/sim/reset", "post"),
        ("/api/v1/sim/step", "post"),
        ("/api/v1/sim/time-scale", "put"),
        ("/api/v1/events", "get"),
        ("/api/v1/openapi.json", "get"),
        ("/metrics", "get"),
        ("/api/v1/wind", "get"),
        ("/api/v1/wind", "put"),
        ("/api/v1/faults", "get"),
        ("/api/v1/faults", "post"),
        ("/api/v1/faults", "delete"),
        ("/api/v1/faults/{id}", "delete"),
        ("/api/v1/target", "get"),
        ("/api/v1/target", "put"),
    ];
    let documented: usize = paths.values().map(|p| p.as_object().unwrap().len()).sum();

    assert_eq!(documented, expected.len(), "{:?}", paths.keys().collect::<Vec<_>>());
    for (path, method) in expected {
        assert!(paths[path].get(method).is_some(), "{method} {path} undocumented");
        if path.contains("{id}") {
            // A fault of this run, so that its route answers.
            let fault = json!({"at": 50.0, "kind": "release", "hook": 1});
            let added: Value = api.post("/api/v1/faults", Some(fault)).await.json().await.unwrap();
            assert!(added["id"].is_u64(), "{added}");
        }
        let path = &path.replace("{id}", "1");
        // The server serves what it documents: no 404 or 405 on any documented route.
        let m = reqwest::Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
        let status = if path == "/api/v1/events" {
            let r = api.client.request(m, api.url(path)).send().await.unwrap();
            r.status()
        } else {
            api.raw(m, path, "application/json", b"{}".to_vec()).await.status()
        };
        assert!(status != 404 && status != 405, "{method} {path}: {status}");
    }
    problem(api.get("/api/v1/nothing").await, 404).await;
    problem(api.client.delete(api.url("/api/v1/state")).send().await.unwrap(), 405).await;
    api.server.shutdown().await;
}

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
        (json!({"kind": "motor", "mav": 1, "thrust_scale": 0.5, "at": 1.0}), "at"),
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
async fn bad_input_gets_a_problem_naming_the_field_and_loses_nothing() {
    let api = Api::start(|c| {
        c.serve.paused = true;
        c.http.body_limit = 1024;
    })
    .await;
    let post = reqwest::Method::POST;
    let json = "application/json";
    let cases: Vec<(&str, &[u8], u16, &str)> = vec![
        (json, b"{\"object\": {\"x\": 12", 400, "body"),
        (json, b"{\"cruise_speed\": 1e999}", 400, "body"),
        (json, b"{} trailing", 400, "body"),
        (json, b"{\"speed\": 1}", 422, "speed"),
        (json, b"{\"object\": {\"x\": 1, \"y\": 2}}", 422, "object.y"),
        (json, b"{\"cruise_speed\": \"fast\"}", 422, "cruise_speed"),
        (json, b"{\"cruise_speed\": -1}", 422, "cruise_speed"),
        (json, b"{\"altitude\": 500}", 422, "altitude"),
        (json, b"{\"object_masses\": [0.3, 9, 0]}", 422, "object_masses[1]"),
        (json, b"{\"object\": {\"x\": 2, \"z\": 0.5}}", 422, "object.x"),
        (json, b"[]", 422, "body"),
        (json, b"", 422, "body"),
        ("text/plain", b"{}", 415, ""),
    ];
    for (ctype, body, status, field) in cases {
        let p = problem(api.raw(post.clone(), "/api/v1/mission", ctype, body.to_vec()).await, status).await;
        if !field.is_empty() {
            assert_eq!(p.field.as_deref(), Some(field), "{}: {p:?}", String::from_utf8_lossy(body));
            assert!(p.rule.is_some_and(|r| !r.is_empty()));
        }
    }
    let unreachable =
        api.raw(post.clone(), "/api/v1/mission", json, br#"{"object": {"x": 2, "z": 0.5}}"#.to_vec());
    assert!(problem(unreachable.await, 422).await.rule.unwrap().contains("unreachable"));
    let big = format!("{{\"cruise_speed\": 0.25{}}}", " ".repeat(2000));
    assert_eq!(
        problem(api.raw(post.clone(), "/api/v1/mission", json, big.into_bytes()).await, 413)
            .await
            .field
            .as_deref(),
        Some("body")
    );
    let put = reqwest::Method::PUT;
    for (body, field) in [
        (&br#"{"time_scale": 0}"#[..], "time_scale"),
        (br#"{"time_scale": 2, "free_running": true}"#, "free_running"),
        (br"{}", "time_scale"),
        (br#"{"scale": 2}"#, "scale"),
    ] {
        let p = problem(api.raw(put.clone(), "/api/v1/sim/time-scale", json, body.to_vec()).await, 422).await;
        assert_eq!(p.field.as_deref(), Some(field));
    }
    let p = problem(api.post("/api/v1/sim/step", Some(json!({"steps": 0}))).await, 422).await;
    assert_eq!(p.field.as_deref(), Some("steps"));
    let p = problem(api.get("/api/v1/events?rate=1e9").await, 422).await;
    assert_eq!(p.field.as_deref(), Some("rate"));
    // Nothing was lost: the loop is where it was and takes commands.
    let s = api.state().await;
    assert_eq!((s.run, s.steps, s.mode), (1, 0, RunMode::Paused));
    assert_eq!(s.mission.object.x, 12.5);
    let st: SimStatus = api.post("/api/v1/sim/step", Some(json!({"steps": 10}))).await.json().await.unwrap();
    assert_eq!(st.steps, 10);
    api.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_configured_token_guards_every_mutating_route_and_only_those() {
    let api = Api::start(|c| {
        c.serve.paused = true;
        c.http.api_token = Some("s3cret".into());
    })
    .await;
    for path in [
        "/api/v1/sim/pause",
        "/api/v1/sim/resume",
        "/api/v1/sim/reset",
        "/api/v1/sim/step",
        "/api/v1/mission",
    ] {
        let p = problem(api.post(path, Some(json!({}))).await, 401).await;
        assert!(p.detail.contains("Bearer"));
        let wrong = api.client.post(api.url(path)).bearer_auth("nope").json(&json!({})).send().await.unwrap();
        problem(wrong, 401).await;
    }
    let put = api
        .client
        .put(api.url("/api/v1/sim/time-scale"))
        .json(&json!({"time_scale": 2}))
        .send()
        .await
        .unwrap();
    problem(put, 401).await;
    assert_eq!(api.get("/api/v1/state").await.status(), 200);
    let ok = api.client.post(api.url("/api/v1/sim/step")).bearer_auth("s3cret").send().await.unwrap();
    assert_eq!(ok.status(), 200);
    assert_eq!(api.state().await.steps, 1);
    api.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_is_refused_at_once_and_garbage_never_hurts_the_server() {
    let api = Api::start(|c| {
        c.serve.paused = true;
        c.serve.command_queue = 1;
    })
    .await;
    // Each command keeps the loop busy for tens of ms; twenty at once overflow a queue of one.
    let sends = (0..20).map(|_| api.post("/api/v1/sim/step", Some(json!({"steps": 20000}))));
    let statuses: Vec<u16> =
        futures_util::future::join_all(sends).await.iter().map(|r| r.status().as_u16()).collect();
    let ok = statuses.iter().filter(|&&s| s == 200).count() as u64;
    assert!(ok >= 1 && statuses.contains(&503), "{statuses:?}");
    assert!(statuses.iter().all(|&s| s == 200 || s == 503), "{statuses:?}");
    let s = api.state().await;
    assert_eq!(s.steps, 20000 * ok, "exactly the accepted commands were applied");
    assert_eq!(s.loop_stats.commands_dropped, 20 - ok);

    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let alphabet = br#"{}[]":,.-+eE0123456789 abcxyzobjectcruise_speedaltitudetruefalsenull\"#;
    for _ in 0..200 {
        let n = (rng.next_u64() % 64) as usize;
        let body: Vec<u8> = (0..n).map(|_| alphabet[(rng.next_u64() as usize) % alphabet.len()]).collect();
        let r = api.raw(reqwest::Method::POST, "/api/v1/mission", "application/json", body).await;
        assert!([202, 400, 409, 422].contains(&r.status().as_u16()), "{}", r.status());
    }
    assert_eq!(api.get("/api/v1/health").await.status(), 200);
    api.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_that_cannot_start_fails_the_start_and_names_its_setting() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let mut cfg = Config::default();
    cfg.http.listen = taken.local_addr().unwrap();
    cfg.zenoh.enabled = false;
    cfg.mavlink.enabled = false;
    let err = Server::start(cfg.clone()).await.err().expect("the port is taken");
    assert!(err.to_string().contains("http.listen"), "{err}");
    // A failed start leaves nothing behind that stops the next: the same config on a free port starts.
    cfg.http.listen = "127.0.0.1:0".parse().unwrap();
    Server::start(cfg).await.unwrap().shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_tells_the_truth_when_the_loop_stops_and_the_server_ends() {
    let api = Api::start(|_| {}).await;
    // (On a loaded machine the first second may read `degraded`, off pace: wait for it to settle.)
    let h = api.wait_for_health(Duration::from_secs(5), |h| h["status"] == "ok").await;
    assert_eq!(h["status"], "ok");
    assert!(h["simulation"]["alive"].as_bool().unwrap() && h["simulation"]["on_pace"].as_bool().unwrap());
    assert!(h["tasks"].as_array().unwrap().iter().any(|t| t["name"] == "http.accept" && t["up"] == true));
    api.server.stop_loop();
    let failed = api.wait_for_health(Duration::from_secs(2), |h| h["status"] == "failed").await;
    assert_eq!(failed["simulation"]["alive"], false);
    assert!(failed["problems"].to_string().contains("the simulation loop has stopped"), "{failed}");
    tokio::time::timeout(Duration::from_secs(2), api.server.fatal().cancelled())
        .await
        .expect("the loop's death ends the server");
    api.server.shutdown().await;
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
