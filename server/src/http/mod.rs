//! The HTTP API (axum), versioned under `/api/v1`, and `/metrics`.
//!
//! **Owns:** the routes, their OpenAPI description and the HTTP side of errors. **Must not touch:**
//! the simulation (handlers only read snapshots and queue commands through
//! [`crate::realtime::Handle`], so no request can block or delay a step) or another interface.
//!
//! Every route is declared once, with its OpenAPI description (utoipa), and registered through
//! `utoipa_axum::routes!`, so `GET /api/v1/openapi.json` lists exactly the routes the server
//! serves. Reads are open; when an API token is configured, every mutating route needs
//! `Authorization: Bearer <token>`. Every error is `application/problem+json`
//! ([`crate::problem`], [`body`]).

pub mod body;
pub mod disturbance;
pub mod openapi;
pub mod server;
pub mod target;

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::extract::{RawQuery, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use futures_util::{Stream, StreamExt};
use mluas_protocol::MissionRequest;
use mluas_protocol::api::{Health, HealthStatus, Problem, SimStatus, StepRequest, TimeScaleRequest};
use mluas_protocol::mission::{ActiveMission, Manoeuvre};
use mluas_protocol::state::State as SimState;
use sha2::Digest;
use subtle::ConstantTimeEq;
use tokio_stream::wrappers::IntervalStream;
use tokio_util::sync::CancellationToken;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use body::JsonBody;
use mluas_protocol::streams::BusEvent;

use crate::config::HttpConfig;
use crate::metrics::Metrics;
use crate::problem::{ApiError, PROBLEM_JSON};
use crate::realtime::{Command, Handle, Heard, Listener, Pace};
use crate::supervise::Supervisor;
use openapi::{BodyProblems, CommandProblems};

/// What every handler shares.
#[derive(Clone)]
pub struct App {
    handle: Handle,
    /// The API token's SHA-256 (compared in constant time, whatever the length given).
    token: Option<[u8; 32]>,
    started: Instant,
    body_limit: usize,
    max_event_rate: f64,
    shutdown: CancellationToken,
    openapi: Arc<OnceLock<String>>,
    metrics: Arc<Metrics>,
    supervisor: Supervisor,
    states: Arc<StateCache>,
    history: crate::history::History,
    streams_open: Arc<AtomicUsize>,
    max_event_streams: usize,
}

/// The router, with its state, for `cfg`; `/metrics` encodes `metrics`; health reads the
/// supervisor's tasks; event streams end with its shutdown.
pub fn router(handle: Handle, cfg: &HttpConfig, supervisor: Supervisor, metrics: Arc<Metrics>) -> Router {
    let shutdown = supervisor.shutdown().clone();
    let app = App {
        metrics,
        supervisor,
        handle,
        token: cfg.api_token.as_deref().map(token_digest),
        started: Instant::now(),
        body_limit: cfg.body_limit,
        max_event_rate: cfg.max_event_rate,
        shutdown,
        openapi: Arc::new(OnceLock::new()),
        states: Arc::default(),
        history: crate::history::History::default(),
        streams_open: Arc::default(),
        max_event_streams: cfg.max_event_streams,
    };
    let (h, history, states, stop) =
        (app.handle.clone(), app.history.clone(), app.states.clone(), app.shutdown.clone());
    app.supervisor.spawn("http.history", move || {
        let states = states.clone();
        crate::history::record(h.clone(), history.clone(), move |h| states.json(h), stop.clone())
    });
    let writes = OpenApiRouter::new()
        .routes(routes!(post_mission))
        .routes(routes!(pause))
        .routes(routes!(resume))
        .routes(routes!(reset))
        .routes(routes!(step))
        .routes(routes!(manoeuvre))
        .routes(routes!(time_scale))
        .routes(routes!(disturbance::put_wind))
        .routes(routes!(target::put_target))
        .routes(routes!(disturbance::post_fault, disturbance::clear_faults))
        .routes(routes!(disturbance::clear_fault))
        .route_layer(axum::middleware::from_fn_with_state(app.clone(), require_token));
    let (router, api) = OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(health))
        .routes(routes!(state))
        .routes(routes!(get_mission))
        .routes(routes!(disturbance::get_wind))
        .routes(routes!(target::get_target))
        .routes(routes!(disturbance::list_faults))
        .routes(routes!(events))
        .routes(routes!(get_history))
        .routes(routes!(openapi))
        .routes(routes!(metrics_text))
        .merge(writes)
        .split_for_parts();
    let _ = app.openapi.set(openapi::document(&api, cfg.max_event_rate));
    router
        .merge(crate::dashboard::router())
        .fallback(|req: Request| async move {
            let path = req.uri().path().to_string();
            body::drain(req).await;
            ApiError::not_found(&path)
        })
        .method_not_allowed_fallback(|req: Request| async move {
            body::drain(req).await;
            ApiError::method_not_allowed()
        })
        .layer(axum::extract::DefaultBodyLimit::max(cfg.body_limit))
        .with_state(app)
}

