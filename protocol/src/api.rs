//! The small bodies of the HTTP API (`/api/v1`): health, simulation controls, and the RFC 9457
//! problem body every error carries.

use serde::{Deserialize, Serialize};

use crate::state::{Clock, RunMode};

/// `GET /api/v1/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Health {
    /// `ok`; `degraded` (answered with 503: the loop is off its pace or a service task is down) or
    /// `failed` (503: the simulation loop has stopped).
    pub status: HealthStatus,
    /// Server version.
    pub version: String,
    /// Seconds since the server started.
    pub uptime: f64,
    /// Sim time, s.
    pub sim_time: f64,
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// The simulation loop's liveness.
    pub simulation: LoopHealth,
    /// Every supervised service task.
    pub tasks: Vec<TaskHealth>,
    /// What is wrong, one sentence each (empty when `ok`).
    pub problems: Vec<String>,
}

/// The server's overall health.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum HealthStatus {
    /// Everything runs.
    Ok,
    /// The server answers, but the loop is off its pace or a service task is down.
    Degraded,
    /// The simulation loop has stopped: nothing will move again.
    Failed,
}

/// The simulation loop's liveness: its thread wakes at least every 20 ms and steps at its pace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LoopHealth {
    /// The loop's thread is running and woke within the last second.
    pub alive: bool,
    /// Seconds since the loop's thread last woke.
    pub heartbeat_age: f64,
    /// Seconds since the last step (`null` before the first).
    pub last_step_age: Option<f64>,
    /// Running built-in control and stepping at its pace (the last step within 50 periods or
    /// 0.5 s, whichever is longer); true when not meant to step (paused, ended, or held by an
    /// external controller).
    pub on_pace: bool,
}

/// One supervised service task.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TaskHealth {
    /// Which task (`mavlink.receive`, `zenoh.telemetry`, ...).
    pub name: String,
    /// Running now (false while it waits to be restarted).
    pub up: bool,
    /// Restarts after a panic or an early end.
    pub restarts: u64,
    /// Panics.
    pub panics: u64,
    /// The last failure, if any.
    pub last_failure: Option<String>,
}

/// `PUT /api/v1/sim/time-scale`: exactly one of the two fields (its schema says so with a `oneOf`:
/// `{"time_scale": x}` or `{"free_running": true}`, the other field absent, `null` or, for
/// `free_running`, `false`; see [`TimeScaleRequest::exact_schema`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TimeScaleRequest {
    /// Sim seconds per wall second, in [0.01, 1000] (1 = real time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_scale: Option<f64>,
    /// `true`: step as fast as possible.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_running: Option<bool>,
}

impl TimeScaleRequest {
    /// The body's exact JSON Schema, which the derived one cannot say: a `oneOf` of the two forms.
    pub fn exact_schema() -> serde_json::Value {
        serde_json::json!({
            "description": "Exactly one of `time_scale` (sim seconds per wall second, 1 = real time) and `free_running: true`.",
            "oneOf": [
                {
                    "type": "object",
                    "required": ["time_scale"],
                    "properties": {
                        "time_scale": {"type": "number", "minimum": 0.01, "maximum": 1000.0},
                        "free_running": {"enum": [false, null]}
                    },
                    "additionalProperties": false
                },
                {
                    "type": "object",
                    "required": ["free_running"],
                    "properties": {"free_running": {"const": true}, "time_scale": {"type": "null"}},
                    "additionalProperties": false
                }
            ]
        })
    }
}

/// `POST /api/v1/sim/step` (optional body; empty or `null` is one step): how many physics steps to
/// take while paused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// Steps, in [1, 100000] (default 1).
    #[serde(default = "one", deserialize_with = "crate::whole")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 100_000))]
    pub steps: u64,
}

fn one() -> u64 {
    1
}

impl Default for StepRequest {
    fn default() -> Self {
        Self { steps: 1 }
    }
}

/// The answer to a clearing of faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FaultsCleared {
    /// How many faults were pending or active and are now cleared.
    pub cleared: usize,
}

/// The answer to every simulation control: where the loop stands once the command was applied.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SimStatus {
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// Pacing.
    pub clock: Clock,
    /// Sim time, s.
    pub sim_time: f64,
    /// Steps taken in this run.
    pub steps: u64,
    /// Run number.
    pub run: u64,
}

/// An error (RFC 9457 `application/problem+json`), with the offending field and the rule it broke
/// where there is one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Problem {
    /// A URI naming the kind of problem, e.g. `urn:mluas:problem:invalid-field`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Short summary of the kind.
    pub title: String,
    /// HTTP status code.
    pub status: u16,
    /// What went wrong with this request.
    pub detail: String,
    /// The field at fault, as a path (`object.x`, `object_masses[1]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The rule it broke.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule: Option<String>,
}

/// How a replay plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ReplayPlayback {
    /// Playing at `speed`.
    Playing,
    /// Paused.
    Paused,
    /// Past the last message (a resume plays it again from the start).
    Ended,
}

/// `GET /api/v1/replay` (served by `mluas-server replay`): where the playhead is in the recording.
/// Times are the recording's log times, s (a run's sim time; a served recording's later runs
/// continue after its earlier ones).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReplayStatus {
    /// The recording.
    pub file: String,
    /// Its first log time, s.
    pub start_s: f64,
    /// Its last log time, s.
    pub end_s: f64,
    /// The playhead, s.
    pub time_s: f64,
    /// Playing, paused or ended.
    pub status: ReplayPlayback,
    /// × real time.
    pub speed: f64,
    /// Seeks so far (by any client: the dashboard's or Foxglove's).
    pub seeks: u64,
}

/// `POST /api/v1/replay/seek`: move the playhead to `time_s` (clamped to the recording), keeping
/// it playing or paused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SeekRequest {
    /// Log time, s.
    pub time_s: f64,
}
