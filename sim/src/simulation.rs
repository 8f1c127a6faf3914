//! The closed-loop experiment of §V: plant, chain controller, thrust allocation, the four MAV
//! attitude loops, the reference, and the objects waiting to be picked, stepped together.
//!
//! Per physics step of `dt`: at each control tick (every `control_period`) the control source
//! ([`ControlSource`]: a built-in controller, or an external one answering in lockstep) turns the
//! observed chain state and the reference into u, and the allocation into f_i and θ^d, both held
//! until the next tick; every step the attitude loops compute u_di; the plant takes one RK4 step;
//! empty hooks within `capture_radius` of their object acquire it (plastic capture); then phase
//! changes, picks, misses and the exit conditions are checked. A run always ends with a named
//! [`ExitStatus`], never with NaN, at the latest at the end time its [`RunLength`] gives the plan.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub use mluas_protocol::{Event, ExitStatus};

use crate::allocation::{Allocated, allocate};
use crate::attitude::{AttitudeGains, attitude_torque, wrap_angle};
use crate::control::{Aismc, Controller, ControllerKind, Observation, Pd};
use crate::dynamics::{Q5, reduced};
use crate::faults::{Effects, FaultError, Faults};
use crate::geometry::{FIRST_PAYLOAD, ITHETA, IX, IZ, Point};
use crate::mission::{MAX_PLAN_HORIZON, Mission, MissionError, ObjectLocation, object_tracks, plan};
use crate::objects::{MAX_OBJECT_SPEED, ObjectMotion, Track};
use crate::plant::{Actuation, Plant, PlantState};
use crate::scenario::{ConfigError, RunLength, ScenarioConfig};
use crate::tracker::Tracker;
use crate::trajectory::{Phase, Reference, Start, Trajectory};
use crate::wind::{Wind, WindConfig, WindError};
use mluas_protocol::disturbance::{Fault, FaultRecord};
use mluas_protocol::events::MissReason;
use mluas_protocol::mission::{MAX_TARGET_AGE, TargetAccepted, TargetEstimate, TargetOutcome};
use mluas_protocol::state::Vec2;

/// The input of one control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// Sim time of the tick, s.
    pub t: f64,
    /// The control period, s.
    pub period: f64,
    /// What the controller observes.
    pub obs: Observation,
    /// The reference at `t`.
    pub reference: Reference,
}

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

/// A target estimate that cannot be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A field is invalid.
    #[error("{field}: {rule}")]
    Invalid {
        /// The field, as spelled on the wire.
        field: String,
        /// The rule it broke.
        rule: String,
    },
    /// Not now (the run has ended, or hook 2 has nothing left to pick).
    #[error("{0}")]
    Conflict(String),
}

/// At most one re-plan from target estimates per this interval, s: a later estimate waits for it.
pub const REPLAN_INTERVAL: f64 = 1.0;

/// One sample of everything worth logging or publishing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Plant time, s.
    pub t: f64,
    /// Reference phase.
    pub phase: Phase,
    /// Plant state.
    pub state: PlantState,
    /// Reference.
    pub reference: Reference,
    /// e = q − q^d over [x, z, Θ1, Θ2, Θ3].
    pub error: Q5,
    /// Generalized control u.
    pub u: Q5,
    /// Thrust allocation held this step.
    pub allocation: Allocated,
    /// f_i the motors delivered this step, N (the allocation's after any motor fault).
    pub thrust: [f64; 4],
    /// The air's velocity at the chain this step, m/s in (x, z).
    pub air: Point,
    /// How many faults are acting.
    pub faults_active: usize,
    /// Adaptive gains η (AISMC only).
    pub gains: Option<Q5>,
    /// Payload disturbance ρ = M q̈ + C q̇ + G − Q with the reduced model and the true thrust force
    /// (ERRATA §7): what the payloads and friction do to the chain.
    pub rho: Q5,
    /// Mass on each hook, kg.
    pub loads: [f64; 3],
    /// Where each hook's object is now (a picked one: where it was picked), m.
    pub objects: [Point; 3],
    /// Where the latest live estimate puts the target (hook 2's object) now, extrapolated from
    /// its fix at its velocity, m; `None` without an estimate.
    pub target: Option<Point>,
    /// Where the plan meets the target: (x_o, z_o) at the grasp, m (far ahead after an abort).
    pub intercept: Point,
    /// When the plan meets it, s.
    pub grasp_time: f64,
}

/// Where the chain's generalized control u comes from: one role behind one small interface, as
/// RotorPy's `controller.update` or ArduPilot's `SIM_JSON` being just another aircraft. (The
/// exchange is not boxed, though larger than the box: it changes state on every control tick, and
/// boxing would allocate each time.)
#[allow(clippy::large_enum_variant)]
pub enum ControlSource {
    /// A controller in this process, asked at every control tick.
    BuiltIn(Box<dyn Controller>),
    /// A controller elsewhere (lockstep): each control tick is a request that waits for its answer.
    External(Exchange),
}

