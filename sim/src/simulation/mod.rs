//! The closed-loop experiment of §V: plant, chain controller, thrust allocation, the four MAV
//! attitude loops, the reference, and the objects waiting to be picked, stepped together.
//!
//! One physics step of `dt`, as [`Simulation::step`] reads (the way RotorPy's loop does):
//! the world's news (wind, target estimates and their re-plans, faults); at each control tick
//! (every `control_period`) the reference (the swoop's [`Trajectory`], or the [`Route`] of a
//! commanded goto, Land or Return) and the observation go to the [`Controller`], whose u
//! the allocation turns into f_i and θ^d, both held until the next tick (a controller that answers
//! "not yet" holds the tick: nothing is stepped); the attitude loops and the motors; one RK4 step
//! of the plant; then the events: captures ([`crate::capture`]), phase changes and misses, the
//! limits ([`crate::limits`]), a landing's set-downs and touchdown, and the end. A run always ends with a named [`ExitStatus`], never
//! with NaN, at the latest at the end time its [`RunLength`] gives the plan.

use std::task::Poll;

pub use mluas_protocol::{Event, ExitStatus};

use crate::allocation::{Allocated, allocate};
use crate::attitude::{AttitudeGains, attitude_torque, wrap_angle};
use crate::capture::{CaptureRule, Captures};
use crate::control::{ControlInput, Controller, MavCommand, built_in};
use crate::dynamics::Q5;
use crate::faults::{FaultError, Faults};
use crate::geometry::{FIRST_PAYLOAD, ITHETA, IX, IZ, Point};
use crate::intercept::{Intercept, Planning};
use crate::limits::{Checked, Watch};
use crate::mission::{Mission, MissionError, plan};
use crate::plant::{Actuation, Plant, PlantState};
use crate::route::Route;
use crate::scenario::{ConfigError, RunLength, ScenarioConfig};
use crate::sensors::Sensors;
use crate::trajectory::{Phase, Reference, Start, Trajectory};
use crate::wind::{Wind, WindConfig, WindError};
use mluas_protocol::disturbance::{Fault, FaultRecord};
use mluas_protocol::mission::{TargetAccepted, TargetEstimate};
use mluas_protocol::state::Vec2;

mod manoeuvre;
mod view;

pub use manoeuvre::Followed;

pub use crate::intercept::{REPLAN_INTERVAL, TargetError};
pub use crate::limits::TAKEOFF_HEIGHT;

/// Height of a hook above the ground at which a landing puts its object down, m.
pub const SET_DOWN_HEIGHT: f64 = 0.05;
pub use view::Sample;

/// Why a mission could not be re-planned in flight.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplanError {
    /// The mission is invalid.
    #[error("{0}")]
    Mission(#[from] MissionError),
    /// The chain is in the swoop.
    #[error("the chain is in the swoop phase; re-planning is possible in the reach and stabilise phases")]
    Swooping,
    /// The run has ended.
    #[error("the run has ended")]
    Ended,
}

/// What a call to [`Simulation::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepOutcome {
    /// One physics step was taken; the run goes on.
    Stepped,
    /// The run has ended (this step ended it, or it had ended before): see [`Simulation::exit`].
    Ended,
    /// Nothing was stepped: the controller has not answered this control tick yet (it answered
    /// [`Poll::Pending`]); the next call asks it again with the same input.
    AwaitingControl,
}

/// What the controller's u does until the next control tick: the allocation it gave.
#[derive(Debug, Clone, Copy)]
struct Held {
    /// The reference of the tick.
    reference: Reference,
    /// Generalized control u.
    u: Q5,
    /// f_i (after the controller's [`Controller::actuate`] and the limits) and θ^d.
    alloc: Allocated,
    /// θ_i^d: each MAV's attitude set-point (θ^d unless the controller changed it), rad.
    attitude_d: [f64; 4],
    /// θ̇_i^d, by a backward difference over the control period, rad/s.
    attitude_rate_d: [f64; 4],
}

