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

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::extract::{RawQuery, Request, State};
use axum::http::{StatusCode, Uri, header};
use axum::middleware::Next;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use futures_util::{Stream, StreamExt};
use mluas_protocol::api::{Health, Problem, SimStatus, StepRequest, TimeScaleRequest};
use mluas_protocol::mission::ActiveMission;
use mluas_protocol::state::State as SimState;
use mluas_protocol::{Event, MissionRequest};
use subtle::ConstantTimeEq;
use tokio_stream::wrappers::IntervalStream;
use tokio_util::sync::CancellationToken;
use utoipa::OpenApi;
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use body::JsonBody;
use mluas_protocol::streams::BusEvent;

use crate::config::HttpConfig;
use crate::metrics::Metrics;
use crate::problem::{ApiError, PROBLEM_JSON};
use crate::realtime::{Command, Handle, Heard, Pace};

/// What every handler shares.
#[derive(Clone)]
pub struct App {
    handle: Handle,
    token: Option<Arc<str>>,
    started: Instant,
    body_limit: usize,
    max_event_rate: f64,
    shutdown: CancellationToken,
    openapi: Arc<OnceLock<String>>,
    metrics: Arc<Metrics>,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "mluas",
        description = "Co-simulation server for the ML-UAS flying kinematic chain: missions, \
                       simulation controls, state and events. Errors are application/problem+json \
                       (RFC 9457) naming the field and the rule."
    ),
    modifiers(&BearerAuth),
    components(schemas(Event, Problem))
)]
struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

/// The router, with its state, for `cfg`; `/metrics` encodes `metrics`.
pub fn router(
    handle: Handle,
    cfg: &HttpConfig,
    shutdown: CancellationToken,
    metrics: Arc<Metrics>,
) -> Router {
    let app = App {
        metrics,
        handle,
        token: cfg.api_token.as_deref().map(Arc::from),
        started: Instant::now(),
        body_limit: cfg.body_limit,
        max_event_rate: cfg.max_event_rate,
        shutdown,
        openapi: Arc::new(OnceLock::new()),
    };
    let writes = OpenApiRouter::new()
        .routes(routes!(post_mission))
        .routes(routes!(pause))
        .routes(routes!(resume))
        .routes(routes!(reset))
        .routes(routes!(step))
        .routes(routes!(time_scale))
        .route_layer(axum::middleware::from_fn_with_state(app.clone(), require_token));
    let (router, api) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(health))
        .routes(routes!(state))
        .routes(routes!(get_mission))
        .routes(routes!(events))
        .routes(routes!(openapi))
        .routes(routes!(metrics_text))
        .merge(writes)
        .split_for_parts();
    let _ = app.openapi.set(api.to_pretty_json().unwrap_or_default());
    router
        .fallback(|uri: Uri| async move { ApiError::not_found(uri.path()) })
        .method_not_allowed_fallback(|| async { ApiError::method_not_allowed() })
        .layer(axum::extract::DefaultBodyLimit::max(cfg.body_limit))
        .with_state(app)
}

async fn require_token(State(app): State<App>, req: Request, next: Next) -> Response {
    if let Some(token) = &app.token {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .unwrap_or("");
        if !bool::from(given.as_bytes().ct_eq(token.as_bytes())) {
            return ApiError::unauthorized().into_response();
        }
    }
    next.run(req).await
}

/// Liveness, with the sim time and mode.
#[utoipa::path(get, path = "/api/v1/health", tag = "server",
    responses((status = 200, description = "The server is up", body = Health)))]
async fn health(State(app): State<App>) -> Json<Health> {
    let snap = app.handle.snapshot();
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        uptime: app.started.elapsed().as_secs_f64(),
        sim_time: snap.sim_time(),
        mode: snap.mode,
    })
}

/// The full snapshot of the latest step.
#[utoipa::path(get, path = "/api/v1/state", tag = "simulation",
    responses((status = 200, description = "The latest snapshot", body = SimState)))]
async fn state(State(app): State<App>) -> Json<SimState> {
    Json(app.handle.snapshot().to_state())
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
        (status = 400, description = "Malformed JSON", body = Problem, content_type = PROBLEM_JSON),
        (status = 401, description = "Missing or wrong token", body = Problem, content_type = PROBLEM_JSON),
        (status = 409, description = "Not valid now", body = Problem, content_type = PROBLEM_JSON),
        (status = 413, description = "Body too large", body = Problem, content_type = PROBLEM_JSON),
        (status = 415, description = "Body is not JSON", body = Problem, content_type = PROBLEM_JSON),
        (status = 422, description = "Invalid field", body = Problem, content_type = PROBLEM_JSON),
        (status = 503, description = "Command queue full", body = Problem, content_type = PROBLEM_JSON)))]