pub(crate) fn token_digest(token: &str) -> [u8; 32] {
    sha2::Sha256::digest(token.as_bytes()).into()
}

/// Whether `given` is the token whose digest is `want` (compared in constant time).
pub(crate) fn token_matches(given: &str, want: &[u8; 32]) -> bool {
    bool::from(token_digest(given).ct_eq(want))
}

/// The bearer token of `Authorization` (the scheme is case-insensitive, RFC 7235).
fn bearer(req: &Request) -> &str {
    let value = req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).unwrap_or("");
    match value.split_once(' ') {
        Some((scheme, token)) if scheme.eq_ignore_ascii_case("bearer") => token.trim(),
        _ => "",
    }
}

async fn require_token(State(app): State<App>, req: Request, next: Next) -> Response {
    if let Some(token) = &app.token
        && !token_matches(bearer(&req), token)
    {
        body::drain(req).await;
        return ApiError::unauthorized().into_response();
    }
    next.run(req).await
}

/// Liveness and readiness: the simulation loop (alive, on its pace) and every service task.
#[utoipa::path(get, path = "/api/v1/health", tag = "server",
    responses((status = 200, description = "Everything runs", body = Health),
        (status = 503, description = "Degraded (off pace, a task down) or failed (the loop has stopped)", body = Health)))]
async fn health(State(app): State<App>) -> Response {
    let h = crate::health::assess(&app.handle, &app.supervisor, app.started);
    let status = if h.status == HealthStatus::Ok { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
    (status, Json(h)).into_response()
}

/// The full snapshot of the latest step.
#[utoipa::path(get, path = "/api/v1/state", tag = "simulation",
    responses((status = 200, description = "The latest snapshot", body = SimState)))]
async fn state(State(app): State<App>) -> Response {
    let json = app.states.json(&app.handle);
    ([(header::CONTENT_TYPE, "application/json")], json.to_string()).into_response()
}

/// The latest snapshot's wire form, serialised once per published snapshot for every reader
/// (`GET /api/v1/state` and every event stream), not once per request.
#[derive(Default)]
pub struct StateCache {
    last: std::sync::Mutex<Option<(Arc<crate::snapshot::Snapshot>, Arc<str>)>>,
}

impl StateCache {
    /// The JSON of `handle`'s latest snapshot.
    pub fn json(&self, handle: &Handle) -> Arc<str> {
        let snap = handle.snapshot();
        let mut last = self.last.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((s, json)) = last.as_ref()
            && Arc::ptr_eq(s, &snap)
        {
            return json.clone();
        }
        let json: Arc<str> = serde_json::to_string(&snap.to_state()).unwrap_or_default().into();
        *last = Some((snap, json.clone()));
        json
    }
}

/// The mission being flown.
#[utoipa::path(get, path = "/api/v1/mission", tag = "mission",
    responses((status = 200, description = "The active mission", body = ActiveMission)))]
async fn get_mission(State(app): State<App>) -> Json<ActiveMission> {
    Json(app.handle.snapshot().mission)
}

/// Submits a mission. Missing fields keep the active mission's values. When the run has ended or
/// not begun, the mission starts a new run from the ground; in flight it is re-planned from the
/// current reference (no jump), which is refused during the swoop (409), as is a change of
/// controller or allocation (409).
#[utoipa::path(post, path = "/api/v1/mission", tag = "mission", request_body = MissionRequest,
    security((), ("bearer" = [])),
    responses(
        (status = 202, description = "Accepted and planned", body = ActiveMission),
        (status = 409, description = "Not valid now", body = Problem, content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
async fn post_mission(
    State(app): State<App>,
    JsonBody(req): JsonBody<MissionRequest, false>,
) -> Result<Response, ApiError> {
    let accepted = app.handle.request(|r| Command::Mission(Box::new(req), r)).await?;
    Ok((StatusCode::ACCEPTED, [(header::LOCATION, "/api/v1/mission")], Json(accepted)).into_response())
}

async fn control(
    app: &App,
    make: impl FnOnce(crate::realtime::Reply<SimStatus>) -> Command,
) -> Result<Json<SimStatus>, ApiError> {
    Ok(Json(app.handle.request(make).await?))
}

/// Holds the simulation at the next step boundary (409 unless running).
#[utoipa::path(post, path = "/api/v1/sim/pause", tag = "simulation", security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON),
        CommandProblems))]
async fn pause(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Pause).await
}

/// Continues stepping (409 unless paused).
#[utoipa::path(post, path = "/api/v1/sim/resume", tag = "simulation", security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON),
        CommandProblems))]
