//! The tests' own client of a real server on an ephemeral loopback port (no fixed ports, HTTP
//! only: tests/python covers Zenoh and MAVLink).
#![allow(dead_code)] // each test file uses what it needs

use std::time::{Duration, Instant};

use mluas_protocol::api::Problem;
use mluas_protocol::state::State;
use mluas_server::config::Config;
use mluas_server::serve::Server;
use serde_json::Value;

pub struct Api {
    pub server: Server,
    pub base: String,
    pub client: reqwest::Client,
}

impl Api {
    pub async fn start(edit: impl FnOnce(&mut Config)) -> Self {
        let mut cfg = Config::default();
        cfg.http.listen = "127.0.0.1:0".parse().unwrap();
        // These tests are about HTTP (tests/python covers Zenoh and MAVLink): no fixed ports.
        cfg.zenoh.enabled = false;
        cfg.mavlink.enabled = false;
        cfg.lockstep.udp_listen = "127.0.0.1:0".parse().unwrap();
        edit(&mut cfg);
        let server = Server::start(cfg).await.expect("server starts");
        let base = format!("http://{}", server.http_addr());
        Self { server, base, client: reqwest::Client::new() }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    pub async fn state(&self) -> State {
        self.get("/api/v1/state").await.json().await.unwrap()
    }

    pub async fn post(&self, path: &str, body: Option<Value>) -> reqwest::Response {
        let mut req = self.client.post(self.url(path));
        if let Some(b) = body {
            req = req.json(&b);
        }
        req.send().await.unwrap()
    }

    pub async fn raw(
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
    pub async fn wait_for_health(&self, timeout: Duration, done: impl Fn(&Value) -> bool) -> Value {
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
    pub async fn wait_for(&self, timeout: Duration, done: impl Fn(&State) -> bool) -> State {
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

pub async fn problem(resp: reqwest::Response, status: u16) -> Problem {
    assert_eq!(resp.status().as_u16(), status);
    assert_eq!(resp.headers()["content-type"], "application/problem+json");
    let p: Problem = resp.json().await.unwrap();
    assert_eq!(p.status, status);
    assert!(p.kind.starts_with("urn:mluas:problem:"), "{p:?}");
    p
}
