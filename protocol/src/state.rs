//! The full snapshot of the running simulation (`GET /api/v1/state`, the `state` events of
//! `GET /api/v1/events`), and the real-time loop's measurements of itself.
//!
//! Frame: x along the flight direction, z up, m; angles in rad, clockwise-positive (eq 1), so a
//! MAV attitude θ_i > 0 tilts its thrust towards +x. Every number is finite.

use serde::{Deserialize, Serialize};

use crate::disturbance::{FaultRecord, WindState};
use crate::events::{ExitStatus, Phase};
use crate::mission::{AllocationKind, ControllerKind, Mission};

/// A point or a velocity in the vertical plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Vec2 {
    /// Along the flight direction.
    pub x: f64,
    /// Up.
    pub z: f64,
}

/// Whether the loop is stepping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum RunMode {
    /// Stepping.
    Running,
    /// Held at a step boundary; `step` advances it.
    Paused,
    /// The run has ended (see `exit_status`); a mission or a reset starts another.
    Ended,
    /// Lockstep only: the external controller stopped answering; the simulation holds at the step
    /// boundary until it answers the pending request again.
    Failsafe,
}

/// How sim time is paced against wall time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ClockKind {
    /// One sim second per wall second.
    RealTime,
    /// `time_scale` sim seconds per wall second.
    Scaled,
    /// As fast as the machine steps.
    FreeRunning,
}

/// The pacing of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Clock {
    /// Pacing kind.
    pub kind: ClockKind,
    /// Sim seconds per wall second asked for (1 in real time; 0 when free-running: no target).
    pub time_scale: f64,
}

/// Tick lateness: how long after its deadline a step started, µs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Lateness {
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
}

/// The loop's measurements of itself since the server started (lateness and overruns: paced modes
/// only).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LoopStats {
    /// Physics steps taken, all runs.
    pub steps: u64,
    /// Wall time spent running (not paused, not ended), s.
    pub wall_time: f64,
    /// Sim time advanced while running, s (all runs).
    pub sim_time: f64,
    /// Sim seconds per wall second over the last second of running.
    pub real_time_factor: f64,
    /// Sim seconds per wall second over all running time.
    pub real_time_factor_total: f64,
    /// Tick lateness.
    pub lateness: Lateness,
    /// Ticks that started more than one period late.
    pub overruns: u64,
    /// Times the clock was re-anchored after falling more than 100 periods behind.
    pub resyncs: u64,
    /// Commands applied.
    pub commands: u64,
    /// Commands refused because the queue was full.
    pub commands_dropped: u64,
    /// Lockstep: times the external controller went silent (failsafe entered).
    pub failsafes: u64,
    /// Lockstep: commands refused: answering no pending request (late, duplicated, unexpected) or
    /// carrying a non-finite u.
    pub stale_controls: u64,
    /// Lockstep: commands refused because they came from another controller than the one the run
    /// is bound to.
    pub foreign_controls: u64,
}

/// The chain's generalized coordinates [x, z, Θ1, Θ2, Θ3] or anything shaped like them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChainVector {
    /// x (chain centre), m or its derivative.
    pub x: f64,
    /// z (chain centre), m or its derivative.
    pub z: f64,
    /// Θ1, Θ2, Θ3, rad or their derivatives.
    pub theta: [f64; 3],
}

/// The chain's reduced state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChainState {
    /// q = [x, z, Θ1, Θ2, Θ3], m and rad.
    pub position: ChainVector,
    /// q̇, m/s and rad/s.
    pub rate: ChainVector,
}

/// One MAV.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MavState {
    /// 1–4, left to right.
    pub index: usize,
    /// Position, m.
    pub position: Vec2,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// θ_i, rad (clockwise-positive: thrust along [sin θ, cos θ]).
    pub attitude: f64,
    /// θ̇_i, rad/s.
    pub attitude_rate: f64,
    /// θ^d, rad.
    pub attitude_setpoint: f64,
    /// f_i after the limits, N.
    pub thrust: f64,
    /// f_i asked for by the allocation, N.
    pub thrust_demand: f64,
    /// f_i the motor delivers, N (differs from `thrust` under a motor fault).
    pub thrust_applied: f64,
    /// Whether f_i is at a thrust limit.
    pub saturated: bool,
}

/// One pendulum payload (hook) hanging from a link's centre.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PayloadState {
    /// 1–3.
    pub index: usize,
    /// Whether the hook carries its object.
    pub attached: bool,
    /// Mass on the hook, kg.
    pub mass: f64,
    /// β_j, rad.
    pub beta: f64,
    /// β̇_j, rad/s.
    pub beta_rate: f64,
    /// Hook position, m.
    pub position: Vec2,
    /// Where its object is, m, while it is still on the ground.
    pub object: Option<Vec2>,
    /// How fast its object moves, m/s, while it is still on the ground.
    #[serde(default)]
    pub object_velocity: Option<Vec2>,
}

/// The reference at this instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReferenceState {
    /// q^d.
    pub position: ChainVector,
    /// q̇^d.
    pub rate: ChainVector,
    /// q̈^d.
    pub acceleration: ChainVector,
}

/// Everything about the running simulation, as of one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct State {
    /// Sim time, s (zero at the start of each run).
    pub sim_time: f64,
    /// Unix time at which the loop published this step, s.
    pub wall_clock: f64,
    /// Run number (1 at start, +1 on each reset or new run).
    pub run: u64,
    /// Steps taken in this run.
    pub steps: u64,
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// Pacing.
    pub clock: Clock,
    /// Sim seconds per wall second over the last second of running.
    pub real_time_factor: f64,
    /// Phase of the reference.
    pub phase: Phase,
    /// The mission flown.
    pub mission: Mission,
    /// The controller flying it.
    pub controller: ControllerKind,
    /// The allocation in use.
    pub allocation: AllocationKind,
    /// How the run ended, once it has.
    pub exit_status: Option<ExitStatus>,
    /// The chain.
    pub chain: ChainState,
    /// MAVs 1–4.
    pub mavs: [MavState; 4],
    /// Payloads 1–3.
    pub payloads: [PayloadState; 3],
    /// The reference.
    pub reference: ReferenceState,
    /// e = q − q^d.
    pub tracking_error: ChainVector,
    /// u, the generalized control (N over x, z; N·m over Θ).
    pub control: ChainVector,
    /// AISMC adaptive gains η (absent for PD).
    pub adaptive_gains: Option<ChainVector>,
    /// f_max: each MAV's thrust limit, N (the allocation saturates at it).
    pub thrust_limit: f64,
    /// The wind and the air's velocity at the chain.
    pub wind: WindState,
    /// The run's faults: pending, active and the latest cleared ones (at most 16).
    pub faults: Vec<FaultRecord>,
    /// The latest live estimate of the target (hook 2's object), if one came in this run.
    #[serde(default)]
    pub target: Option<crate::mission::TargetEstimate>,
    /// The loop's statistics.
    pub loop_stats: LoopStats,
}
