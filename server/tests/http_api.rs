//! The HTTP API against a real server on an ephemeral loopback port: the routes, the OpenAPI
//! document, access, bounds and every kind of bad input.

use std::time::Duration;

use mluas_protocol::Phase;
use mluas_protocol::api::SimStatus;
use mluas_protocol::state::RunMode;
use mluas_server::config::Config;
use mluas_server::serve::Server;
use serde_json::{Value, json};

mod common;
use common::{Api, problem};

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
        ("/api/v1/sim/manoeuvre", "post"),
        ("/api/v1/sim/time-scale", "put"),
        ("/api/v1/events", "get"),
        ("/api/v1/history", "get"),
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
    cfg.lockstep.udp_listen = "127.0.0.1:0".parse().unwrap();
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
