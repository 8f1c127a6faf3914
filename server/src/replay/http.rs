//! The dashboard's API served from the playhead, so that the dashboard replays a recording as it
//! showed the run: `GET /api/v1/state`, `/events` (SSE: `state` at the rate asked, the run's
//! events and missions as the playhead passes them, and `seek` when it jumps), `/history` and
//! `/mission` answer as the live server does, from the recording ([`mluas_record::moment`]);
//! pause, resume, reset (back to the start) and time-scale (the speed) move the playhead, with
//! `GET /api/v1/replay` and `POST /api/v1/replay/seek` for the rest. Foxglove's clients share the
//! same playhead: a change here is told to them, and theirs shows here.
//!
//! Anything else that would change the run (a mission, a step, wind, faults) is answered 409: a
//! recording is what happened. Bounds are the live server's `[http]` defaults: body size, event
//! streams and their rate, connections and the header timeout. As on Foxglove's side, whoever can
//! connect (loopback by default) drives the playhead for everyone.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;
use std::time::Duration;

use axum::extract::{RawQuery, Request, State};
use axum::http::{Method, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use futures_util::StreamExt;
use mluas_protocol::api::{ReplayPlayback, ReplayStatus, SeekRequest, TimeScaleRequest};
use mluas_record::Moments;
use mluas_record::playback::{MAX_SPEED, Status};
use tokio_util::sync::CancellationToken;

use super::deck::{Change, Deck};
use crate::config::HttpConfig;
use crate::http::body::{BodyLimit, JsonBody};
use crate::http::{StreamSlot, event_period};
use crate::problem::ApiError;

/// How often an event stream looks at the playhead at least (for the events it passes).
const POLL: Duration = Duration::from_millis(50);

/// What the routes share.
#[derive(Clone)]
pub(super) struct Api {
    pub(super) deck: Arc<Deck>,
    pub(super) file: String,
    pub(super) limits: HttpConfig,
    pub(super) streams: Arc<AtomicUsize>,
    pub(super) shutdown: CancellationToken,
}

impl BodyLimit for Api {
    fn body_limit(&self) -> usize {
        self.limits.body_limit
    }
}

impl Api {
    fn moments(&self) -> &Moments {
        self.deck.moments.as_ref().expect("the dashboard is served for an mluas recording only")
    }

    fn status(&self) -> ReplayStatus {
        let (t, _, playing, seeks) = self.deck.position();
        let (start, end) = self.deck.tape.span();
        ReplayStatus {
            file: self.file.clone(),
            start_s: seconds(start),
            end_s: seconds(end),
            time_s: seconds(t),
            status: match playing.status {
                Status::Playing => ReplayPlayback::Playing,
                Status::Paused => ReplayPlayback::Paused,
                Status::Ended => ReplayPlayback::Ended,
            },
            speed: playing.speed,
            seeks,
        }
    }

    /// Applies `c`, tells Foxglove's clients, answers the new status.
    fn change(&self, c: Change) -> Json<ReplayStatus> {
        let state = self.deck.change(c);
        self.deck.with_server(|s| s.broadcast_playback_state(state));
        Json(self.status())
    }

    /// The state's JSON as of the playhead.
    fn state_json(&self) -> Option<String> {
        let (_, at, playing, _) = self.deck.position();
        let state = self.moments().state(&self.deck.tape, at, playing)?;
        serde_json::to_string(&state).ok()
    }
}

fn seconds(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// The routes served, for telling a wrong method from a wrong path.
const ROUTES: [&str; 10] = [
    "/api/v1/state",
    "/api/v1/events",
    "/api/v1/history",
    "/api/v1/mission",
    "/api/v1/sim/pause",
    "/api/v1/sim/resume",
    "/api/v1/sim/reset",
    "/api/v1/sim/time-scale",
    "/api/v1/replay",
    "/api/v1/replay/seek",
];

/// The dashboard and its API over `api`'s deck.
pub(super) fn router(api: Api) -> Router {
    let [state_, events_, history_, mission_, pause, resume, reset, time_scale_, replay, seek_] = ROUTES;
    Router::new()
        .route(state_, get(state))
        .route(events_, get(events))
        .route(history_, get(history))
        .route(mission_, get(mission))
        .route(pause, post(|State(a): State<Api>| async move { a.change(Change::pause()) }))
        .route(resume, post(|State(a): State<Api>| async move { a.change(Change::play()) }))
        .route(reset, post(|State(a): State<Api>| async move { a.change(a.deck.to_start()) }))
        .route(time_scale_, put(time_scale))
        .route(replay, get(|State(a): State<Api>| async move { Json(a.status()) }))
        .route(seek_, post(seek))
        .merge(crate::dashboard::router())
        .fallback(read_only)
        .method_not_allowed_fallback(read_only)
        .layer(axum::extract::DefaultBodyLimit::max(api.limits.body_limit))
        .with_state(api)
}

async fn state(State(api): State<Api>) -> Response {
    match api.state_json() {
        Some(json) => ([(header::CONTENT_TYPE, "application/json")], json).into_response(),
        None => ApiError::not_found("/api/v1/state (no sample before the playhead)").into_response(),
    }
}

async fn mission(State(api): State<Api>) -> Response {
    let (_, at, _, _) = api.deck.position();
    match api.moments().mission(at) {
        Some(m) => Json(m).into_response(),
        None => ApiError::not_found("/api/v1/mission (the recording has none)").into_response(),
    }
}

/// As the live server's: the run's states over the last 30 s before the playhead, one every
/// 0.2 s and the latest, and its events so far (at most 512, the oldest dropped and counted); and
/// `replay`, the playhead (as `GET /api/v1/replay`), by which the dashboard knows it replays.
async fn history(State(api): State<Api>) -> Response {
    use crate::history::{MAX_EVENTS, MAX_STATES, SPACING, WINDOW};
    let (m, tape) = (api.moments(), &api.deck.tape);
    let (_, at, playing, _) = api.deck.position();
    let states: Vec<String> = m
        .recent(tape, at, playing, WINDOW, SPACING, MAX_STATES)
        .iter()
        .filter_map(|s| serde_json::to_string(s).ok())
        .collect();
    let run = m.run(tape, at).unwrap_or(0);
    let told: Vec<(&str, String)> =
        m.told(0, at).iter().filter(|t| t.run == run).map(|t| (t.said.name(), t.said.json())).collect();
    let dropped = told.len().saturating_sub(MAX_EVENTS);
    let events = told[dropped..].iter().map(|(name, data)| (*name, data.as_str()));
    let status = serde_json::to_string(&api.status()).unwrap_or_default();
    let body =
        crate::history::body(run, states.iter().map(String::as_str), events, dropped as u64, Some(&status));
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// The speed: `{"time_scale": x}`, x in (0, 1000].
async fn time_scale(
    State(api): State<Api>,
    JsonBody(req): JsonBody<TimeScaleRequest, false>,
) -> Result<Json<ReplayStatus>, ApiError> {
    let rule = format!("a replay plays at a speed in (0, {MAX_SPEED}] × real time");
    if req.free_running == Some(true) {
        return Err(ApiError::invalid("free_running", rule));
    }
    let speed = req.time_scale.ok_or_else(|| ApiError::invalid("time_scale", rule.clone()))?;
    if !(speed.is_finite() && speed > 0.0 && speed <= MAX_SPEED) {
        return Err(ApiError::invalid("time_scale", format!("{rule} (got {speed})")));
    }
    Ok(api.change(Change { speed: Some(speed), ..Change::default() }))
}

/// `{"time_s": t}`: the playhead to log time t, s (clamped to the recording).
async fn seek(
    State(api): State<Api>,
    JsonBody(req): JsonBody<SeekRequest, false>,
) -> Result<Json<ReplayStatus>, ApiError> {
    if !req.time_s.is_finite() {
        return Err(ApiError::invalid("time_s", "must be a finite number of seconds"));
    }
    // Clamped to [0, u64::MAX ns] here, to the recording by the playhead.
    let ns = (req.time_s.max(0.0) * 1e9).min(u64::MAX as f64) as u64;
    Ok(api.change(Change { seek: Some(ns), ..Change::default() }))
}

/// What the live server would do but a recording cannot: 409, naming what was asked; a read of
/// what is not here: 404 (405 where the path takes other methods).
async fn read_only(State(api): State<Api>, req: Request) -> ApiError {
    let (method, uri) = (req.method().clone(), req.uri().clone());
    let known = ROUTES.contains(&uri.path());
    crate::http::body::drain(req).await;
    if method == Method::GET || method == Method::HEAD {
        return if known { ApiError::method_not_allowed() } else { ApiError::not_found(uri.path()) };
    }
    ApiError::new(
        StatusCode::CONFLICT,
        "replay-read-only",
        "A replay cannot change the run",
        format!(
            "{method} {}: this server replays {}, which is what happened; pause, resume, seek \
             (POST /api/v1/replay/seek), reset or set the speed (PUT /api/v1/sim/time-scale)",
            uri.path(),
            api.file
        ),
    )
}

/// Server-sent events from the playhead, as the live server's stream names them.
async fn events(State(api): State<Api>, RawQuery(query): RawQuery) -> Result<Response, ApiError> {
    let period = event_period(query.as_deref(), api.limits.max_event_rate)?;
    let slot = StreamSlot::take(&api.streams, api.limits.max_event_streams)?;
    let poll = period.map_or(POLL, |p| p.min(POLL));
    // A state every `every` polls.
    let every = period.map(|p| (p.as_secs_f64() / poll.as_secs_f64()).round().max(1.0) as u64);
    let (_, at, _, seeks) = api.deck.position();
    let mut tick = tokio::time::interval(poll);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let cursor = Cursor { told: at, seeks, polls: 0 };
    let stop = api.shutdown.clone();
    let stream =
        futures_util::stream::unfold((api, tick, cursor), move |(api, mut tick, mut c)| async move {
            tick.tick().await;
            let batch = c.advance(&api, every);
            Some((batch, (api, tick, c)))
        })
        .flat_map(futures_util::stream::iter)
        // The slot is freed when the stream is dropped (the client has gone, or shutdown).
        .map(move |e| {
            let _held = &slot;
            Ok::<_, Infallible>(e)
        })
        .take_until(stop.cancelled_owned());
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}

/// Where one event stream is: the next message whose news it has not sent, the seeks it has seen.
struct Cursor {
    told: usize,
    seeks: u64,
    polls: u64,
}

impl Cursor {
    /// What to send at this poll: a `seek` if the playhead jumped (or went back: a replay played
    /// again from the start), else the news it passed; and the state every `every` polls.
    fn advance(&mut self, api: &Api, every: Option<u64>) -> Vec<SseEvent> {
        let (_, at, _, seeks) = api.deck.position();
        let mut out = Vec::new();
        if seeks != self.seeks || at < self.told {
            self.seeks = seeks;
            let status = serde_json::to_string(&api.status()).unwrap_or_default();
            out.push(SseEvent::default().event("seek").data(status));
        } else {
            for t in api.moments().told(self.told, at) {
                out.push(SseEvent::default().event(t.said.name()).data(t.said.json()));
            }
        }
        self.told = at;
        if every.is_some_and(|k| self.polls.is_multiple_of(k))
            && let Some(json) = api.state_json()
        {
            out.push(SseEvent::default().event("state").data(json));
        }
        self.polls += 1;
        out
    }
}
