//! The wind and the injected faults over HTTP: `GET`/`PUT /api/v1/wind`, `GET`/`POST`/`DELETE
//! /api/v1/faults` and `DELETE /api/v1/faults/{id}`. Mutations are token-guarded like every other;
//! the simulation validates (field and rule in a 422 problem).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use mluas_protocol::api::{FaultsCleared, Problem};
use mluas_protocol::disturbance::{Fault, FaultRecord, WindConfig, WindState};

use super::App;
use super::body::JsonBody;
use super::openapi::{BodyProblems, CommandProblems};
use crate::problem::{ApiError, PROBLEM_JSON};
use crate::realtime::{Command, FaultFilter};

/// The wind now: its setting and the air's velocity at the chain.
#[utoipa::path(get, path = "/api/v1/wind", tag = "disturbances",
    responses((status = 200, body = WindState)))]
pub async fn get_wind(State(app): State<App>) -> Json<WindState> {
    Json(app.handle.snapshot().to_state().wind)
}

/// Sets the wind from the next step on (and for later runs): a mean wind, Dryden turbulence
/// (`none`, `light`, `moderate`, `severe`) and "1 − cosine" gusts. Missing fields are calm.
#[utoipa::path(put, path = "/api/v1/wind", tag = "disturbances", request_body = WindConfig,
    security((), ("bearer" = [])),
    responses((status = 200, description = "The wind set", body = WindConfig),
        (status = 409, description = "Not valid now", body = Problem, content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
pub async fn put_wind(
    State(app): State<App>,
    JsonBody(wind): JsonBody<WindConfig, false>,
) -> Result<Json<WindConfig>, ApiError> {
    Ok(Json(app.handle.request(|r| Command::SetWind(wind, r)).await?))
}

/// The run's faults: pending, active and the latest cleared (at most 16).
#[utoipa::path(get, path = "/api/v1/faults", tag = "disturbances",
    responses((status = 200, body = Vec<FaultRecord>)))]
pub async fn list_faults(State(app): State<App>) -> Json<Vec<FaultRecord>> {
    Json(app.handle.snapshot().faults.clone())
}

/// Injects a fault into the run: at once, or at `at` s of sim time, until `until` or cleared.
/// `kind` is one of `motor`, `motor_stuck`, `motor_lag`, `attitude`, `object_mass`, `release`,
/// `position_bias`, `position_dropout`, `link_loss`, `link_latency`, `link_down`.
#[utoipa::path(post, path = "/api/v1/faults", tag = "disturbances", request_body = Fault,
    security((), ("bearer" = [])),
    responses((status = 201, description = "Added (it begins at its `at`)", body = FaultRecord),
        (status = 409, description = "The run has ended", body = Problem, content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
pub async fn post_fault(
    State(app): State<App>,
    JsonBody(fault): JsonBody<Fault, false>,
) -> Result<Response, ApiError> {
    let record = app.handle.request(|r| Command::InjectFault(fault, r)).await?;
    let location = format!("/api/v1/faults/{}", record.id);
    Ok((StatusCode::CREATED, [(header::LOCATION, location)], Json(record)).into_response())
}

/// Clears every fault: active ones end at the next step (with their event), pending ones never
/// begin.
#[utoipa::path(delete, path = "/api/v1/faults", tag = "disturbances", security((), ("bearer" = [])),
    responses((status = 200, body = FaultsCleared), CommandProblems))]
pub async fn clear_faults(State(app): State<App>) -> Result<Json<FaultsCleared>, ApiError> {
    let cleared = app.handle.request(|r| Command::ClearFaults(FaultFilter::All, r)).await?;
    Ok(Json(FaultsCleared { cleared }))
}

/// Clears fault `id` (404 if the run has no such fault).
#[utoipa::path(delete, path = "/api/v1/faults/{id}", tag = "disturbances", security((), ("bearer" = [])),
    params(("id" = u32, Path, description = "The fault's number")),
    responses((status = 200, body = FaultsCleared),
        (status = 404, description = "No such fault", body = Problem, content_type = PROBLEM_JSON),
        (status = 422, description = "The id is not a number", body = Problem, content_type = PROBLEM_JSON),
        CommandProblems))]
pub async fn clear_fault(
    State(app): State<App>,
    Path(id): Path<String>,
) -> Result<Json<FaultsCleared>, ApiError> {
    let id: u32 =
        id.parse().map_err(|_| ApiError::invalid("id", format!("must be a fault number (got {id:?})")))?;
    if !app.handle.snapshot().faults.iter().any(|r| r.id == id) {
        return Err(ApiError::not_found(&format!("/api/v1/faults/{id}")));
    }
    let cleared = app.handle.request(|r| Command::ClearFaults(FaultFilter::Id(id), r)).await?;
    Ok(Json(FaultsCleared { cleared }))
}
