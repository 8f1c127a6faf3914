//! The swoop as a learning task, in plain Rust: what a policy observes, how its action becomes
//! the MAVs' commands (a [`Policy`] controller over the built-in one), and the reward. The single
//! environment, the vector one and the multi-agent one are this, seen from Python three ways.
//!
//! One task step is one control tick: the action is held for `control_period` s (the physics
//! steps of `dt` in it), as the AISMC's u is.

use std::task::Poll;

use mluas_protocol::events::Event;
use mluas_sim::control::{ControlInput, Controller, MavCommand, built_in};
use mluas_sim::dynamics::Q5;
use mluas_sim::geometry::FIRST_PAYLOAD;
use mluas_sim::scenario::{ConfigError, RunLength, ScenarioConfig};
use mluas_sim::simulation::{ExitStatus, Simulation, StepOutcome};

/// Length of an observation (see [`OBSERVATION`]).
pub const OBS: usize = 54;

/// The observation's parts, in order: a name and its length (units in the docs).
pub const OBSERVATION: [(&str, usize); 12] = [
    ("q", 8),               // x, z, Θ1..3, β1..3: m, rad
    ("q_dot", 8),           // their rates
    ("error", 5),           // e = q − q^d over x, z, Θ1..3
    ("error_rate", 5),      // ė
    ("reference_accel", 5), // q̈^d
    ("attitude", 4),        // θ_i, rad
    ("thrust", 4),          // f_i / f_max
    ("objects", 6),         // each waiting object from its hook (dx, dz), m; 0 once not waiting
    ("waiting", 3),         // 1 while the hook's object waits
    ("wind", 2),            // the air's velocity at the chain, m/s
    ("loads", 3),           // mass on each hook, kg
    ("progress", 1),        // t / end time
];

/// How an action drives the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Δu (5, in [-1, 1] × scale: N, N, N·m ×3) added to the built-in controller's u.
    Corrections,
    /// Each MAV's thrust and attitude set-point (4 + 4, in [-1, 1]): f_i over f_min..f_max,
    /// θ_i^d over ± the attitude limit. The built-in controller does not fly.
    Direct,
    /// Δf_i and Δθ_i^d (4 + 4, in [-1, 1] × scale: N, rad) added to what the allocation made of
    /// the built-in controller's u.
    MavCorrections,
}

impl Mode {
    /// The mode named `name` (`corrections`, `direct`, `mav_corrections`).
    pub fn parse(name: &str) -> Result<Self, String> {
        match name {
            "corrections" => Ok(Self::Corrections),
            "direct" => Ok(Self::Direct),
            "mav_corrections" => Ok(Self::MavCorrections),
            _ => Err(format!("must be corrections, direct or mav_corrections (got {name:?})")),
        }
    }

    /// The length of its action.
    pub fn action_len(self) -> usize {
        match self {
            Self::Corrections => 5,
            Self::Direct | Self::MavCorrections => 8,
        }
    }

    /// The scale of an action of 1 in each component (unused in `direct`).
    pub fn default_scale(self) -> [f64; 8] {
        match self {
            Self::Corrections => [5.0, 5.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            Self::Direct => [1.0; 8],
            Self::MavCorrections => [2.0, 2.0, 2.0, 2.0, 0.1, 0.1, 0.1, 0.1],
        }
    }
}

/// The reward's weights: each step's reward is the sum of its four terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// tracking = −w · T · Σ e_k² over x, z, Θ1..3 (m², rad²; T the control period, s).
    pub tracking: f64,
    /// picks = w per object picked in the step.
    pub picks: f64,
    /// effort = −w · T · Σ a_k² over the action.
    pub effort: f64,
    /// failure = −w once, on a failure exit (diverged, hit the ground, saturated).
    pub failure: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self { tracking: 100.0, picks: 10.0, effort: 1.0, failure: 100.0 }
    }
}

/// One step's reward, term by term.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reward {
    pub tracking: f64,
    pub picks: f64,
    pub effort: f64,
    pub failure: f64,
}

impl Reward {
    pub fn total(&self) -> f64 {
        self.tracking + self.picks + self.effort + self.failure
    }
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outcome {
    pub reward: Reward,
    /// The run ended otherwise than by running its time (a failure, or a landing).
    pub terminated: bool,
    /// The run completed its time.
    pub truncated: bool,
    /// Objects picked in the step.
    pub picked: u32,
}

/// The controller a policy flies through: the built-in one, and the action on top (or instead).
pub struct Policy {
    mode: Mode,
    inner: Box<dyn Controller>,
    /// The action held this tick, in [-1, 1] (its first `mode.action_len()` values).
    action: [f64; 8],
    scale: [f64; 8],
    thrust_range: (f64, f64),
    max_tilt: f64,
}

impl Controller for Policy {
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
        match self.mode {
            Mode::Direct => Poll::Ready(Q5::zeros()),
            Mode::MavCorrections => self.inner.poll(input),
            Mode::Corrections => {
                self.inner.poll(input).map(|u| u + Q5::from_fn(|i, _| self.action[i] * self.scale[i]))
            }
        }
    }

