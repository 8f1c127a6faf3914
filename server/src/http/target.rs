//! The live target over HTTP: `PUT /api/v1/target` takes an estimate of hook 2's object (position,
//! velocity, time of fix) as a tracker would send it; `GET /api/v1/target` answers the latest.
//! The simulation validates and re-plans (field and rule in a 422 problem).

use axum::Json;
use axum::extract::State;
use mluas_protocol::api::Problem;
use mluas_protocol::mission::{TargetAccepted, TargetEstimate};

use super::App;
use super::body::JsonBody;
use super::openapi::{BodyProblems, CommandProblems};
use crate::problem::{ApiError, PROBLEM_JSON};
use crate::realtime::Command;

/// The latest live estimate of the target, or `null` if none has come in this run.
#[utoipa::path(get, path = "/api/v1/target", tag = "mission",
    responses((status = 200, body = Option<TargetEstimate>)))]
pub async fn get_target(State(app): State<App>) -> Json<Option<TargetEstimate>> {
    Json(app.handle.snapshot().target)
}

/// A live estimate of the target (hook 2's object): where it was at `t` (sim time, now if
/// omitted) and its velocity. Outside the swoop the plan is re-made to meet it (at most once a
/// second: a later estimate waits and the latest is planned from); in the swoop it is kept, not
/// planned from; an intercept that cannot be flown aborts the swoop (`intercept_aborted`).
#[utoipa::path(put, path = "/api/v1/target", tag = "mission", request_body = TargetEstimate,
    security((), ("bearer" = [])),
    responses((status = 200, description = "Taken; what it did to the plan", body = TargetAccepted),
        (status = 409, description = "The run has ended, or hook 2 has nothing left to pick", body = Problem,
            content_type = PROBLEM_JSON),
        BodyProblems, CommandProblems))]
pub async fn put_target(
    State(app): State<App>,
    JsonBody(estimate): JsonBody<TargetEstimate, false>,
) -> Result<Json<TargetAccepted>, ApiError> {
    Ok(Json(app.handle.request(|r| Command::Target(estimate, r)).await?))
}