/// A closed-loop run in progress.
pub struct Simulation {
    cfg: ScenarioConfig,
    plant: Plant,
    controller: Box<dyn Controller>,
    /// The input of a control tick the controller has not answered yet.
    asked: Option<ControlInput>,
    trajectory: Trajectory,
    /// A commanded manoeuvre flown instead of `trajectory` (until a new mission).
    route: Option<Route>,
    captures: Captures,
    intercept: Intercept,
    held: Held,
    phase: Phase,
    singular_steps: u64,
    control_every: u64,
    length: RunLength,
    end_time: f64,
    sensors: Sensors,
    watch: Watch,
    exit: Option<ExitStatus>,
    wind: Wind,
    wind_changed: bool,
    air: Point,
    faults: Faults,
    thrust: [f64; 4],
    /// A MAV is outside the geofence (its breach reported).
    fence_breached: bool,
    /// A breach's action, waiting for the swoop's end.
    fence_pending: Option<crate::fence::FenceAction>,
}

impl Simulation {
    /// A run of `cfg` with its built-in controller, from rest on the ground at the origin (as the
    /// paper), that completes when `length` says. An `external` controller is handed in
    /// ([`Simulation::with_controller`]).
    pub fn new(cfg: ScenarioConfig, length: RunLength) -> Result<Self, ConfigError> {
        let controller =
            built_in(cfg.controller, cfg.aismc, cfg.pd, cfg.plant).ok_or_else(|| ConfigError::Field {
                field: "controller".into(),
                rule: "`external` is a controller outside the simulation: it flies only under `serve` \
                       (lockstep over Zenoh)"
                    .into(),
            })?;
        Self::with_controller(cfg, length, controller)
    }

    /// A run of `cfg` flown by `controller`, whatever `cfg.controller` names.
    pub fn with_controller(
        cfg: ScenarioConfig,
        length: RunLength,
        controller: Box<dyn Controller>,
    ) -> Result<Self, ConfigError> {
        let control_every = cfg.validate()?;
        let wind = Wind::new(cfg.wind.clone())?;
        let faults = Faults::new(&cfg.faults)?;
        let trajectory = plan(&cfg.mission, &cfg.plant, &cfg.timing, Start::default())?;
        let reference = trajectory.at(0.0);
        Ok(Self {
            plant: Plant::new(cfg.plant, PlantState::default(), cfg.dt),
            controller,
            asked: None,
            captures: Captures::new(&trajectory, &cfg.mission, &cfg.plant),
            intercept: Intercept::new(cfg.tracker),
            phase: reference.phase,
            held: Held {
                reference,
                u: Q5::zeros(),
                alloc: Allocated::default(),
                attitude_d: [0.0; 4],
                attitude_rate_d: [0.0; 4],
            },
            trajectory,
            route: None,
            singular_steps: 0,
            control_every,
            length,
            end_time: length.end_time(&trajectory),
            sensors: Sensors::new(&cfg.noise),
            watch: Watch::default(),
            exit: None,
            wind,
            wind_changed: false,
            air: Point::zeros(),
            faults,
            thrust: [0.0; 4],
            fence_breached: false,
            fence_pending: None,
            cfg,
        })
    }

