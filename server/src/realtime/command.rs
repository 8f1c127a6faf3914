//! The commands the services send the loop, their refusals, and one `apply` per command (as
//! mini-redis's `cmd/`). Each command carries a one-shot reply, answered once the loop has applied
//! it and published the state it left, so a read after the answer sees the change.

use std::time::Instant;

use mluas_protocol::MissionRequest;
use mluas_protocol::api::SimStatus;
use mluas_protocol::disturbance::{Fault, FaultRecord, WindConfig};
use mluas_protocol::mission::{ActiveMission, Manoeuvre, MissionStart};
use mluas_protocol::mission::{TargetAccepted, TargetEstimate, TargetOutcome};
use mluas_protocol::state::RunMode;
use mluas_sim::fence::FenceConfig;
use mluas_sim::route::{PathEnd, Setpoint};
use mluas_sim::simulation::{Followed, ReplanError, TargetError};

use super::core::Core;
use super::pacing::Pace;
use super::refusal::{Refusal, RefusalKind, Reply};

/// Most steps one `step` command may ask for.
pub const MAX_STEPS_PER_COMMAND: u64 = 100_000;
/// A `step` command checks for a stop every this many steps (about 1 ms of work).
const STEP_CHUNK: u64 = 1000;

/// A command, applied at the next step boundary.
#[derive(Debug)]
pub enum Command {
    /// Hold at a step boundary.
    Pause(Reply<SimStatus>),
    /// Continue stepping.
    Resume(Reply<SimStatus>),
    /// Take this many steps while paused.
    Step(u64, Reply<SimStatus>),
    /// Restart the active mission from the ground at t = 0 (a new run).
    Reset(Reply<SimStatus>),
    /// Change the pacing.
    SetPace(Pace, Reply<SimStatus>),
    /// Fly a mission: a new run if the run has ended or not begun, else a re-plan in flight.
    Mission(Box<MissionRequest>, Reply<ActiveMission>),
    /// Add a fault to the run (now, or at its `at`).
    InjectFault(Fault, Reply<FaultRecord>),
    /// Clear the faults a filter picks; answers how many were pending or active.
    ClearFaults(FaultFilter, Reply<usize>),
    /// Set the wind (from the next step on, and for later runs).
    SetWind(WindConfig, Reply<WindConfig>),
    /// A live estimate of the target (hook 2's object).
    Target(TargetEstimate, Reply<TargetAccepted>),
    /// Fly a manoeuvre (goto, Land, Return) instead of the swoop; `true`: and resume a paused run
    /// with it, at the same step boundary (a ground station's modes fly at once; apart, a Land on
    /// the ground could end the run before the resume came).
    Manoeuvre(Manoeuvre, bool, Reply<SimStatus>),
    /// Fly a ground station's plan without a pick.
    Path(Box<PathPlan>, Reply<SimStatus>),
    /// Follow an offboard setpoint (`None`: stop following, and hold); answers what is flown
    /// when the setpoint was brought within the chain's limits.
    Offboard(Option<Setpoint>, Reply<Followed>),
    /// Set the geofence (from the next step on, and for later runs).
    Fence(Box<FenceConfig>, Reply<SimStatus>),
}

/// A ground station's plan without a pick: its waypoints (x, z), m, then its end, at its speed
/// (`None`: the cruise speed).
#[derive(Debug, Clone, PartialEq)]
pub struct PathPlan {
    /// The waypoints, (x, z) m.
    pub points: Vec<(f64, f64)>,
    /// After the last.
    pub end: PathEnd,
    /// Horizontal speed, m/s.
    pub speed: Option<f64>,
}

/// Which faults a clear picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultFilter {
    /// Every fault.
    All,
    /// The fault with this number.
    Id(u32),
    /// Motor and attitude faults of one MAV (1–4), or of all (`None`).
    Mav(Option<u8>),
    /// Position sensor faults (bias, dropout).
    Position,
    /// Data-link faults.
    Link,
}

impl FaultFilter {
    /// Whether the filter picks `r`.
    pub fn picks(self, r: &FaultRecord) -> bool {
        use mluas_protocol::FaultKind as K;
        match (self, r.fault.kind) {
            (Self::Id(id), _) => r.id == id,
            (
                Self::Mav(m),
                K::Motor { mav, .. }
                | K::MotorStuck { mav }
                | K::MotorLag { mav, .. }
                | K::Attitude { mav, .. },
            ) => m.is_none_or(|m| m == mav),
            (Self::All, _)
            | (Self::Position, K::PositionBias { .. } | K::PositionDropout {})
            | (Self::Link, K::LinkLoss { .. } | K::LinkLatency { .. } | K::LinkDown {}) => true,
            _ => false,
        }
    }
}