async fn resume(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Resume).await
}

/// Restarts the active mission from the ground at t = 0 as a new run (paused stays paused).
#[utoipa::path(post, path = "/api/v1/sim/reset", tag = "simulation", security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus),
        (status = 422, description = "The scenario cannot run now", body = Problem, content_type = PROBLEM_JSON),
        CommandProblems))]
async fn reset(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Reset).await
}

/// Takes `steps` physics steps (default 1) while paused (409 otherwise).
#[utoipa::path(post, path = "/api/v1/sim/step", tag = "simulation", request_body(content = Option<StepRequest>),
    security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
async fn step(
    State(app): State<App>,
    JsonBody(req): JsonBody<StepRequest, true>,
) -> Result<Json<SimStatus>, ApiError> {
    control(&app, |r| Command::Step(req.steps, r)).await
}

/// Flies a manoeuvre instead of the swoop, until the next mission: `{"kind": "goto", "x": 4,
/// "z": 10}` (the chain's centre there, held), `{"kind": "land"}` (down where it is, payloads set
/// down, the run ends `landed`), `{"kind": "return", "altitude": 8}` (back over the start, then
/// land). 409 in the swoop or after the end; 422 for a point out of bounds.
#[utoipa::path(post, path = "/api/v1/sim/manoeuvre", tag = "simulation", request_body = Manoeuvre,
    security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
async fn manoeuvre(
    State(app): State<App>,
    JsonBody(m): JsonBody<Manoeuvre, false>,
) -> Result<Json<SimStatus>, ApiError> {
    control(&app, |r| Command::Manoeuvre(m, false, r)).await
}

/// Sets the pacing: `{"time_scale": 10}` (1 = real time) or `{"free_running": true}`.
#[utoipa::path(put, path = "/api/v1/sim/time-scale", tag = "simulation", request_body = TimeScaleRequest,
    security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), BodyProblems, CommandProblems))]
async fn time_scale(
    State(app): State<App>,
    JsonBody(req): JsonBody<TimeScaleRequest, false>,
) -> Result<Json<SimStatus>, ApiError> {
    let pace = match (req.time_scale, req.free_running) {
        (Some(s), None | Some(false)) => Pace::scaled(s)?,
        (None, Some(true)) => Pace::FreeRunning,
        (Some(_), Some(true)) => {
            return Err(ApiError::invalid(
                "free_running",
                "give either `time_scale` or `free_running`, not both",
            ));
        }
        (None, _) => {
            return Err(ApiError::invalid(
                "time_scale",
                "give `time_scale` (a number) or `free_running: true`",
            ));
        }
    };
    control(&app, |r| Command::SetPace(pace, r)).await
}

/// Server-sent events: `state` (the full snapshot) at `rate` Hz (default 10; 0 = none; else at
/// least 0.1 and at most the configured maximum), one immediately on connect, and every notice as
/// it happens: `phase_change`, `pick`, `miss`, `fault_injected`, `fault_cleared`, `wind_changed`,
/// `exit` (data: the event), `mission` (data: the active
/// mission), `failsafe` (lockstep: the external controller went silent or came back), and `lagged`
/// (data: how many notices this client missed by reading too slowly). At most
/// `http.max_event_streams` streams are open at once; one more is refused with 503.
#[utoipa::path(get, path = "/api/v1/events", tag = "simulation",
    params(("rate" = Option<f64>, Query, minimum = 0, description = "State events per second: 0 (none), or in [0.1, max_event_rate]")),
    responses((status = 200, description = "An event stream", content_type = "text/event-stream", body = String),
        (status = 422, body = Problem, content_type = PROBLEM_JSON),
        (status = 503, description = "Too many event streams open", body = Problem, content_type = PROBLEM_JSON)))]
async fn events(State(app): State<App>, RawQuery(query): RawQuery) -> Result<Response, ApiError> {
    let period = event_period(query.as_deref(), app.max_event_rate)?;
    let slot = StreamSlot::take(&app.streams_open, app.max_event_streams)?;
    let (handle, states) = (app.handle.clone(), app.states.clone());
    let first = futures_util::stream::once({
        let (h, c) = (handle.clone(), states.clone());
        async move { state_event(&c, &h) }
    });
    let notices = handle.notices(&app.shutdown, Listener::Sse).into_stream().map(|heard| match heard {
        Heard::Notice(notice) => notice_event(&notice),
        Heard::Lagged(k) => SseEvent::default().event("lagged").data(k.to_string()),
    });
    type Events = Pin<Box<dyn Stream<Item = SseEvent> + Send>>;
    let ticks: Events = match period {
        Some(period) => {
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            tick.reset();
            Box::pin(IntervalStream::new(tick).map(move |_| state_event(&states, &handle)))
        }
        None => Box::pin(futures_util::stream::pending()),
    };
    let stream = first
        .chain(futures_util::stream::select(notices, ticks))
        // The slot is freed when the stream is dropped (the client has gone, or shutdown).
        .map(move |e| {
            let _held = &slot;
            Ok::<_, Infallible>(e)
        })
        .take_until(app.shutdown.clone().cancelled_owned());
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}