/// The lockstep exchange with an external controller, one control tick at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exchange {
    /// No request is out; the last one was numbered `last`.
    Idle {
        /// Number of the last request.
        last: u64,
    },
    /// Request `seq` (the input of the next control tick) is out: the next step waits for its answer.
    Awaiting {
        /// Its number.
        seq: u64,
        /// What the controller must answer for (the noise of this tick is sampled once, here).
        input: ControlInput,
    },
    /// Request `seq` was answered with `u`, which the next control tick uses.
    Answered {
        /// Its number.
        seq: u64,
        /// The input it answered for.
        input: ControlInput,
        /// The answer.
        u: Q5,
    },
}

impl Exchange {
    fn last_seq(&self) -> u64 {
        match *self {
            Exchange::Idle { last } => last,
            Exchange::Awaiting { seq, .. } | Exchange::Answered { seq, .. } => seq,
        }
    }
}

/// An answer that does not answer the request out now (an older one, another run's, or none out).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("stale control: no request {seq} is waiting for an answer")]
pub struct StaleControl {
    /// The number the answer gave.
    pub seq: u64,
}

/// What re-planning to a target estimate did.
enum Retarget {
    Replanned,
    /// The current plan kept, and why.
    Kept(String),
    /// No swoop, and why.
    Aborted(String),
}

/// What a call to [`Simulation::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepOutcome {
    /// One physics step was taken; the run goes on.
    Stepped,
    /// The run has ended (this step ended it, or it had ended before): see [`Simulation::exit`].
    Ended,
    /// Nothing was stepped: this control tick waits for the external controller's answer
    /// ([`Simulation::lockstep_request`], [`Simulation::answer`]).
    AwaitingControl,
}

/// A closed-loop run in progress.
pub struct Simulation {
    cfg: ScenarioConfig,
    plant: Plant,
    control: ControlSource,
    trajectory: Trajectory,
    /// How each object moves; `objects` holds where each is now (updated every step if any moves).
    tracks: [Track; 3],
    moving: bool,
    objects: [Point; 3],
    waiting: [bool; 3],
    closest: [f64; 3],
    /// The slowest hook-to-object speed of a contact too fast to capture, per hook, m/s.
    contact_speed: [Option<f64>; 3],
    /// The latest live estimate of the target (hook 2's object), its `t` filled in.
    target: Option<TargetEstimate>,
    /// When the plan was last made from an estimate, s; whether a newer estimate waits for
    /// [`REPLAN_INTERVAL`] to pass.
    target_planned_at: f64,
    target_pending: bool,
    /// Whether the plan has a swoop (not since an intercept was aborted).
    swoop_planned: bool,
    /// The simulated tracker, if the scenario has one.
    tracker: Option<Tracker>,
    /// An event a command caused between steps, reported at the next step.
    queued: Option<Event>,
    reference: Reference,
    u: Q5,
    alloc: Allocated,
    attitude_rate_d: f64,
    phase: Phase,
    saturated_since: [Option<f64>; 4],
    saturated_steps: [u64; 4],
    singular_steps: u64,
    control_every: u64,
    length: RunLength,
    end_time: f64,
    sensors: Sensors,
    exit: Option<ExitStatus>,
    airborne: bool,
    wind: Wind,
    wind_changed: bool,
    air: Point,
    faults: Faults,
    thrust: [f64; 4],
}

/// What the controller observes of the plant: the chain's reduced state with the scenario's
/// Gaussian noise (none by default), from a generator seeded by the scenario.
struct Sensors {
    active: bool,
    /// Position, angle and rate noise.
    noise: [Normal<f64>; 3],
    rng: ChaCha8Rng,
    /// The last position measurement (x, z, ẋ, ż) before a dropout, held through it.
    held: Option<[f64; 4]>,
}

impl Sensors {
    fn new(noise: &crate::scenario::Noise) -> Self {
        let normal = |s: f64| Normal::new(0.0, s).expect("validated standard deviation");
        Self {
            active: noise.is_active(),
            noise: [normal(noise.position_std), normal(noise.angle_std), normal(noise.rate_std)],
            rng: ChaCha8Rng::seed_from_u64(noise.seed),
            held: None,
        }
    }