    fn actuate(&mut self, _: &ControlInput, command: &mut MavCommand) {
        let (a, s) = (&self.action, &self.scale);
        match self.mode {
            Mode::Corrections => {}
            Mode::Direct => {
                let (lo, hi) = self.thrust_range;
                for i in 0..4 {
                    command.thrust[i] = lo + 0.5 * (a[i] + 1.0) * (hi - lo);
                    command.attitude[i] = a[4 + i] * self.max_tilt;
                }
            }
            Mode::MavCorrections => {
                for i in 0..4 {
                    command.thrust[i] += a[i] * s[i];
                    command.attitude[i] += a[4 + i] * s[4 + i];
                }
            }
        }
    }

    fn adaptive_gains(&self) -> Option<Q5> {
        self.inner.adaptive_gains()
    }

    fn sliding_surface(&self) -> Option<Q5> {
        self.inner.sliding_surface()
    }
}

/// The task's settings besides the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub mode: Mode,
    pub scale: [f64; 8],
    pub weights: Weights,
    pub length: RunLength,
}

/// One chain flying the task.
pub struct Task {
    settings: Settings,
    sim: Simulation,
    period: f64,
}

impl Task {
    /// A run of `cfg` from rest.
    pub fn new(cfg: ScenarioConfig, settings: Settings) -> Result<Self, ConfigError> {
        let period = cfg.control_period;
        Ok(Self { sim: start(cfg, &settings)?, settings, period })
    }

    /// Starts again from rest with `cfg`.
    pub fn reset(&mut self, cfg: ScenarioConfig) -> Result<(), ConfigError> {
        self.period = cfg.control_period;
        self.sim = start(cfg, &self.settings)?;
        Ok(())
    }

    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// One control tick with `action` (finite, of the mode's length; clipped to [-1, 1]).
    pub fn step(&mut self, action: &[f64]) -> Outcome {
        let mut held = [0.0; 8];
        for (h, a) in held.iter_mut().zip(action) {
            *h = a.clamp(-1.0, 1.0);
        }
        if let Some(policy) = self.sim.controller_mut::<Policy>() {
            policy.action = held;
        }
        let mut picked = 0u32;
        let mut count = |e: Event| picked += u32::from(matches!(e, Event::Pick { .. }));
        loop {
            if self.sim.step(&mut count) != StepOutcome::Stepped || self.sim.is_control_tick() {
                break;
            }
        }
        let w = &self.settings.weights;
        let e = self.sim.error();
        let exit = self.sim.exit();
        let failed = exit.is_some_and(|s| !s.is_success());
        let reward = Reward {
            tracking: -w.tracking * self.period * e.norm_squared(),
            picks: w.picks * f64::from(picked),
            effort: -w.effort * self.period * held.iter().map(|a| a * a).sum::<f64>(),
            failure: if failed { -w.failure } else { 0.0 },
        };
        let truncated = matches!(exit, Some(ExitStatus::Completed { .. }));
        Outcome { reward, terminated: exit.is_some() && !truncated, truncated, picked }
    }

    /// The observation now, into `out` (see [`OBSERVATION`]).
    pub fn observe(&self, out: &mut [f32]) {
        let sim = &self.sim;
        let s = sim.plant().state();
        let r = sim.tick_reference();
        let at = sim.plant().positions();
        let (objects, waiting) = (sim.objects(), sim.waiting());
        let f_max = sim.config().allocation.f_max;
        let thrust = sim.delivered_thrust();
        let air = sim.air();
        let loads = sim.plant().model().loads;
        let values =
            s.q.iter()
                .chain(s.qd.iter())
                .copied()
                .chain((0..5).map(|i| s.q[i] - r.q[i]))
                .chain((0..5).map(|i| s.qd[i] - r.qd[i]))
                .chain(r.qdd.iter().copied())
                .chain(s.attitude)
                .chain(thrust.map(|f| f / f_max))
                .chain((0..3).flat_map(|j| {
                    let d = if waiting[j] { objects[j] - at[FIRST_PAYLOAD + j] } else { Default::default() };
                    [d.x, d.y]
                }))
                .chain(waiting.map(f64::from))
                .chain([air.x, air.y])
                .chain(loads)
                .chain([sim.plant().time() / sim.end_time()]);
        for (o, v) in out.iter_mut().zip(values) {
            // Narrowed for the policy: f32 is what learning libraries take.
            #[allow(clippy::cast_possible_truncation)]
            let v = v as f32;
            *o = v;
        }
    }
}