    /// Advances one physics step, reporting events to `on_event`. Once the run has ended it keeps
    /// answering [`StepOutcome::Ended`] without stepping; a control tick the controller has not
    /// answered yet is not stepped ([`StepOutcome::AwaitingControl`]).
    pub fn step(&mut self, on_event: &mut dyn FnMut(Event)) -> StepOutcome {
        if self.exit.is_some() {
            return StepOutcome::Ended;
        }
        let t0 = self.plant.time();
        self.update_world(t0, on_event);
        if self.is_control_tick() {
            // Reference and observation to the controller (held until it answers); its u to the
            // allocation.
            if self.asked.is_none() {
                let effects = self.faults.effects();
                let period = self.cfg.control_period;
                let reference = self.reference(t0);
                self.asked = Some(self.sensors.input(&self.plant, reference, period, effects));
            }
            let input = self.asked.expect("asked above");
            let Poll::Ready(u) = self.controller.poll(&input) else { return StepOutcome::AwaitingControl };
            self.asked = None;
            if !u.iter().all(|v| v.is_finite()) {
                // Kept out of the record: the last finite u stays the logged one.
                let reason = "the controller's u is not finite".to_string();
                return self.finish(ExitStatus::Diverged { t: t0, reason }, on_event);
            }
            if let Err(reason) = self.allocate(&input, u) {
                return self.finish(ExitStatus::Diverged { t: t0, reason: reason.into() }, on_event);
            }
        }
        let actuation = self.actuation(t0);
        if self.plant.step(&actuation).is_err() {
            let reason = "plant state not finite".into();
            return self.finish(ExitStatus::Diverged { t: self.plant.time(), reason }, on_event);
        }
        let t = self.plant.time();
        let at = self.plant.positions();
        let rule = CaptureRule { radius: self.cfg.capture_radius, max_speed: self.cfg.max_capture_speed };
        let (masses, scale) = (&self.cfg.mission.object_masses, &self.faults.effects().mass_scale);
        self.captures.step(t, &mut self.plant, &at, rule, (masses, scale), on_event);
        let phase = self.phase_at(t);
        if phase != self.phase {
            on_event(Event::PhaseChange { t, from: self.phase, to: phase });
            if self.phase == Phase::Swoop {
                self.captures.misses(t, on_event);
            }
            self.phase = phase;
        }
        // A capture changes no position (it is plastic: velocities only), so `at` still holds.
        let (error, s) = (self.error(), self.plant.state());
        let loaded = core::array::from_fn(|j| self.plant.model().loaded(j));
        let checked = Checked {
            t,
            error: &error,
            attitude: &s.attitude,
            at: &at,
            loaded,
            saturated: &self.held.alloc.saturated,
        };
        if let Some(status) = self.watch.check(&self.cfg.limits, checked) {
            return self.finish(status, on_event);
        }
        self.watch_fence(t, &at, on_event);
        if self.phase_at(t) == Phase::Land && self.land(t, &at, on_event) {
            return self.finish(ExitStatus::Landed { t }, on_event);
        }
        if t >= self.end_time - 0.5 * self.cfg.dt {
            return self.finish(ExitStatus::Completed { t }, on_event);
        }
        StepOutcome::Stepped
    }

    /// Before the step at `t0`: a new wind is said, the tracker's fix and a pending estimate
    /// re-plan the intercept, and the faults begin and end on time.
    #[inline]
    fn update_world(&mut self, t0: f64, on_event: &mut dyn FnMut(Event)) {
        if std::mem::take(&mut self.wind_changed) {
            on_event(Event::WindChanged { t: t0, wind: self.wind.config().clone() });
        }
        if self.route.is_none()
            && self.captures.waiting()[1]
            && let Some(fix) = self.intercept.fix(t0, self.captures.track(1))
        {
            // A fix the estimate's rules refuse is the tracker's loss (it is not a command).
            let _ = self.update_target(fix);
        }
        if self.route.is_none()
            && self.intercept.is_pending()
            && let Some(tr) = self.intercept.due(t0, Planning::of(&self.cfg, &self.trajectory))
        {
            self.set_trajectory(tr, t0);
        }
        if let Some(e) = self.intercept.take_event() {
            on_event(e);
        }
        if self.faults.update(t0, self.cfg.dt, on_event) {
            for (j, release) in self.faults.take_releases().into_iter().enumerate() {
                if release {
                    self.plant.release(j);
                }
            }
        }
    }