impl Command {
    /// Applies the command to the loop at `now` and answers it.
    pub(super) fn apply(self, core: &mut Core, now: Instant) {
        core.count_command();
        match self {
            Command::Pause(reply) => {
                let r = pause(core, now);
                core.answer(reply, r, now);
            }
            Command::Resume(reply) => {
                let r = resume(core, now);
                core.answer(reply, r, now);
            }
            Command::Step(n, reply) => {
                let r = step(core, n, now);
                core.answer(reply, r, now);
            }
            Command::Reset(reply) => {
                let cfg = core.sim().config().clone();
                let r = core.start_run(cfg, now).map(|()| core.status());
                core.answer(reply, r, now);
            }
            Command::SetPace(pace, reply) => {
                core.set_pace(pace, now);
                let status = core.status();
                core.answer(reply, Ok(status), now);
            }
            Command::Mission(req, reply) => {
                let r = mission(core, &req, now);
                core.answer(reply, r, now);
            }
            Command::InjectFault(fault, reply) => {
                let r = if core.mode() == RunMode::Ended {
                    Err(Refusal::conflict(RefusalKind::Ended, ENDED))
                } else {
                    core.sim_mut().inject(fault).map_err(|e| Refusal::invalid(e.field, e.rule)).map(|id| {
                        *core
                            .sim()
                            .faults()
                            .iter()
                            .find(|r| r.id == id)
                            .expect("the fault just added is listed")
                    })
                };
                core.answer(reply, r, now);
            }
            Command::ClearFaults(filter, reply) => {
                let n = core.sim_mut().clear_faults(|r| filter.picks(r));
                core.answer(reply, Ok(n), now);
            }
            Command::Target(estimate, reply) => {
                let r = core.sim_mut().update_target(estimate).map_err(|e| match e {
                    TargetError::Invalid { field, rule } => Refusal::invalid(field, rule),
                    e @ TargetError::Ended => Refusal::conflict(RefusalKind::Ended, e.to_string()),
                    e @ TargetError::NoTarget => Refusal::conflict(RefusalKind::NothingToDo, e.to_string()),
                });
                if r.as_ref().is_ok_and(|a| {
                    a.outcome != TargetOutcome::Pending && a.outcome != TargetOutcome::Committed
                }) {
                    // The plan moved: recorded now, announced with its event at the next step.
                    core.record_mission(MissionStart::Replanned);
                }
                core.answer(reply, r, now);
            }
            Command::Manoeuvre(m, and_resume, reply) => {
                let r = manoeuvre(core, m).and_then(|status| match core.mode() {
                    RunMode::Paused if and_resume => resume(core, now),
                    _ => Ok(status),
                });
                core.answer(reply, r, now);
            }
            Command::Path(path, reply) => {
                let PathPlan { points, end, speed } = *path;
                let r = core
                    .sim_mut()
                    .fly_path(&points, end, speed)
                    .map_err(replan_refused)
                    .map(|()| core.status());
                core.answer(reply, r, now);
            }
            Command::Offboard(setpoint, reply) => {
                let sim = core.sim_mut();
                let r = match setpoint {
                    Some(sp) => sim.offboard(sp),
                    None => sim.hold().map(|()| Followed::AsSent),
                };
                core.answer(reply, r.map_err(replan_refused), now);
            }
            Command::Fence(fence, reply) => {
                let r = core
                    .sim_mut()
                    .set_fence(*fence)
                    .map_err(|e| match e {
                        mluas_sim::scenario::ConfigError::Field { field, rule } => {
                            Refusal::invalid(field, rule)
                        }
                        other => Refusal::invalid("fence", other.to_string()),
                    })
                    .map(|()| core.status());
                core.answer(reply, r, now);
            }
            Command::SetWind(wind, reply) => {
                let r = core
                    .sim_mut()
                    .set_wind(wind)
                    .map(|()| core.sim().wind().config().clone())
                    .map_err(|e| Refusal::invalid(e.field, e.rule));
                core.answer(reply, r, now);
            }
        }
    }
}

const ENDED: &str = "the run has ended: send a mission or a reset";

fn pause(core: &mut Core, now: Instant) -> Result<SimStatus, Refusal> {
    match core.mode() {
        RunMode::Running | RunMode::Failsafe => {
            core.set_mode(RunMode::Paused, now);
            Ok(core.status())
        }
        RunMode::Paused => Err(Refusal::conflict(RefusalKind::Already, "the simulation is already paused")),
        RunMode::Ended => Err(Refusal::conflict(RefusalKind::Ended, ENDED)),
    }
}

fn resume(core: &mut Core, now: Instant) -> Result<SimStatus, Refusal> {
    match core.mode() {
        RunMode::Paused => {
            core.set_mode(RunMode::Running, now);
            Ok(core.status())
        }
        RunMode::Running => Err(Refusal::conflict(RefusalKind::Already, "the simulation is already running")),
        RunMode::Failsafe => Err(Refusal::conflict(
            RefusalKind::Mode,
            "the simulation is running, held in the lockstep failsafe until the external controller answers",
        )),
        RunMode::Ended => Err(Refusal::conflict(RefusalKind::Ended, ENDED)),
    }
}