    /// The input of a control tick of `period` now: the observation (noise sampled once, then
    /// any position bias or dropout of `faults`) and the reference.
    fn input(
        &mut self,
        plant: &Plant,
        trajectory: &Trajectory,
        period: f64,
        faults: &Effects,
    ) -> ControlInput {
        let s = plant.state();
        let mut obs = Observation { q: s.q.fixed_rows::<5>(0).into(), qd: s.qd.fixed_rows::<5>(0).into() };
        if self.active {
            for i in 0..5 {
                obs.q[i] += self.noise[usize::from(i >= 2)].sample(&mut self.rng);
                obs.qd[i] += self.noise[2].sample(&mut self.rng);
            }
        }
        obs.q[IX] += faults.position_bias.x;
        obs.q[IZ] += faults.position_bias.y;
        if faults.position_dropout {
            let held = *self.held.get_or_insert([obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]]);
            [obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]] = held;
        } else {
            self.held = Some([obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]]);
        }
        let t = plant.time();
        ControlInput { t, period, obs, reference: trajectory.at(t) }
    }
}

/// The thrust each motor delivers this step of `dt`: the allocation's `asked`, scaled by its
/// thrust loss, held where it was (`last`) while stuck, through its added lag
/// f ← f + (1 − e^(−dt/τ))(target − f). On the first step `last` is taken to be the target.
fn motors(faults: &Effects, last: &[f64; 4], asked: &[f64; 4], dt: f64, first: bool) -> [f64; 4] {
    core::array::from_fn(|i| {
        let target = asked[i] * faults.thrust_scale[i];
        if first {
            return target;
        }
        if faults.thrust_stuck[i] {
            return last[i];
        }
        let tau = faults.motor_lag[i];
        if tau > 0.0 { last[i] + (1.0 - (-dt / tau).exp()) * (target - last[i]) } else { target }
    })
}

/// Where estimate `e` predicts the target at `t`: at constant velocity from its fix, m.
fn predicted(e: &TargetEstimate, t: f64) -> Point {
    let age = t - e.t.unwrap_or(t);
    Point::new(e.position.x + e.velocity.x * age, e.position.z + e.velocity.z * age)
}

/// Height every MAV must pass before ground contact counts as a failure, m.
pub const TAKEOFF_HEIGHT: f64 = 0.1;