async fn post_mission(
    State(app): State<App>,
    JsonBody(req): JsonBody<MissionRequest, false>,
) -> Result<Response, ApiError> {
    let accepted = app.handle.request(|r| Command::Mission(req, r)).await?;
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
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON)))]
async fn pause(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Pause).await
}

/// Continues stepping (409 unless paused).
#[utoipa::path(post, path = "/api/v1/sim/resume", tag = "simulation", security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON)))]
async fn resume(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Resume).await
}

/// Restarts the active mission from the ground at t = 0 as a new run (paused stays paused).
#[utoipa::path(post, path = "/api/v1/sim/reset", tag = "simulation", security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus)))]
async fn reset(State(app): State<App>) -> Result<Json<SimStatus>, ApiError> {
    control(&app, Command::Reset).await
}

/// Takes `steps` physics steps (default 1) while paused (409 otherwise).
#[utoipa::path(post, path = "/api/v1/sim/step", tag = "simulation", request_body(content = Option<StepRequest>),
    security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 409, body = Problem, content_type = PROBLEM_JSON),
        (status = 422, body = Problem, content_type = PROBLEM_JSON)))]
async fn step(
    State(app): State<App>,
    JsonBody(req): JsonBody<StepRequest, true>,
) -> Result<Json<SimStatus>, ApiError> {
    control(&app, |r| Command::Step(req.steps, r)).await
}

/// Sets the pacing: `{"time_scale": 10}` (1 = real time) or `{"free_running": true}`.
#[utoipa::path(put, path = "/api/v1/sim/time-scale", tag = "simulation", request_body = TimeScaleRequest,
    security((), ("bearer" = [])),
    responses((status = 200, body = SimStatus), (status = 422, body = Problem, content_type = PROBLEM_JSON)))]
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

/// Server-sent events: `state` (the full snapshot) at `rate` Hz (default 10; 0 = none; at most the
/// configured maximum), one immediately on connect, and every notice as it happens: `phase_change`,
/// `pick`, `miss`, `exit` (data: the event), `mission` (data: the active mission), `failsafe`
/// (lockstep: the external controller went silent or came back), and `lagged`
/// (data: how many notices this client missed by reading too slowly).
#[utoipa::path(get, path = "/api/v1/events", tag = "simulation",
    params(("rate" = Option<f64>, Query, description = "State events per second, in [0, max_event_rate]")),
    responses((status = 200, description = "An event stream", content_type = "text/event-stream", body = String),
        (status = 422, body = Problem, content_type = PROBLEM_JSON)))]
async fn events(State(app): State<App>, RawQuery(query): RawQuery) -> Result<Response, ApiError> {
    let rate = event_rate(query.as_deref(), app.max_event_rate)?;
    let handle = app.handle.clone();
    let first = futures_util::stream::once({
        let h = handle.clone();
        async move { state_event(&h) }
    });
    let notices = handle.notices(&app.shutdown).into_stream().map(|heard| match heard {
        Heard::Notice(notice) => notice_event(&notice),
        Heard::Lagged(k) => SseEvent::default().event("lagged").data(k.to_string()),
    });
    type Events = Pin<Box<dyn Stream<Item = SseEvent> + Send>>;
    let states: Events = if rate > 0.0 {
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        tick.reset();
        Box::pin(IntervalStream::new(tick).map(move |_| state_event(&handle)))
    } else {
        Box::pin(futures_util::stream::pending())
    };
    let stream = first
        .chain(futures_util::stream::select(notices, states))
        .map(Ok::<_, Infallible>)
        .take_until(app.shutdown.clone().cancelled_owned());
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}

fn event_rate(query: Option<&str>, max: f64) -> Result<f64, ApiError> {
    let mut rate = 10.0_f64.min(max);
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
        match key {
            "rate" => {
                rate = value
                    .parse::<f64>()
                    .ok()
                    .filter(|r| r.is_finite() && (0.0..=max).contains(r))
                    .ok_or_else(|| {
                        ApiError::invalid(
                            "rate",
                            format!("must be a number in [0, {max}] Hz (got {value:?})"),
                        )
                    })?;
            }
            other => {
                return Err(ApiError::invalid(other, "unknown query parameter (the only one is `rate`)"));
            }
        }
    }
    Ok(rate)
}

fn state_event(handle: &Handle) -> SseEvent {
    json_event("state", &handle.snapshot().to_state())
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