fn step(core: &mut Core, n: u64, now: Instant) -> Result<SimStatus, Refusal> {
    if core.mode() != RunMode::Paused {
        return Err(Refusal::conflict(RefusalKind::Mode, "single-stepping needs the simulation paused"));
    }
    if !(1..=MAX_STEPS_PER_COMMAND).contains(&n) {
        return Err(Refusal::invalid("steps", format!("must be in [1, {MAX_STEPS_PER_COMMAND}] (got {n})")));
    }
    // In chunks, between which a stop is seen: a stop during 100 000 steps stops within one chunk.
    for k in 0..n {
        if k % STEP_CHUNK == 0 && core.stopping() {
            break;
        }
        if !core.step_once(now) {
            return Err(Refusal::conflict(
                RefusalKind::ControllerPaces,
                format!(
                    "single-stepping stopped after {k} of {n} steps: the run's controller has not answered its \
                 control tick (in lockstep the controller paces the steps: resume instead)"
                ),
            ));
        }
        if core.mode() == RunMode::Ended {
            break;
        }
    }
    Ok(core.status())
}

fn mission(core: &mut Core, req: &MissionRequest, now: Instant) -> Result<ActiveMission, Refusal> {
    let current = core.sim().config();
    let mut cfg = current.clone();
    cfg.mission = req.apply(&current.mission);
    cfg.controller = req.controller.unwrap_or(current.controller);
    cfg.allocation.kind = req.allocation.unwrap_or(current.allocation.kind);
    if core.mode() == RunMode::Ended || core.sim().plant().steps() == 0 {
        core.start_run(cfg, now)?;
        return Ok(core.mission());
    }
    for (field, changed) in [
        ("controller", cfg.controller != current.controller),
        ("allocation", cfg.allocation.kind != current.allocation.kind),
    ] {
        if changed {
            return Err(Refusal {
                kind: RefusalKind::NewRunOnly,
                field: Some(field.into()),
                rule: format!(
                    "`{field}` can only change on a new run: pause, reset, then send the mission \
                     (or wait for the run to end)"
                ),
            });
        }
    }
    core.sim_mut().replan(cfg.mission).map_err(replan_refused)?;
    core.announce_mission(MissionStart::Replanned);
    Ok(core.mission())
}

fn replan_refused(e: ReplanError) -> Refusal {
    match e {
        ReplanError::Mission(m) => Refusal::invalid(m.field, m.rule),
        e @ ReplanError::Swooping => Refusal::conflict(RefusalKind::Swooping, e.to_string()),
        ReplanError::Ended => Refusal::conflict(RefusalKind::Ended, ENDED),
    }
}

/// Flies `m` from now on (in a paused run, from when it resumes).
fn manoeuvre(core: &mut Core, m: Manoeuvre) -> Result<SimStatus, Refusal> {
    let sim = core.sim_mut();
    match m {
        Manoeuvre::Goto { x, z } => sim.goto(x, z),
        Manoeuvre::Land => sim.land_here(),
        Manoeuvre::Return { altitude } => {
            let altitude = altitude.unwrap_or(sim.config().mission.altitude);
            sim.return_to_start(altitude)
        }
    }
    .map_err(replan_refused)?;
    Ok(core.status())
}

#[cfg(test)]
mod tests {
    use mluas_protocol::disturbance::{FaultKind, FaultPhase, LinkDirection};

    use super::*;

    #[test]
    fn a_filter_picks_its_faults_only() {
        let record = |id, kind| FaultRecord {
            id,
            fault: Fault { at: None, until: None, kind },
            phase: FaultPhase::Active,
        };
        let motor = record(1, FaultKind::Motor { mav: 2, thrust_scale: 0.0 });
        let gps = record(2, FaultKind::PositionDropout {});
        let link = record(3, FaultKind::LinkLoss { direction: LinkDirection::Both, rate: 0.5 });
        let picks = |f: FaultFilter| [&motor, &gps, &link].map(|r| f.picks(r));
        assert_eq!(picks(FaultFilter::All), [true; 3]);
        assert_eq!(picks(FaultFilter::Id(2)), [false, true, false]);
        assert_eq!(picks(FaultFilter::Mav(Some(2))), [true, false, false]);
        assert_eq!(picks(FaultFilter::Mav(Some(3))), [false; 3]);
        assert_eq!(picks(FaultFilter::Mav(None)), [true, false, false]);
        assert_eq!(picks(FaultFilter::Position), [false, true, false]);
        assert_eq!(picks(FaultFilter::Link), [false, false, true]);
    }
}