impl Simulation {
    /// A run of `cfg`, from rest on the ground at the origin (as the paper), that completes when
    /// `length` says.
    pub fn new(cfg: ScenarioConfig, length: RunLength) -> Result<Self, ConfigError> {
        let control_every = cfg.validate()?;
        let wind = Wind::new(cfg.wind.clone())?;
        let faults = Faults::new(&cfg.faults)?;
        let trajectory = plan(&cfg.mission, &cfg.plant, &cfg.timing, Start::default())?;
        let control = match cfg.controller {
            ControllerKind::Aismc => ControlSource::BuiltIn(Box::new(Aismc::new(cfg.aismc, cfg.plant))),
            ControllerKind::Pd => ControlSource::BuiltIn(Box::new(Pd::new(cfg.pd, cfg.plant))),
            ControllerKind::External => ControlSource::External(Exchange::Idle { last: 0 }),
        };
        let tracks = object_tracks(&trajectory, &cfg.mission, &cfg.plant);
        let reference = trajectory.at(0.0);
        Ok(Self {
            plant: Plant::new(cfg.plant, PlantState::default(), cfg.dt),
            control,
            objects: tracks.map(|k| k.position(0.0)),
            moving: !tracks.iter().all(Track::at_rest),
            tracks,
            waiting: cfg.mission.object_masses.map(|m| m > 0.0),
            closest: [f64::INFINITY; 3],
            contact_speed: [None; 3],
            target: None,
            target_planned_at: f64::NEG_INFINITY,
            target_pending: false,
            swoop_planned: true,
            tracker: cfg.tracker.is_active().then(|| Tracker::new(cfg.tracker, 0.0)),
            queued: None,
            phase: reference.phase,
            reference,
            trajectory,
            u: Q5::zeros(),
            alloc: Allocated::default(),
            attitude_rate_d: 0.0,
            saturated_since: [None; 4],
            saturated_steps: [0; 4],
            singular_steps: 0,
            control_every,
            length,
            end_time: length.end_time(&trajectory),
            sensors: Sensors::new(&cfg.noise),
            exit: None,
            airborne: false,
            wind,
            wind_changed: false,
            air: Point::zeros(),
            faults,
            thrust: [0.0; 4],
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }
    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    /// The planned reference.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
    /// Where each hook's object is now (a picked one: where it was picked).
    pub fn objects(&self) -> &[Point; 3] {
        &self.objects
    }
    /// Each object's velocity now, m/s (zero once picked: it rides the hook).
    pub fn object_velocities(&self) -> [Point; 3] {
        let t = self.plant.time();
        core::array::from_fn(|j| if self.waiting[j] { self.tracks[j].velocity(t) } else { Point::zeros() })
    }
    /// Where the plan predicts each object at the grasp time (the intercept), m: hook 2's from
    /// the latest live estimate if there is one.
    pub fn planned_objects(&self) -> [Point; 3] {
        let mut at = self.tracks.map(|k| k.position(self.trajectory.grasp_time()));
        if self.target.is_some() {
            at[1] = Point::new(self.trajectory.spec().x_o, self.trajectory.spec().z_o);
        }
        at
    }
    /// The latest live estimate of the target, if any.
    pub fn target(&self) -> Option<&TargetEstimate> {
        self.target.as_ref()
    }

    /// Takes a live estimate of the target (hook 2's object): it drives the plan from now on, the
    /// object's true motion still drives the physics. Outside the swoop the plan is re-made to
    /// meet the estimate at once, or, within [`REPLAN_INTERVAL`] of the last such re-plan, at the
    /// end of that interval from the latest estimate; in the swoop it is kept but not planned from
    /// (the swoop is committed: a re-plan would jump Θ^d). An intercept that cannot be flown
    /// aborts the swoop: the chain holds its altitude and cruises on (`intercept_aborted`).
    pub fn update_target(&mut self, estimate: TargetEstimate) -> Result<TargetAccepted, TargetError> {
        let invalid = |field: &str, rule: String| Err(TargetError::Invalid { field: field.into(), rule });
        if self.exit.is_some() {
            return Err(TargetError::Conflict("the run has ended".into()));
        }
        if !self.waiting[1] {
            return Err(TargetError::Conflict(
                "hook 2 has no object left to pick: there is no target to plan for".into(),
            ));
        }
        let (p, v) = (estimate.position, estimate.velocity);
        for (field, x) in [("position.x", p.x), ("position.z", p.z), ("velocity.x", v.x), ("velocity.z", v.z)]
        {
            if !x.is_finite() {
                return invalid(field, format!("must be a finite number (got {x})"));
            }
        }
        if p.z < 0.0 {
            return invalid("position.z", format!("must be at or above the ground, z ≥ 0 (got {})", p.z));
        }
        if v.x.hypot(v.z) > MAX_OBJECT_SPEED {
            return invalid(
                "velocity",
                format!("must be at most {MAX_OBJECT_SPEED} m/s (got {})", v.x.hypot(v.z)),
            );
        }
        let now = self.plant.time();
        let fix = estimate.t.unwrap_or(now);
        if !(fix.is_finite() && fix <= now + 0.5 * self.cfg.dt && fix >= now - MAX_TARGET_AGE) {
            return invalid(
                "t",
                format!("must be within [now − {MAX_TARGET_AGE}, now] s (now = {now}, got {fix})"),
            );
        }
        self.target = Some(TargetEstimate { t: Some(fix), ..estimate });
        let (outcome, reason) = if self.trajectory.phase(now) == Phase::Swoop {
            self.target_pending = false;
            (TargetOutcome::Committed, None)
        } else if now < self.target_planned_at + REPLAN_INTERVAL {
            self.target_pending = true;
            (TargetOutcome::Pending, None)
        } else {
            match self.plan_to_target(now) {
                Retarget::Replanned => (TargetOutcome::Replanned, None),
                Retarget::Kept(why) => (TargetOutcome::Committed, Some(why)),
                Retarget::Aborted(why) => (TargetOutcome::Aborted, Some(why)),
            }
        };
        let spec = self.trajectory.spec();
        Ok(TargetAccepted {
            received: now,
            outcome,
            replan_at: (outcome == TargetOutcome::Pending)
                .then_some(self.target_planned_at + REPLAN_INTERVAL),
            grasp_time: self.trajectory.grasp_time(),
            intercept: Vec2 { x: spec.x_o, z: spec.z_o },
            reason,
        })
    }

    /// Re-plans to meet the target where its latest estimate predicts it (constant velocity from
    /// its fix), moving only the swoop: the plan keeps the current plan's start, so its climb and
    /// cruise, x^d and z^d outside the swoop, are the same functions of time (no jump), and its
    /// swoop may not begin before `now`. A swoop that would have had to begin already keeps the
    /// current one (committed: the best that can still be flown); an intercept that cannot be
    /// flown at all plans no swoop (altitude held, the cruise on), said once, when the swoop goes.
    fn plan_to_target(&mut self, now: f64) -> Retarget {
        let Some(e) = self.target else { return Retarget::Replanned };
        let start = self.trajectory.start();
        // Where the estimate puts the target when the plan starts (the motion starts there).
        let placed = predicted(&e, start.t);
        let v = Point::new(e.velocity.x, e.velocity.z);
        let mut m = self.cfg.mission;
        m.object = ObjectLocation { x: placed.x, z: placed.y.max(0.0) };
        m.object_motions[1] = ObjectMotion::Velocity { vx: v.x, vz: v.y };
        self.target_planned_at = now;
        self.target_pending = false;
        let why = match plan(&m, &self.cfg.plant, &self.cfg.timing, start) {
            Ok(tr) if tr.swoop_window().0 >= now => {
                let intercept = [tr.spec().x_o, tr.spec().z_o];
                self.queued =
                    Some(Event::InterceptReplanned { t: now, grasp_time: tr.grasp_time(), intercept });
                self.swoop_planned = true;
                self.set_trajectory(tr, now);
                return Retarget::Replanned;
            }
            Ok(tr) => {
                let late = format!(
                    "to meet the target at t = {:.2} s the swoop would have begun at {:.2} s, before now ({now:.2} s)",
                    tr.grasp_time(),
                    tr.swoop_window().0
                );
                if self.swoop_planned {
                    return Retarget::Kept(format!("{late}: the planned swoop is kept"));
                }
                format!("object_motions[1]: no intercept: {late}")
            }
            Err(e) => e.to_string(),
        };
        if std::mem::replace(&mut self.swoop_planned, false) {
            self.queued = Some(Event::InterceptAborted { t: now, reason: why.clone() });
        }
        // No swoop within the plan's horizon: the same climb and cruise, the grasp far ahead.
        let mut held = *self.trajectory.spec();
        let (t_c, x_c) = self.trajectory.cruise_start();
        held.x_o = x_c + held.v_h * (now - t_c + MAX_PLAN_HORIZON);
        self.set_trajectory(Trajectory::new(held, start), now);
        Retarget::Aborted(why)
    }

    fn set_trajectory(&mut self, trajectory: Trajectory, now: f64) {
        self.trajectory = trajectory;
        self.end_time = self.length.end_time(&trajectory).max(now + self.cfg.dt);
        self.phase = trajectory.phase(now);
    }

    /// How the run ended, once it has.
    pub fn exit(&self) -> Option<&ExitStatus> {
        self.exit.as_ref()
    }
    /// Steps each MAV spent at a thrust limit.
    pub fn saturated_steps(&self) -> [u64; 4] {
        self.saturated_steps
    }
    /// Control ticks whose allocation was singular.
    pub fn singular_steps(&self) -> u64 {
        self.singular_steps
    }
    /// Whether each hook's object is still waiting on the ground.
    pub fn waiting(&self) -> [bool; 3] {
        self.waiting
    }
    /// Sim time at which the run completes, s (its [`RunLength`] applied to the current plan).
    pub fn end_time(&self) -> f64 {
        self.end_time
    }
    /// Where u comes from.
    pub fn control_source(&self) -> &ControlSource {
        &self.control
    }

    /// The wind.
    pub fn wind(&self) -> &Wind {
        &self.wind
    }
    /// The air's velocity at the chain in the last step, m/s in (x, z).
    pub fn air(&self) -> Point {
        self.air
    }
    /// The run's faults.
    pub fn faults(&self) -> &[FaultRecord] {
        self.faults.records()
    }
    /// What the active faults do.
    pub fn fault_effects(&self) -> &Effects {
        self.faults.effects()
    }

    /// Sets the wind from the next step on (its event is reported then), and in the config, so that
    /// a new run of this config keeps it. The turbulence restarts from its seed.
    pub fn set_wind(&mut self, wind: WindConfig) -> Result<(), WindError> {
        self.wind = Wind::new(wind.clone())?;
        self.cfg.wind = wind;
        self.wind_changed = true;
        Ok(())
    }

    /// Adds `fault` now (its `at` absent) or later: it begins at the first step at or after its
    /// `at`, with its event. Its number, or the rule it broke.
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

    /// Flies `mission` from now on: the new reference starts from the current reference's x, ẋ,
    /// z, ż (no jump in position or rate), objects still waiting are moved to the new mission's
    /// places, and hooks already carrying keep their load; the end time follows the new plan (at
    /// least one step from now). A lockstep request out for the old reference is withdrawn (its
    /// answer would be stale). Refused during the swoop (the reference's Θ^d is not zero there, so
    /// a re-plan would jump).
    pub fn replan(&mut self, mission: Mission) -> Result<(), ReplanError> {
        if self.exit.is_some() {
            return Err(ReplanError::Ended);
        }
        let t = self.plant.time();
        if self.trajectory.phase(t) == Phase::Swoop {
            return Err(ReplanError::Swooping);
        }
        let r = self.trajectory.at(t);
        let start = Start { t, x: r.q[0], xd: r.qd[0], z: r.q[1], zd: r.qd[1] };
        let trajectory = plan(&mission, &self.cfg.plant, &self.cfg.timing, start)?;
        let loads = self.plant.model().loads;
        self.waiting = core::array::from_fn(|j| loads[j] == 0.0 && mission.object_masses[j] > 0.0);
        let tracks = object_tracks(&trajectory, &mission, &self.cfg.plant);
        for (j, track) in tracks.iter().enumerate() {
            if self.waiting[j] {
                self.tracks[j] = *track;
                self.objects[j] = track.position(t);
            }
        }
        self.moving = !self.tracks.iter().all(Track::at_rest);
        self.closest = [f64::INFINITY; 3];
        self.contact_speed = [None; 3];
        self.target = None;
        self.target_pending = false;
        self.swoop_planned = true;
        if let Some(k) = &mut self.tracker {
            k.restart(t);
        }
        self.trajectory = trajectory;
        self.end_time = self.length.end_time(&trajectory).max(t + self.cfg.dt);
        if let ControlSource::External(x) = &mut self.control {
            *x = Exchange::Idle { last: x.last_seq() };
        }
        self.cfg.mission = mission;
        self.phase = trajectory.phase(t);
        Ok(())
    }

    /// Whether the next step begins with a control tick (and the run has not ended).
    pub fn is_control_tick(&self) -> bool {
        self.exit.is_none() && self.plant.steps().is_multiple_of(self.control_every)
    }

    /// What the controller of the next control tick sees: the observation (its noise sampled
    /// here) and the reference.
    fn control_input(&mut self) -> ControlInput {
        self.sensors.input(&self.plant, &self.trajectory, self.cfg.control_period, self.faults.effects())
    }

    /// Lockstep: the request the next step waits for, as (number, input), when the control source
    /// is external and the next step is a control tick not yet answered. The first call for a tick
    /// numbers it and samples its input; later calls return the same until it is answered.
    pub fn lockstep_request(&mut self) -> Option<(u64, ControlInput)> {
        if !self.is_control_tick() {
            return None;
        }
        let last = match &self.control {
            ControlSource::External(Exchange::Idle { last }) => *last,
            ControlSource::External(Exchange::Awaiting { seq, input }) => return Some((*seq, *input)),
            ControlSource::External(Exchange::Answered { .. }) | ControlSource::BuiltIn(_) => return None,
        };
        let input = self.control_input();
        self.control = ControlSource::External(Exchange::Awaiting { seq: last + 1, input });
        Some((last + 1, input))
    }

    /// Lockstep: answers request `seq` with `u`, which the next step applies. Refused unless
    /// request `seq` is the one waiting and `u` is finite.
    pub fn answer(&mut self, seq: u64, u: Q5) -> Result<(), StaleControl> {
        match &mut self.control {
            ControlSource::External(x @ Exchange::Awaiting { .. })
                if x.last_seq() == seq && u.iter().all(|v| v.is_finite()) =>
            {
                if let Exchange::Awaiting { input, .. } = *x {
                    *x = Exchange::Answered { seq, input, u };
                }
                Ok(())
            }
            _ => Err(StaleControl { seq }),
        }
    }

    /// Lockstep: numbers this run's requests after `last` (a new run continues the previous run's
    /// numbering, so that an answer to the old run can never pass for one to the new). Only before
    /// the first request.
    pub fn number_requests_after(&mut self, last: u64) {
        if let ControlSource::External(x @ Exchange::Idle { last: 0 }) = &mut self.control {
            *x = Exchange::Idle { last };
        }
    }

    /// The number of the last lockstep request (0: none yet).
    pub fn last_request(&self) -> u64 {
        match &self.control {
            ControlSource::External(x) => x.last_seq(),
            ControlSource::BuiltIn(_) => 0,
        }
    }

    /// The u of this control tick, or `None` when an external answer is still missing.
    fn tick_control(&mut self) -> Option<(ControlInput, Q5)> {
        match &mut self.control {
            ControlSource::BuiltIn(c) => {
                let input = self.sensors.input(
                    &self.plant,
                    &self.trajectory,
                    self.cfg.control_period,
                    self.faults.effects(),
                );
                Some((input, c.control(&input.obs, &input.reference, input.period)))
            }
            ControlSource::External(x) => match *x {
                Exchange::Answered { seq, input, u } => {
                    *x = Exchange::Idle { last: seq };
                    Some((input, u))
                }
                Exchange::Idle { .. } | Exchange::Awaiting { .. } => None,
            },
        }
    }

    fn control_tick(&mut self, input: ControlInput, u: Q5) {
        let period = input.period;
        self.reference = input.reference;
        self.u = u;
        let s = self.plant.state();
        let theta = [s.q[ITHETA], s.q[ITHETA + 1], s.q[ITHETA + 2]];
        let previous = self.alloc.attitude;
        self.alloc = allocate(&self.cfg.allocation, &self.u, theta, self.cfg.plant.l_l);
        // θ̇^d by a backward difference over the control period (zero on the first tick).
        self.attitude_rate_d =
            if self.plant.steps() == 0 { 0.0 } else { wrap_angle(self.alloc.attitude - previous) / period };
        if self.alloc.singular {
            self.singular_steps += 1;
        }
    }

    /// Advances one physics step, reporting events to `on_event`. Once the run has ended it keeps
    /// answering [`StepOutcome::Ended`] without stepping; with an external control source, a control
    /// tick whose request is not answered yet is not stepped ([`StepOutcome::AwaitingControl`]).
    pub fn step(&mut self, on_event: &mut dyn FnMut(Event)) -> StepOutcome {
        if self.exit.is_some() {
            return StepOutcome::Ended;
        }
        let t0 = self.plant.time();
        if std::mem::take(&mut self.wind_changed) {
            on_event(Event::WindChanged { t: t0, wind: self.wind.config().clone() });
        }
        if self.waiting[1]
            && let Some(fix) = self.tracker.as_mut().and_then(|k| {
                let target = &self.tracks[1];
                k.poll(t0, |t| (target.position(t), target.velocity(t)))
            })
        {
            // A fix the estimate's rules refuse is the tracker's loss (it is not a command).
            let _ = self.update_target(fix);
        }
        if self.target_pending {
            if self.trajectory.phase(t0) == Phase::Swoop {
                self.target_pending = false; // committed
            } else if t0 >= self.target_planned_at + REPLAN_INTERVAL {
                let _ = self.plan_to_target(t0); // an abort is its own event
            }
        }
        if let Some(e) = self.queued.take() {
            on_event(e);
        }
        if self.faults.update(t0, self.cfg.dt, on_event) {
            for (j, release) in self.faults.take_releases().into_iter().enumerate() {
                if release {
                    self.plant.release(j);
                }
            }
        }
        if self.plant.steps().is_multiple_of(self.control_every) {
            let Some((input, u)) = self.tick_control() else { return StepOutcome::AwaitingControl };
            if !u.iter().all(|v| v.is_finite()) {
                // Kept out of the record: the last finite u stays the logged one.
                let reason = "the controller's u is not finite".to_string();
                return self.finish(ExitStatus::Diverged { t: self.plant.time(), reason }, on_event);
            }
            self.control_tick(input, u);
        }
        let s = *self.plant.state();
        let effects = self.faults.effects();
        let torque = core::array::from_fn(|i| {
            let k = effects.attitude_gain[i];
            let gains = AttitudeGains { kp: k * self.cfg.attitude.kp, kv: k * self.cfg.attitude.kv };
            attitude_torque(
                &gains,
                s.attitude[i],
                s.attitude_rate[i],
                self.alloc.attitude,
                self.attitude_rate_d,
            )
        });
        self.thrust = motors(effects, &self.thrust, &self.alloc.thrust, self.cfg.dt, self.plant.steps() == 0);
        self.air = self.wind.velocity(t0);
        let actuation = Actuation { thrust: self.thrust, torque, air: self.air };
        if self.wind.is_turbulent() {
            let airspeed = (Point::new(s.qd[IX], s.qd[IZ]) - self.wind.mean()).norm();
            self.wind.step(self.cfg.dt, airspeed);
        }
        if self.plant.step(&actuation).is_err() {
            return self.finish(
                ExitStatus::Diverged { t: self.plant.time(), reason: "plant state not finite".into() },
                on_event,
            );
        }
        let t = self.plant.time();
        if self.moving {
            for j in 0..3 {
                if self.waiting[j] {
                    self.objects[j] = self.tracks[j].position(t);
                }
            }
        }
        let at = self.plant.positions();
        self.capture(t, &at, on_event);
        let phase = self.trajectory.phase(t);
        if phase != self.phase {
            on_event(Event::PhaseChange { t, from: self.phase, to: phase });
            if self.phase == Phase::Swoop {
                for j in 0..3 {
                    if self.waiting[j] {
                        let contact_speed = self.contact_speed[j];
                        let reason = if contact_speed.is_some() {
                            MissReason::TooFast
                        } else {
                            MissReason::OutOfReach
                        };
                        let closest_distance = self.closest[j];
                        on_event(Event::Miss { t, hook: j + 1, closest_distance, reason, contact_speed });
                    }
                }
            }
            self.phase = phase;
        }
        // A capture changes no position (it is plastic: velocities only), so `at` still holds.
        if let Some(status) = self.check_limits(t, &at) {
            return self.finish(status, on_event);
        }
        if t >= self.end_time - 0.5 * self.cfg.dt {
            return self.finish(ExitStatus::Completed { t }, on_event);
        }
        StepOutcome::Stepped
    }

    fn capture(&mut self, t: f64, at: &[Point; 10], on_event: &mut dyn FnMut(Event)) {
        for j in 0..3 {
            if !self.waiting[j] {
                continue;
            }
            let d = (at[FIRST_PAYLOAD + j] - self.objects[j]).norm();
            self.closest[j] = self.closest[j].min(d);
            if d <= self.cfg.capture_radius {
                let velocity = self.tracks[j].velocity(t);
                let relative_speed = (self.plant.hook_velocity(j) - velocity).norm();
                if relative_speed > self.cfg.max_capture_speed {
                    let slowest = self.contact_speed[j].map_or(relative_speed, |s| s.min(relative_speed));
                    self.contact_speed[j] = Some(slowest);
                    continue;
                }
                let mass = self.cfg.mission.object_masses[j] * self.faults.effects().mass_scale[j];
                self.plant.capture(j, mass, velocity);
                self.waiting[j] = false;
                on_event(Event::Pick { t, hook: j + 1, miss_distance: d, relative_speed });
            }
        }
    }

    /// The run's limits at `t`, the bodies at `at` (rotors, link centres, hooks: [`Plant::positions`]).
    fn check_limits(&mut self, t: f64, at: &[Point; 10]) -> Option<ExitStatus> {
        let lim = self.cfg.limits;
        let s = *self.plant.state();
        let e = self.error();
        let names = ["x", "z", "theta1", "theta2", "theta3"];
        for (i, name) in names.iter().enumerate() {
            let bound = if i < 2 { lim.max_position_error } else { lim.max_angle_error };
            if e[i].abs() > bound {
                let reason = format!("|e_{name}| = {:.3} exceeds {bound}", e[i].abs());
                return Some(ExitStatus::Diverged { t, reason });
            }
        }
        for (i, th) in s.attitude.iter().enumerate() {
            if th.abs() > lim.max_attitude {
                let reason =
                    format!("MAV {} attitude |θ| = {:.3} rad exceeds {}", i + 1, th.abs(), lim.max_attitude);
                return Some(ExitStatus::Diverged { t, reason });
            }
        }
        // The chain starts on the ground and the model has no ground contact: the ground is armed
        // once every MAV has climbed above TAKEOFF_HEIGHT, so a chain that folds before taking off is
        // reported as diverged (the cause), not as touching the ground it never left.
        if !self.airborne {
            self.airborne = (0..4).all(|i| at[i].y > TAKEOFF_HEIGHT);
        }
        let ground = if self.airborne { 0.0 } else { f64::NEG_INFINITY };
        if let Some(i) = at[..4].iter().position(|p| p.y < ground) {
            return Some(ExitStatus::HitGround { t, body: format!("mav{}", i + 1) });
        }
        for j in 0..3 {
            if at[4 + j].y < ground {
                return Some(ExitStatus::HitGround { t, body: format!("link{}", j + 1) });
            }
            if self.plant.model().loaded(j) && at[FIRST_PAYLOAD + j].y < ground {
                return Some(ExitStatus::HitGround { t, body: format!("payload{}", j + 1) });
            }
        }
        for i in 0..4 {
            if self.alloc.saturated[i] {
                self.saturated_steps[i] += 1;
                let since = *self.saturated_since[i].get_or_insert(t);
                if t - since > lim.max_saturation_time {
                    return Some(ExitStatus::ThrustSaturated { t, mav: i + 1 });
                }
            } else {
                self.saturated_since[i] = None;
            }
        }
        None
    }

    fn finish(&mut self, status: ExitStatus, on_event: &mut dyn FnMut(Event)) -> StepOutcome {
        on_event(Event::Exit { status: status.clone() });
        self.exit = Some(status);
        StepOutcome::Ended
    }

    /// e = q − q^d over [x, z, Θ1, Θ2, Θ3] against the reference of the last control tick.
    pub fn error(&self) -> Q5 {
        Q5::from_fn(|i, _| self.plant.state().q[i]) - self.reference.q
    }

    /// Everything worth logging about the current step.
    pub fn sample(&self) -> Sample {
        let s = *self.plant.state();
        let q5: Q5 = s.q.fixed_rows::<5>(0).into();
        let qd5: Q5 = s.qd.fixed_rows::<5>(0).into();
        let torque = [0.0; 4];
        let qdd = self
            .plant
            .derivative(&s, &Actuation { thrust: self.thrust, torque, air: self.air })
            .map(|d| d.qd.fixed_rows::<5>(0).into())
            .unwrap_or_else(|_| Q5::zeros());
        let (m, bias) = reduced(&self.cfg.plant, &q5, &qd5);
        let thrust_force: Q5 =
            self.plant.model().thrust_force(&s.q, &self.thrust, &s.attitude).fixed_rows::<5>(0).into();
        Sample {
            t: self.plant.time(),
            phase: self.trajectory.phase(self.plant.time()),
            state: s,
            reference: self.reference,
            error: q5 - self.reference.q,
            u: self.u,
            allocation: self.alloc,
            thrust: self.thrust,
            air: self.air,
            faults_active: self.faults.active(),
            gains: match &self.control {
                ControlSource::BuiltIn(c) => c.adaptive_gains(),
                ControlSource::External(_) => None,
            },
            rho: m * qdd + bias - thrust_force,
            loads: self.plant.model().loads,
            objects: self.objects,
            target: self.target.map(|e| {
                let p = predicted(&e, self.plant.time());
                Point::new(p.x, p.y.max(0.0))
            }),
            intercept: Point::new(self.trajectory.spec().x_o, self.trajectory.spec().z_o),
            grasp_time: self.trajectory.grasp_time(),
        }
    }
}
