//! The closed-loop experiment of §V: plant, chain controller, thrust allocation, the four MAV
//! attitude loops, the reference, and the objects waiting to be picked, stepped together.
//!
//! Per physics step of `dt`: at each control tick (every `control_period`) the controller turns the
//! observed chain state and the reference into u, and the allocation into f_i and θ^d, both held until
//! the next tick; every step the attitude loops compute u_di; the plant takes one RK4 step; empty
//! hooks within `capture_radius` of their object acquire it (plastic capture); then phase changes,
//! picks, misses and the exit conditions are checked. A run always ends with a named [`ExitStatus`],
//! never with NaN.

use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

pub use mluas_protocol::{Event, ExitStatus};

use super::allocation::{Allocated, AllocationConfig, allocate};
use super::attitude::{AttitudeGains, attitude_torque};
use super::control::{Aismc, AismcConfig, Controller, ControllerKind, Observation, Pd, PdConfig};
use super::dynamics::{Q5, reduced};
use super::geometry::{ITHETA, Point};
use super::mission::{Mission, MissionError, Timing, object_positions, plan};
use super::params::{ParamError, PlantParams};
use super::plant::{Actuation, Plant, PlantState};
use super::trajectory::{Phase, Reference, Start, Trajectory};

/// When a run is declared lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest |e_x|, |e_z| before the run has diverged, m.
    pub max_position_error: f64,
    /// Largest |e_Θj| before the run has diverged, rad.
    pub max_angle_error: f64,
    /// Largest MAV |θ_i| before the run has diverged (the MAV has flipped), rad.
    pub max_attitude: f64,
    /// Longest a MAV may stay at a thrust limit without a break, s.
    pub max_saturation_time: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_position_error: 5.0, max_angle_error: 1.2, max_attitude: 1.4, max_saturation_time: 2.0 }
    }
}

/// Gaussian measurement noise on what the controller observes (zero by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Standard deviation on x and z, m.
    pub position_std: f64,
    /// Standard deviation on Θ_j, rad.
    pub angle_std: f64,
    /// Standard deviation on every rate, m/s or rad/s.
    pub rate_std: f64,
    /// Seed of the noise generator: the same config and seed give the same run, bit for bit.
    pub seed: u64,
}

impl Noise {
    /// Whether any standard deviation is non-zero.
    pub fn is_active(&self) -> bool {
        self.position_std > 0.0 || self.angle_std > 0.0 || self.rate_std > 0.0
    }
}

/// Everything a closed-loop run needs. Its TOML form is the `[scenario]` part of the config file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Physics step, s (default 1 ms).
    pub dt: f64,
    /// Control period, s: a whole multiple of `dt` (default 1 ms).
    pub control_period: f64,
    /// Which built-in controller flies.
    pub controller: ControllerKind,
    /// Radius within which an empty hook acquires its object, m.
    pub capture_radius: f64,
    /// Plant parameters (Table I).
    pub plant: PlantParams,
    /// AISMC gains and options.
    pub aismc: AismcConfig,
    /// PD gains.
    pub pd: PdConfig,
    /// Thrust allocation and limits.
    pub allocation: AllocationConfig,
    /// MAV attitude loop.
    pub attitude: AttitudeGains,
    /// The mission flown from t = 0.
    pub mission: Mission,
    /// Reference timing constants.
    pub timing: Timing,
    /// Failure limits.
    pub limits: Limits,
    /// Measurement noise.
    pub noise: Noise,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            control_period: 1e-3,
            controller: ControllerKind::Aismc,
            capture_radius: 0.15,
            plant: PlantParams::default(),
            aismc: AismcConfig::default(),
            pd: PdConfig::default(),
            allocation: AllocationConfig::default(),
            attitude: AttitudeGains::default(),
            mission: Mission::default(),
            timing: Timing::default(),
            limits: Limits::default(),
            noise: Noise::default(),
        }
    }
}

/// A configuration that cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A plant parameter is out of range.
    #[error("plant.{0}")]
    Plant(#[from] ParamError),
    /// The mission is invalid.
    #[error("mission.{0}")]
    Mission(#[from] MissionError),
    /// Another field is out of range.
    #[error("{field}: {rule}")]
    Field {
        /// The field.
        field: String,
        /// The rule it broke.
        rule: String,
    },
}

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
    /// Adaptive gains η (AISMC only).
    pub gains: Option<Q5>,
    /// Payload disturbance ρ = M q̈ + C q̇ + G − Q with the reduced model and the true thrust force
    /// (ERRATA §7): what the payloads and friction do to the chain.
    pub rho: Q5,
    /// Mass on each hook, kg.
    pub loads: [f64; 3],
}

