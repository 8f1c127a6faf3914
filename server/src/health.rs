//! What the server says of its own health (`GET /api/v1/health`, the Docker health check): the
//! simulation loop's liveness (its thread woke within the loop's heartbeat limit; running, it stepped
//! within its pace) and every supervised service task. `ok` is answered with 200; `degraded` (off
//! pace, or a task down waiting for its restart) and `failed` (the loop's thread has ended, which
//! is fatal) with 503, each with the reasons.

use std::time::{Duration, Instant};

use mluas_protocol::api::{Health, HealthStatus, LoopHealth};
use mluas_protocol::state::RunMode;

use crate::realtime::Handle;
use crate::supervise::Supervisor;

/// Running, a step older than this many periods is off pace...
const PACE_PERIODS: f64 = 50.0;
/// ...or older than this, whichever is longer.
const PACE_FLOOR: Duration = Duration::from_millis(500);

/// The server's health now.
pub fn assess(handle: &Handle, supervisor: &Supervisor, started: Instant) -> Health {
    let snap = handle.snapshot();
    let live = handle.liveness();
    let mut problems = Vec::new();
    let alive = live.alive();
    if live.finished {
        problems.push("the simulation loop has stopped".to_string());
    } else if !alive {
        problems
            .push(format!("the simulation loop has not woken for {:.3} s", live.heartbeat_age.as_secs_f64()));
    }
    // Stepping at the clock's pace (not the controller's): the last step is at most 50 periods old.
    let paced = snap.mode == RunMode::Running && !snap.paced_by_controller;
    let limit = match snap.clock.time_scale {
        s if s > 0.0 => PACE_FLOOR.max(Duration::from_secs_f64((PACE_PERIODS * snap.dt / s).min(3600.0))),
        _ => PACE_FLOOR,
    };
    let on_pace = !paced || live.last_step_age.is_some_and(|a| a <= limit);
    if alive && !on_pace {
        let age = live.last_step_age.map_or("never".into(), |a| format!("{:.3} s ago", a.as_secs_f64()));
        problems.push(format!("the simulation loop is running but off its pace: last step {age}"));
    }
    let tasks = supervisor.health();
    for t in tasks.iter().filter(|t| !t.up) {
        problems.push(format!("service task {} is down, restarting", t.name));
    }
    let status = if !alive {
        HealthStatus::Failed
    } else if problems.is_empty() {
        HealthStatus::Ok
    } else {
        HealthStatus::Degraded
    };
    Health {
        status,
        version: env!("CARGO_PKG_VERSION").into(),
        uptime: started.elapsed().as_secs_f64(),
        sim_time: snap.sim_time(),
        mode: snap.mode,
        simulation: LoopHealth {
            alive,
            heartbeat_age: live.heartbeat_age.as_secs_f64(),
            last_step_age: live.last_step_age.map(|a| a.as_secs_f64()),
            on_pace,
        },
        tasks,
        problems,
    }
}