/// The recent past, for a client that joins late: the run's states over the last 30 s of sim time
/// (one every 0.2 s, as `GET /api/v1/state` gives them), and its events so far as the event stream
/// names them (`{"event": "pick", "data": {…}}`, at most 512, the oldest dropped and counted in
/// `events_dropped`). The dashboard draws its plots and log from it when it opens.
#[utoipa::path(get, path = "/api/v1/history", tag = "simulation",
    responses((status = 200, description = "`{\"run\", \"window_s\", \"states\": [State], \"events\": [{\"event\", \"data\"}], \"events_dropped\"}`",
        content_type = "application/json", body = Object)))]
async fn get_history(State(app): State<App>) -> Response {
    app.history.observe(&app.handle, |h| app.states.json(h));
    ([(axum::http::header::CONTENT_TYPE, "application/json")], app.history.json()).into_response()
}

/// Lowest non-zero state rate of an event stream, Hz.
pub const MIN_EVENT_RATE: f64 = 0.1;

/// The period of a stream's state events asked for by `query` (`None`: no state events).
pub(crate) fn event_period(query: Option<&str>, max: f64) -> Result<Option<Duration>, ApiError> {
    let pairs: Vec<(String, String)> = serde_urlencoded::from_str(query.unwrap_or(""))
        .map_err(|e| ApiError::invalid("query", format!("must be a URL-encoded query string: {e}")))?;
    let mut rate = 10.0_f64.min(max);
    for (key, value) in pairs {
        if key != "rate" {
            return Err(ApiError::invalid(key, "unknown query parameter (the only one is `rate`)"));
        }
        rate = value
            .parse::<f64>()
            .ok()
            .filter(|r| *r == 0.0 || (MIN_EVENT_RATE..=max).contains(r))
            .ok_or_else(|| {
                ApiError::invalid(
                    "rate",
                    format!("must be 0 or a number in [{MIN_EVENT_RATE}, {max}] Hz (got {value:?})"),
                )
            })?;
    }
    Ok((rate > 0.0).then(|| Duration::try_from_secs_f64(1.0 / rate).unwrap_or(Duration::from_secs(10))))
}

/// One open event stream's place among the `http.max_event_streams`.
pub(crate) struct StreamSlot(Arc<AtomicUsize>);

impl StreamSlot {
    pub(crate) fn take(open: &Arc<AtomicUsize>, max: usize) -> Result<Self, ApiError> {
        if open.fetch_add(1, Ordering::AcqRel) >= max {
            open.fetch_sub(1, Ordering::AcqRel);
            let mut p = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "too-many-streams",
                "Too many event streams",
                format!("the server serves at most {max} event streams at once; retry shortly"),
            );
            p.0.rule = Some(format!("at most {max} event streams (http.max_event_streams)"));
            return Err(p);
        }
        Ok(Self(open.clone()))
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

fn state_event(states: &StateCache, handle: &Handle) -> SseEvent {
    SseEvent::default().event("state").data(states.json(handle).as_ref())
}

fn notice_event(notice: &BusEvent) -> SseEvent {
    match notice {
        BusEvent::Run { event, .. } => json_event(event.kind(), event),
        BusEvent::Mission { mission } => json_event("mission", mission),
        failsafe @ BusEvent::Failsafe { .. } => json_event("failsafe", failsafe),
    }
}

fn json_event(name: &str, data: &impl serde::Serialize) -> SseEvent {
    SseEvent::default().event(name).data(serde_json::to_string(data).unwrap_or_default())
}

/// This API's OpenAPI 3.1 document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "server",
    responses((status = 200, description = "The OpenAPI document", content_type = "application/json", body = Object)))]
async fn openapi(State(app): State<App>) -> Response {
    let doc = app.openapi.get().cloned().unwrap_or_default();
    ([(header::CONTENT_TYPE, "application/json")], doc).into_response()
}

/// Prometheus/OpenMetrics exposition of the loop's statistics.
#[utoipa::path(get, path = "/metrics", tag = "server",
    responses((status = 200, description = "OpenMetrics text", content_type = "application/openmetrics-text", body = String)))]
async fn metrics_text(State(app): State<App>) -> Response {
    let ctype = "application/openmetrics-text; version=1.0.0; charset=utf-8";
    ([(header::CONTENT_TYPE, ctype)], app.metrics.encode()).into_response()
}