/// A closed-loop run in progress.
pub struct Simulation {
    cfg: ScenarioConfig,
    plant: Plant,
    /// The built-in controller; `None` for an external one, whose u arrives by
    /// [`Simulation::set_external_control`].
    controller: Option<Box<dyn Controller>>,
    external_u: Q5,
    pending: Option<ControlInput>,
    trajectory: Trajectory,
    objects: [Point; 3],
    waiting: [bool; 3],
    closest: [f64; 3],
    reference: Reference,
    u: Q5,
    alloc: Allocated,
    attitude_rate_d: f64,
    phase: Phase,
    saturated_since: [Option<f64>; 4],
    saturated_steps: [u64; 4],
    singular_steps: u64,
    control_every: u64,
    duration: f64,
    noise: [Normal<f64>; 3],
    rng: ChaCha8Rng,
    exit: Option<ExitStatus>,
    airborne: bool,
}

/// Height every MAV must pass before ground contact counts as a failure, m.
pub const TAKEOFF_HEIGHT: f64 = 0.1;

fn field_err(field: &str, rule: &str, v: f64) -> ConfigError {
    ConfigError::Field { field: field.into(), rule: format!("{rule} (got {v})") }
}

impl ScenarioConfig {
    /// Checks the fields a run depends on.
    pub fn validate(&self) -> Result<u64, ConfigError> {
        self.plant.validate()?;
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.01) {
            return Err(field_err("dt", "must be in (0, 0.01] s", self.dt));
        }
        let ratio = self.control_period / self.dt;
        if !(ratio.is_finite() && ratio >= 1.0 - 1e-9 && (ratio - ratio.round()).abs() < 1e-6) {
            return Err(field_err("control_period", "must be a whole multiple of dt", self.control_period));
        }
        if !(self.capture_radius.is_finite() && self.capture_radius > 0.0) {
            return Err(field_err("capture_radius", "must be positive", self.capture_radius));
        }
        let a = &self.allocation;
        if !(a.f_min.is_finite() && a.f_max.is_finite() && a.f_min >= 0.0 && a.f_max > a.f_min) {
            return Err(field_err("allocation.f_max", "need 0 ≤ f_min < f_max, both finite", a.f_max));
        }
        if !(a.min_cos > 0.0 && a.min_cos < 1.0) {
            return Err(field_err("allocation.min_cos", "must be in (0, 1)", a.min_cos));
        }
        let ac = &self.aismc;
        for i in 0..5 {
            for (name, v, positive) in [
                ("aismc.lambda", ac.lambda[i], true),
                ("aismc.eta0", ac.eta0[i], false),
                ("aismc.alpha", ac.alpha[i], true),
                ("aismc.boundary_layer", ac.boundary_layer[i], true),
                ("pd.kp", self.pd.kp[i], false),
                ("pd.kv", self.pd.kv[i], false),
            ] {
                if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
                    let rule = if positive { "must be positive" } else { "must not be negative" };
                    return Err(field_err(&format!("{name}[{i}]"), rule, v));
                }
            }
        }
        let n = self.noise;
        for (name, v) in [
            ("noise.position_std", n.position_std),
            ("noise.angle_std", n.angle_std),
            ("noise.rate_std", n.rate_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(field_err(name, "must be a finite, non-negative number", v));
            }
        }
        Ok(ratio.round() as u64)
    }
}

