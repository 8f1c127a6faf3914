//! A client for `mluas-server serve`'s HTTP API (`/api/v1`), typed with the server's own wire types
//! from [`mluas_protocol`], so a Rust program scripts missions without re-declaring them.
//!
//! ```no_run
//! # async fn fly() -> Result<(), mluas_client::Error> {
//! use mluas_client::{Client, MissionRequest, ObjectLocation};
//! let sim = Client::new("http://127.0.0.1:8080");
//! let mission = MissionRequest {
//!     object: Some(ObjectLocation { x: 12.5, z: 0.5 }),
//!     cruise_speed: Some(0.25),
//!     altitude: Some(7.0),
//!     ..Default::default()
//! };
//! sim.send_mission(&mission).await?;
//! let end = sim.wait_until(std::time::Duration::from_secs(300), |s| s.exit_status.is_some()).await?;
//! println!("{:?}", end.exit_status);
//! # Ok(()) }
//! ```

use std::time::{Duration, Instant};

pub use mluas_protocol::api::{Health, Problem, SimStatus};
pub use mluas_protocol::mission::{ActiveMission, MissionRequest, ObjectLocation};
pub use mluas_protocol::state::State;

/// What a call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The server refused the request; its `application/problem+json` body.
    #[error("{} {}: {}{}", .0.status, .0.title, .0.detail,
        .0.field.as_ref().map(|f| format!(" ({f}: {})", .0.rule.as_deref().unwrap_or(""))).unwrap_or_default())]
    Problem(Box<Problem>),
    /// No answer, or one that is not what the API documents.
    #[error("http: {0}")]
    Http(#[from] reqwest::Error),
    /// A request body that does not encode as JSON.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// A wait ran out of time; the last state seen.
    #[error("timed out; last state at t = {} s, mode {:?}", .0.sim_time, .0.mode)]
    Timeout(Box<State>),
}

/// A connection to the server.
#[derive(Debug, Clone)]
pub struct Client {
    base: String,
    http: reqwest::Client,
    token: Option<String>,
}

impl Client {
    /// A client for the server at `url` (e.g. `http://127.0.0.1:8080`).
    pub fn new(url: &str) -> Self {
        Self { base: url.trim_end_matches('/').to_owned(), http: reqwest::Client::new(), token: None }
    }

    /// The bearer token for mutating routes (`MLUAS_API_TOKEN` on the server).
    pub fn with_token(mut self, token: &str) -> Self {
        self.token = Some(token.to_owned());
        self
    }

    async fn call<T: serde::de::DeserializeOwned>(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<&serde_json::Value>,
    ) -> Result<T, Error> {
        let mut req = self.http.request(method, format!("{}/api/v1{path}", self.base));
        if let Some(t) = &self.token {
            req = req.bearer_auth(t);
        }
        if let Some(b) = body {
            req = req.json(b);
        }
        let resp = req.send().await?;
        let problem = resp
            .headers()
            .get(reqwest::header::CONTENT_TYPE)
            .is_some_and(|v| v.as_bytes().starts_with(b"application/problem+json"));
        if problem {
            return Err(Error::Problem(Box::new(resp.json().await?)));
        }
        Ok(resp.error_for_status()?.json().await?)
    }

    /// `GET /health`: the server's health, `ok` or not (a degraded or failed server answers 503
    /// with the same body, which this returns too).
    pub async fn health(&self) -> Result<Health, Error> {
        let resp = self.http.get(format!("{}/api/v1/health", self.base)).send().await?;
        if resp.status() == reqwest::StatusCode::SERVICE_UNAVAILABLE {
            return Ok(resp.json().await?);
        }
        Ok(resp.error_for_status()?.json().await?)
    }

    /// `GET /state`: the full snapshot.
    pub async fn state(&self) -> Result<State, Error> {
        self.call(reqwest::Method::GET, "/state", None).await
    }

    /// `GET /mission`: the active mission as planned.
    pub async fn mission(&self) -> Result<ActiveMission, Error> {
        self.call(reqwest::Method::GET, "/mission", None).await
    }

    /// `POST /mission`: missing fields keep the active values.
    pub async fn send_mission(&self, mission: &MissionRequest) -> Result<ActiveMission, Error> {
        let body = serde_json::to_value(mission)?;
        self.call(reqwest::Method::POST, "/mission", Some(&body)).await
    }

    /// `POST /sim/pause`.
    pub async fn pause(&self) -> Result<SimStatus, Error> {
        self.call(reqwest::Method::POST, "/sim/pause", None).await
    }

    /// `POST /sim/resume`.
    pub async fn resume(&self) -> Result<SimStatus, Error> {
        self.call(reqwest::Method::POST, "/sim/resume", None).await
    }

    /// `POST /sim/reset`: the active mission again from the ground, as a new run.
    pub async fn reset(&self) -> Result<SimStatus, Error> {
        self.call(reqwest::Method::POST, "/sim/reset", None).await
    }

    /// `POST /sim/step`: `steps` physics steps while paused.
    pub async fn step(&self, steps: u64) -> Result<SimStatus, Error> {
        self.call(reqwest::Method::POST, "/sim/step", Some(&serde_json::json!({ "steps": steps }))).await
    }

    /// Reads the state every 50 ms until `done(state)`; [`Error::Timeout`] after `timeout`.
    pub async fn wait_until(&self, timeout: Duration, done: impl Fn(&State) -> bool) -> Result<State, Error> {
        let until = Instant::now() + timeout;
        loop {
            let s = self.state().await?;
            if done(&s) {
                return Ok(s);
            }
            if Instant::now() > until {
                return Err(Error::Timeout(Box::new(s)));
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