fn start(cfg: ScenarioConfig, settings: &Settings) -> Result<Simulation, ConfigError> {
    let inner = built_in(cfg.controller, cfg.aismc, cfg.pd, cfg.plant).ok_or_else(|| ConfigError::Field {
        field: "controller".into(),
        rule: "a policy flies on top of a built-in controller (aismc or pd), not `external`".into(),
    })?;
    let policy = Policy {
        mode: settings.mode,
        inner,
        action: [0.0; 8],
        scale: settings.scale,
        thrust_range: (cfg.allocation.f_min, cfg.allocation.f_max),
        max_tilt: cfg.limits.max_attitude,
    };
    Simulation::with_controller(cfg, settings.length, Box::new(policy))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(mode: Mode) -> Settings {
        let length = RunLength::fixed(5.0).unwrap();
        Settings { mode, scale: mode.default_scale(), weights: Weights::default(), length }
    }

    #[test]
    fn the_observation_has_its_documented_length() {
        assert_eq!(OBSERVATION.iter().map(|(_, n)| n).sum::<usize>(), OBS);
    }

    #[test]
    fn zero_corrections_fly_exactly_the_built_in_controller() {
        let cfg = ScenarioConfig::default();
        let mut task = Task::new(cfg.clone(), settings(Mode::Corrections)).unwrap();
        let mut plain = Simulation::new(cfg, RunLength::fixed(5.0).unwrap()).unwrap();
        for _ in 0..2000 {
            let out = task.step(&[0.0; 5]);
            plain.step(&mut |_| {});
            assert!(out.reward.tracking <= 0.0 && out.reward.effort == 0.0);
        }
        assert_eq!(task.simulation().plant().state(), plain.plant().state());
    }

    /// Flies `action` until the episode ends; the last outcome.
    fn fly(task: &mut Task, action: &[f64]) -> Outcome {
        loop {
            let out = task.step(action);
            if out.terminated || out.truncated {
                return out;
            }
        }
    }

    #[test]
    fn a_direct_policy_that_cuts_the_thrust_sinks_and_fails_as_diverged() {
        let mut task = Task::new(ScenarioConfig::default(), settings(Mode::Direct)).unwrap();
        let out = fly(&mut task, &[-1.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0]);
        let sim = task.simulation();
        assert!(out.terminated && out.reward.failure == -100.0, "{:?}", sim.exit());
        assert!(matches!(sim.exit(), Some(ExitStatus::Diverged { reason, .. }) if reason.contains("e_z")));
        // The model has no ground contact: a chain that never takes off sinks until the limits
        // end the run (see `limits`).
        assert!(sim.plant().state().q[1] < -4.0, "sank: {}", sim.plant().state().q[1]);
        assert_eq!(sim.delivered_thrust(), [0.0; 4]);
        // Full thrust with the MAVs tilted apart fails otherwise, and a reset flies again.
        task.reset(ScenarioConfig::default()).unwrap();
        assert!(task.simulation().exit().is_none() && task.simulation().plant().steps() == 0);
        let out = fly(&mut task, &[1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0, -1.0]);
        assert!(out.terminated, "{:?}", task.simulation().exit());
    }

    #[test]
    fn corrections_change_the_flight_and_cost_effort() {
        let mut task = Task::new(ScenarioConfig::default(), settings(Mode::Corrections)).unwrap();
        let out = task.step(&[0.0, 1.0, 0.0, 0.0, 0.0]);
        assert!((out.reward.effort + 1e-3).abs() < 1e-15, "−w T Σa²: {}", out.reward.effort);
        let mut plain = Task::new(ScenarioConfig::default(), settings(Mode::Corrections)).unwrap();
        plain.step(&[0.0; 5]);
        let (a, b) = (task.simulation().sample().u, plain.simulation().sample().u);
        assert!((a[1] - b[1] - 5.0).abs() < 1e-12, "Δu_z = 5 N: {a} against {b}");
        // Out of [-1, 1] is clipped.
        let out = task.step(&[0.0, 3.0, 0.0, 0.0, 0.0]);
        assert!((out.reward.effort + 1e-3).abs() < 1e-15);
    }

    #[test]
    fn the_observation_shows_the_error_and_the_objects_from_their_hooks() {
        let task = Task::new(ScenarioConfig::default(), settings(Mode::Corrections)).unwrap();
        let mut obs = [0f32; OBS];
        task.observe(&mut obs);
        let sim = task.simulation();
        let e = sim.error();
        #[allow(clippy::cast_possible_truncation)]
        for k in 0..5 {
            assert_eq!(obs[16 + k], e[k] as f32);
        }
        assert_eq!(&obs[45..48], &[1.0, 1.0, 1.0], "all waiting");
        let hook = sim.plant().positions()[FIRST_PAYLOAD];
        #[allow(clippy::cast_possible_truncation)]
        let dx = (sim.objects()[0].x - hook.x) as f32;
        assert_eq!(obs[39], dx);
        assert_eq!(obs[53], 0.0, "progress at the start");
    }
}