impl Simulation {
    /// A run of `duration` seconds of `cfg`, from rest on the ground at the origin (as the paper).
    pub fn new(cfg: ScenarioConfig, duration: f64) -> Result<Self, ConfigError> {
        let control_every = cfg.validate()?;
        if !(duration.is_finite() && duration > 0.0) {
            return Err(field_err("duration", "must be positive", duration));
        }
        let trajectory = plan(&cfg.mission, &cfg.plant, &cfg.timing, Start::default())?;
        let controller: Option<Box<dyn Controller>> = match cfg.controller {
            ControllerKind::Aismc => Some(Box::new(Aismc::new(cfg.aismc, cfg.plant))),
            ControllerKind::Pd => Some(Box::new(Pd::new(cfg.pd, cfg.plant))),
            ControllerKind::External => None,
        };
        let normal = |s: f64| Normal::new(0.0, s).expect("validated standard deviation");
        let objects = object_positions(&trajectory, &cfg.plant);
        let reference = trajectory.at(0.0);
        Ok(Self {
            plant: Plant::new(cfg.plant, PlantState::default(), cfg.dt),
            controller,
            external_u: Q5::zeros(),
            pending: None,
            objects,
            waiting: cfg.mission.object_masses.map(|m| m > 0.0),
            closest: [f64::INFINITY; 3],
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
            duration,
            noise: [normal(cfg.noise.position_std), normal(cfg.noise.angle_std), normal(cfg.noise.rate_std)],
            rng: ChaCha8Rng::seed_from_u64(cfg.noise.seed),
            exit: None,
            airborne: false,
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
    /// Where each hook's object is (it stays there until picked).
    pub fn objects(&self) -> &[Point; 3] {
        &self.objects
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
    /// Sim time at which the run completes, s.
    pub fn end_time(&self) -> f64 {
        self.duration
    }

    /// Flies `mission` from now on: the new reference starts from the current reference's x, ẋ,
    /// z, ż (no jump in position or rate), objects still waiting are moved to the new mission's
    /// places, and hooks already carrying keep their load. The end time is unchanged (see
    /// [`Simulation::set_end_time`]). Refused during the swoop (the reference's Θ^d is not zero
    /// there, so a re-plan would jump).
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
        self.objects = object_positions(&trajectory, &self.cfg.plant);
        self.waiting = core::array::from_fn(|j| loads[j] == 0.0 && mission.object_masses[j] > 0.0);
        self.closest = [f64::INFINITY; 3];
        self.trajectory = trajectory;
        self.pending = None;
        self.cfg.mission = mission;
        self.phase = trajectory.phase(t);
        Ok(())
    }

    /// Makes the run complete at `end_time` (at least one step from now), s.
    pub fn set_end_time(&mut self, end_time: f64) {
        self.duration = end_time.max(self.plant.time() + self.cfg.dt);
    }

    fn observe(&mut self) -> Observation {
        let s = self.plant.state();
        let mut obs = Observation { q: s.q.fixed_rows::<5>(0).into(), qd: s.qd.fixed_rows::<5>(0).into() };
        if self.cfg.noise.is_active() {
            for i in 0..5 {
                obs.q[i] += self.noise[if i < 2 { 0 } else { 1 }].sample(&mut self.rng);
                obs.qd[i] += self.noise[2].sample(&mut self.rng);
            }
        }
        obs
    }

    /// Whether the next step begins with a control tick (and the run has not ended).
    pub fn is_control_tick(&self) -> bool {
        self.exit.is_none() && self.plant.steps().is_multiple_of(self.control_every)
    }

    /// What the controller of the next control tick sees: the observation (noise sampled once)
    /// and the reference. The tick then uses exactly these, whichever controller flies.
    pub fn control_input(&mut self) -> ControlInput {
        if let Some(input) = self.pending {
            return input;
        }
        let t = self.plant.time();
        let input = ControlInput {
            t,
            period: self.cfg.control_period,
            obs: self.observe(),
            reference: self.trajectory.at(t),
        };
        self.pending = Some(input);
        input
    }

    /// The u of an external controller, held from the next control tick on.
    pub fn set_external_control(&mut self, u: Q5) {
        self.external_u = u;
    }

    fn control_tick(&mut self) {
        let input = self.control_input();
        self.pending = None;
        let period = input.period;
        self.reference = input.reference;
        self.u = match self.controller.as_mut() {
            Some(c) => c.control(&input.obs, &input.reference, period),
            None => self.external_u,
        };
        let s = self.plant.state();
        let theta = [s.q[ITHETA], s.q[ITHETA + 1], s.q[ITHETA + 2]];
        let previous = self.alloc.attitude;
        self.alloc = allocate(&self.cfg.allocation, &self.u, theta, self.cfg.plant.l_l);
        // θ̇^d by a backward difference over the control period (zero on the first tick).
        self.attitude_rate_d = if self.plant.steps() == 0 {
            0.0
        } else {
            super::attitude::wrap_angle(self.alloc.attitude - previous) / period
        };
        if self.alloc.singular {
            self.singular_steps += 1;
        }
    }

    /// Advances one physics step, reporting events to `on_event`. Returns the exit status once the
    /// run has ended (and keeps returning it without stepping).
    pub fn step(&mut self, on_event: &mut dyn FnMut(Event)) -> Option<&ExitStatus> {
        if self.exit.is_some() {
            return self.exit.as_ref();
        }
        if self.plant.steps().is_multiple_of(self.control_every) {
            self.control_tick();
        }
        let s = *self.plant.state();
        let torque = core::array::from_fn(|i| {
            attitude_torque(
                &self.cfg.attitude,
                s.attitude[i],
                s.attitude_rate[i],
                self.alloc.attitude,
                self.attitude_rate_d,
            )
        });
        let actuation = Actuation { thrust: self.alloc.thrust, torque };
        if self.plant.step(&actuation).is_err() {
            return self.finish(
                ExitStatus::Diverged { t: self.plant.time(), reason: "plant state not finite".into() },
                on_event,
            );
        }
        let t = self.plant.time();
        self.capture(t, on_event);
        let phase = self.trajectory.phase(t);
        if phase != self.phase {
            on_event(Event::PhaseChange { t, from: self.phase, to: phase });
            if self.phase == Phase::Swoop {
                for j in 0..3 {
                    if self.waiting[j] {
                        on_event(Event::Miss { t, hook: j + 1, closest_distance: self.closest[j] });
                    }
                }
            }
            self.phase = phase;
        }
        if let Some(status) = self.check_limits(t) {
            return self.finish(status, on_event);
        }
        if t >= self.duration - 0.5 * self.cfg.dt {
            return self.finish(ExitStatus::Completed { t }, on_event);
        }
        None
    }

    fn capture(&mut self, t: f64, on_event: &mut dyn FnMut(Event)) {
        for j in 0..3 {
            if !self.waiting[j] {
                continue;
            }
            let d = (self.plant.hook_position(j) - self.objects[j]).norm();
            self.closest[j] = self.closest[j].min(d);
            if d <= self.cfg.capture_radius {
                let relative_speed = self.plant.hook_velocity(j).norm();
                self.plant.capture(j, self.cfg.mission.object_masses[j], Vector2::zeros());
                self.waiting[j] = false;
                on_event(Event::Pick { t, hook: j + 1, miss_distance: d, relative_speed });
            }
        }
    }

    fn check_limits(&mut self, t: f64) -> Option<ExitStatus> {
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
            self.airborne = (0..4).all(|i| self.plant.rotor_position(i).y > TAKEOFF_HEIGHT);
        }
        let ground = if self.airborne { 0.0 } else { f64::NEG_INFINITY };
        for i in 0..4 {
            if self.plant.rotor_position(i).y < ground {
                return Some(ExitStatus::HitGround { t, body: format!("mav{}", i + 1) });
            }
        }
        for j in 0..3 {
            if self.plant.link_position(j).y < ground {
                return Some(ExitStatus::HitGround { t, body: format!("link{}", j + 1) });
            }
            if self.plant.model().loaded(j) && self.plant.hook_position(j).y < ground {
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

    fn finish(&mut self, status: ExitStatus, on_event: &mut dyn FnMut(Event)) -> Option<&ExitStatus> {
        on_event(Event::Exit { status: status.clone() });
        self.exit = Some(status);
        self.exit.as_ref()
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
            .derivative(&s, &Actuation { thrust: self.alloc.thrust, torque })
            .map(|d| d.qd.fixed_rows::<5>(0).into())
            .unwrap_or_else(|_| Q5::zeros());
        let (m, bias) = reduced(&self.cfg.plant, &q5, &qd5);
        let thrust_force: Q5 =
            self.plant.model().thrust_force(&s.q, &self.alloc.thrust, &s.attitude).fixed_rows::<5>(0).into();
        Sample {
            t: self.plant.time(),
            phase: self.trajectory.phase(self.plant.time()),
            state: s,
            reference: self.reference,
            error: q5 - self.reference.q,
            u: self.u,
            allocation: self.alloc,
            gains: self.controller.as_ref().and_then(|c| c.adaptive_gains()),
            rho: m * qdd + bias - thrust_force,
            loads: self.plant.model().loads,
        }
    }
}