    /// The control tick's u (answered for `input`, held `input.period` s), allocated to each
    /// MAV's thrust and attitude, given to the controller's [`Controller::actuate`], and held
    /// until the next; a command that is not finite is refused (why).
    #[inline]
    fn allocate(&mut self, input: &ControlInput, u: Q5) -> Result<(), &'static str> {
        let s = self.plant.state();
        let theta = [s.q[ITHETA], s.q[ITHETA + 1], s.q[ITHETA + 2]];
        let previous = self.held.attitude_d;
        let mut alloc = allocate(&self.cfg.allocation, &u, theta, self.cfg.plant.l_l);
        let mut command = MavCommand { thrust: alloc.thrust, attitude: [alloc.attitude; 4] };
        self.controller.actuate(input, &mut command);
        if !command.thrust.iter().chain(&command.attitude).all(|v| v.is_finite()) {
            return Err("the controller's MAV commands are not finite");
        }
        let limits = &self.cfg.allocation;
        for (i, &f) in command.thrust.iter().enumerate() {
            // A thrust the controller changed is its demand, within the limits.
            if f != alloc.thrust[i] {
                alloc.demand[i] = f;
                alloc.thrust[i] = f.clamp(limits.f_min, limits.f_max);
                alloc.saturated[i] = alloc.thrust[i] != f;
            }
        }
        // θ̇_i^d by a backward difference over the control period (zero on the first tick).
        let first = self.plant.steps() == 0;
        let attitude_rate_d = core::array::from_fn(|i| {
            if first { 0.0 } else { wrap_angle(command.attitude[i] - previous[i]) / input.period }
        });
        if alloc.singular {
            self.singular_steps += 1;
        }
        let attitude_d = command.attitude;
        self.held = Held { reference: input.reference, u, alloc, attitude_d, attitude_rate_d };
        Ok(())
    }

    /// What drives the plant this step: the attitude loops' torques, the motors' thrust (through
    /// their faults), and the air (the turbulence advanced a step).
    #[inline]
    fn actuation(&mut self, t0: f64) -> Actuation {
        let s = *self.plant.state();
        let effects = self.faults.effects();
        let held = &self.held;
        let torque = core::array::from_fn(|i| {
            let k = effects.attitude_gain[i];
            let gains = AttitudeGains { kp: k * self.cfg.attitude.kp, kv: k * self.cfg.attitude.kv };
            attitude_torque(
                &gains,
                s.attitude[i],
                s.attitude_rate[i],
                held.attitude_d[i],
                held.attitude_rate_d[i],
            )
        });
        let first = self.plant.steps() == 0;
        self.thrust = effects.delivered_thrust(&self.thrust, &held.alloc.thrust, self.cfg.dt, first);
        self.air = self.wind.velocity(t0);
        if self.wind.is_turbulent() {
            let airspeed = (Point::new(s.qd[IX], s.qd[IZ]) - self.wind.mean()).norm();
            self.wind.step(self.cfg.dt, airspeed);
        }
        Actuation { thrust: self.thrust, torque, air: self.air }
    }

    fn finish(&mut self, status: ExitStatus, on_event: &mut dyn FnMut(Event)) -> StepOutcome {
        on_event(Event::Exit { status: status.clone() });
        self.exit = Some(status);
        StepOutcome::Ended
    }

    fn set_trajectory(&mut self, trajectory: Trajectory, now: f64) {
        self.trajectory = trajectory;
        self.route = None;
        self.end_time = self.length.end_time(&trajectory).max(now + self.cfg.dt);
        self.phase = trajectory.phase(now);
    }

    /// The reference at `t`: the route's if one is flown, else the swoop's.
    #[inline]
    fn reference(&self, t: f64) -> Reference {
        self.route.as_ref().map_or_else(|| self.trajectory.at(t), |r| r.at(t))
    }

    /// The phase at `t`.
    #[inline]
    fn phase_at(&self, t: f64) -> Phase {
        self.route.as_ref().map_or_else(|| self.trajectory.phase(t), |r| r.phase(t))
    }

    /// Landing, after the step to `t` with the bodies `at`: each loaded hook at
    /// [`SET_DOWN_HEIGHT`] puts its object down; whether the chain has touched down (every MAV
    /// below [`TAKEOFF_HEIGHT`], nothing left on a hook).
    fn land(&mut self, t: f64, at: &[Point; 10], on_event: &mut dyn FnMut(Event)) -> bool {
        for j in 0..3 {
            let hook = at[FIRST_PAYLOAD + j];
            if self.plant.model().loaded(j) && hook.y <= SET_DOWN_HEIGHT {
                self.plant.release(j);
                let ground = Point::new(hook.x, 0.0);
                self.captures.set_down(j, ground);
                on_event(Event::SetDown { t, hook: j + 1, at: [ground.x, ground.y] });
            }
        }
        let unloaded = (0..3).all(|j| !self.plant.model().loaded(j));
        unloaded && at[..4].iter().all(|p| p.y < TAKEOFF_HEIGHT)
    }

    /// Where the reference is at `t`, as a plan's start (no jump in position or rate).
    fn reference_start(&self, t: f64) -> Start {
        let r = self.reference(t);
        Start { t, x: r.q[0], xd: r.qd[0], z: r.q[1], zd: r.qd[1] }
    }

    /// The controller, as the type it was built with (`None` if it is another type): how a host
    /// that handed one in ([`Simulation::with_controller`]) talks to it between ticks.
    pub fn controller_mut<C: Controller>(&mut self) -> Option<&mut C> {
        let any: &mut dyn std::any::Any = self.controller.as_mut();
        any.downcast_mut()
    }

    /// Whether the next step begins with a control tick (and the run has not ended).
    pub fn is_control_tick(&self) -> bool {
        self.exit.is_none() && self.plant.steps().is_multiple_of(self.control_every)
    }

    /// Takes a live estimate of the target (hook 2's object): it drives the plan from now on, the
    /// object's true motion still drives the physics ([`crate::intercept`]: at once outside the
    /// swoop, or at the end of [`REPLAN_INTERVAL`] after the last re-plan; kept but not planned
    /// from in the swoop; an intercept that cannot be flown aborts the swoop).
    pub fn update_target(&mut self, estimate: TargetEstimate) -> Result<TargetAccepted, TargetError> {
        if self.exit.is_some() {
            return Err(TargetError::Ended);
        }
        if !self.captures.waiting()[1] {
            return Err(TargetError::NoTarget);
        }
        let now = self.plant.time();
        let ctx = Planning::of(&self.cfg, &self.trajectory);
        let taken = self.intercept.take(estimate, now, self.cfg.dt, ctx)?;
        if let Some(tr) = taken.plan {
            self.set_trajectory(tr, now);
        }
        let spec = self.trajectory.spec();
        Ok(TargetAccepted {
            received: now,
            outcome: taken.outcome,
            replan_at: self.intercept.replan_at(),
            grasp_time: self.trajectory.grasp_time(),
            intercept: Vec2 { x: spec.x_o, z: spec.z_o },
            reason: taken.reason,
        })
    }

    /// Flies `mission` from now on (a route flown ends): the new reference starts from the current reference's x, ẋ,
    /// z, ż (no jump in position or rate), objects still waiting are moved to the new mission's
    /// places, and hooks already carrying keep their load; the end time follows the new plan (at
    /// least one step from now). A control tick asked for the old reference and not answered is
    /// withdrawn (the controller is asked again with the new one). Refused during the swoop (the
    /// reference's Θ^d is not zero there, so a re-plan would jump).
    pub fn replan(&mut self, mission: Mission) -> Result<(), ReplanError> {
        if self.exit.is_some() {
            return Err(ReplanError::Ended);
        }
        let t = self.plant.time();
        if self.phase_at(t) == Phase::Swoop {
            return Err(ReplanError::Swooping);
        }
        let start = self.reference_start(t);
        let trajectory = plan(&mission, &self.cfg.plant, &self.cfg.timing, start)?;
        self.captures.replan(t, &trajectory, &mission, &self.cfg.plant, self.plant.model().loads);
        self.intercept.restart(t);
        self.asked = None;
        self.cfg.mission = mission;
        self.set_trajectory(trajectory, t);
        Ok(())
    }

    /// Sets the wind from the next step on (its event is reported then), and in the config, so that
    /// a new run of this config keeps it. The turbulence restarts from its seed.
    pub fn set_wind(&mut self, wind: WindConfig) -> Result<(), WindError> {
        self.wind = Wind::new(wind.clone())?;
        self.cfg.wind = wind;
        self.wind_changed = true;
        Ok(())
    }

    /// Adds `fault` now (its `at` absent or past) or later: it begins at the first step at or
    /// after its `at`, with its event. Its number, or the rule it broke.
    pub fn inject(&mut self, fault: Fault) -> Result<u32, FaultError> {
        if self.exit.is_some() {
            return Err(FaultError { field: "run".into(), rule: "the run has ended".into() });
        }
        self.faults.add(fault, self.plant.time())
    }

    /// Clears the pending and active faults `which` picks (active ones end at the next step, with
    /// their event). How many.
    pub fn clear_faults(&mut self, which: impl Fn(&FaultRecord) -> bool) -> usize {
        self.faults.clear(self.plant.time(), which)
    }
}

#[cfg(test)]
mod tests;
