//! Headless runs: a scenario stepped to its end, sampled every log period and summarised
//! ([`Summary`]: exit status, picks, misses, per-phase errors, payload swing, saturation). The
//! [`Recorder`] accumulates the summary step by step without keeping samples, so any stepper (a
//! headless run, a campaign, the real-time loop) can summarise a run.

use serde::Serialize;

use crate::dynamics::Q5;
use crate::geometry::IBETA;
use crate::scenario::{ConfigError, RunLength, ScenarioConfig};
use crate::simulation::{Event, ExitStatus, Sample, Simulation, StepOutcome};
use crate::trajectory::Phase;

/// The five tracked channels, as named in files.
pub const CHANNELS: [&str; 5] = ["x", "z", "theta1", "theta2", "theta3"];

/// Per-channel figures keyed x, z, theta1, theta2, theta3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ChannelMap {
    /// x, m.
    pub x: f64,
    /// z, m.
    pub z: f64,
    /// Θ1, rad.
    pub theta1: f64,
    /// Θ2, rad.
    pub theta2: f64,
    /// Θ3, rad.
    pub theta3: f64,
}

impl From<Q5> for ChannelMap {
    fn from(v: Q5) -> Self {
        Self { x: v[0], z: v[1], theta1: v[2], theta2: v[3], theta3: v[4] }
    }
}

/// Tracking-error statistics over one phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseSummary {
    /// Phase name.
    pub name: &'static str,
    /// First time in the phase, s.
    pub t_start: f64,
    /// Last time in the phase, s.
    pub t_end: f64,
    /// RMS tracking error per channel.
    pub rms: ChannelMap,
    /// Largest |error| per channel.
    pub max: ChannelMap,
}

/// How a run went: what `summary.json` holds (with the wall time the caller measured).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// How the run ended (`None`: not yet).
    pub exit_status: Option<ExitStatus>,
    /// Controller name.
    pub controller: &'static str,
    /// Allocation name.
    pub allocation: String,
    /// Trajectory variant.
    pub trajectory: String,
    /// Every pick, in order.
    pub picks: Vec<Event>,
    /// Every miss.
    pub misses: Vec<Event>,
    /// Every object a landing put down, in order.
    pub set_downs: Vec<Event>,
    /// Hooks (1–3) whose object still waits: missed, or never swooped for (an aborted intercept,
    /// a run that ended first).
    pub unpicked: Vec<usize>,
    /// The wind last set (the config's, unless it was changed during the run).
    pub wind: crate::wind::WindConfig,
    /// Every fault injected or cleared and every change of wind, in order (the first
    /// [`MAX_DISTURBANCE_EVENTS`]; `disturbance_events_dropped` counts the rest).
    pub disturbances: Vec<Event>,
    /// Disturbance events past [`MAX_DISTURBANCE_EVENTS`], not listed.
    pub disturbance_events_dropped: u64,
    /// Every re-plan and abort of the intercept from a live target estimate, in order (the first
    /// [`MAX_DISTURBANCE_EVENTS`]: at most one a second).
    pub intercepts: Vec<Event>,
    /// Error statistics per phase, in order.
    pub phases: Vec<PhaseSummary>,
    /// Largest |β_j| while hook j was loaded, rad.
    pub max_payload_swing: [f64; 3],
    /// Largest |e_z| after the first pick, m (0 if nothing was picked).
    pub max_z_error_after_first_pick: f64,
    /// Steps each MAV spent at a thrust limit.
    pub saturated_steps: [u64; 4],
    /// Control ticks with a singular allocation.
    pub singular_allocations: u64,
    /// Final adaptive gains (AISMC).
    pub final_gains: Option<ChannelMap>,
    /// Physics steps taken.
    pub steps: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
}

/// Most disturbance events a summary lists.
pub const MAX_DISTURBANCE_EVENTS: usize = 256;

/// A finished run: its summary, the logged samples and every event.
pub struct RunOutput {
    /// The summary.
    pub summary: Summary,
    /// Samples every `log_period`.
    pub samples: Vec<Sample>,
    /// Every event in order.
    pub events: Vec<Event>,
}

struct PhaseAcc {
    phase: Phase,
    t_start: f64,
    t_end: f64,
    sum_sq: Q5,
    max: Q5,
    n: u64,
}

impl PhaseAcc {
    fn finish(&self) -> PhaseSummary {
        let rms = (self.sum_sq / self.n.max(1) as f64).map(f64::sqrt);
        PhaseSummary {
            name: self.phase.name(),
            t_start: self.t_start,
            t_end: self.t_end,
            rms: rms.into(),
            max: self.max.into(),
        }
    }
}

/// A run's [`Summary`], accumulated step by step: [`Recorder::record`] after every step with that
/// step's events, [`Recorder::summary`] at any time. Keeps no samples, and allocates only when a
/// phase begins or an object is picked or missed.
#[derive(Default)]
pub struct Recorder {
    phases: Vec<PhaseAcc>,
    swing: [f64; 3],
    first_pick: bool,
    max_ez_after_pick: f64,
    picks: Vec<Event>,
    misses: Vec<Event>,
    set_downs: Vec<Event>,
    disturbances: Vec<Event>,
    dropped: u64,
    intercepts: Vec<Event>,
}

impl Recorder {
    /// An empty record.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes in the step `sim` has just taken, whose events were `events`.
    pub fn record(&mut self, sim: &Simulation, events: &[Event]) {
        for e in events {
            match e {
                Event::Pick { .. } => {
                    self.first_pick = true;
                    self.picks.push(e.clone());
                }
                Event::Miss { .. } => self.misses.push(e.clone()),
                Event::SetDown { .. } => self.set_downs.push(e.clone()),
                Event::FaultInjected { .. }
                | Event::FaultCleared { .. }
                | Event::WindChanged { .. }
                | Event::FenceBreach { .. } => {
                    if self.disturbances.len() < MAX_DISTURBANCE_EVENTS {
                        self.disturbances.push(e.clone());
                    } else {
                        self.dropped += 1;
                    }
                }
                Event::InterceptReplanned { .. } | Event::InterceptAborted { .. } => {
                    if self.intercepts.len() < MAX_DISTURBANCE_EVENTS {
                        self.intercepts.push(e.clone());
                    }
                }
                Event::PhaseChange { .. } | Event::Exit { .. } => {}
            }
        }
        let s = sim.plant().state();
        let t = sim.plant().time();
        let error = sim.error();
        let phase = sim.phase();
        if self.phases.last().is_none_or(|p| p.phase != phase) {
            self.phases.push(PhaseAcc {
                phase,
                t_start: t,
                t_end: t,
                sum_sq: Q5::zeros(),
                max: Q5::zeros(),
                n: 0,
            });
        }
        let acc = self.phases.last_mut().expect("pushed above");
        acc.t_end = t;
        acc.sum_sq += error.component_mul(&error);
        acc.max = acc.max.zip_map(&error, |m, e| m.max(e.abs()));
        acc.n += 1;
        for (j, w) in self.swing.iter_mut().enumerate() {
            if sim.plant().model().loaded(j) {
                *w = w.max(s.q[IBETA + j].abs());
            }
        }
        if self.first_pick {
            self.max_ez_after_pick = self.max_ez_after_pick.max(error[1].abs());
        }
    }

    /// The summary of `sim` so far (`exit_status`: how it ended, if it has).
    pub fn summary(&self, sim: &Simulation) -> Summary {
        let c = sim.config();
        Summary {
            exit_status: sim.exit().cloned(),
            controller: c.controller.name(),
            allocation: format!("{:?}", c.allocation.kind).to_lowercase(),
            trajectory: format!("{:?}", c.mission.trajectory).to_lowercase(),
            picks: self.picks.clone(),
            misses: self.misses.clone(),
            set_downs: self.set_downs.clone(),
            unpicked: (1..=3).filter(|&h| sim.waiting()[h - 1]).collect(),
            wind: c.wind.clone(),
            disturbances: self.disturbances.clone(),
            disturbance_events_dropped: self.dropped,
            intercepts: self.intercepts.clone(),
            phases: self.phases.iter().map(PhaseAcc::finish).collect(),
            max_payload_swing: self.swing,
            max_z_error_after_first_pick: self.max_ez_after_pick,
            saturated_steps: sim.saturated_steps(),
            singular_allocations: sim.singular_steps(),
            final_gains: sim.sample().gains.map(ChannelMap::from),
            steps: sim.plant().steps(),
            sim_time_s: sim.plant().time(),
        }
    }
}

/// Runs `cfg` to its end (at `duration` s), logging a sample every `log_period` seconds (and the
/// first and last states). The built-in controllers only: an external one needs a lockstep link.
pub fn run(cfg: ScenarioConfig, duration: f64, log_period: f64) -> Result<RunOutput, ConfigError> {
    run_observed(cfg, duration, log_period, |_, _| {})
}

/// [`run`], handing each sample to `observe` as it is taken, with the events since the one
/// before (what a recording written beside the run needs, without waiting for its end).
pub fn run_observed(
    cfg: ScenarioConfig,
    duration: f64,
    log_period: f64,
    mut observe: impl FnMut(&Sample, &[Event]),
) -> Result<RunOutput, ConfigError> {
    let log_every = ((log_period / cfg.dt).round() as u64).max(1);
    let mut sim = Simulation::new(cfg, RunLength::fixed(duration)?)?;
    let mut samples = Vec::with_capacity((duration / log_period) as usize + 2);
    let mut events = Vec::new();
    let mut recorder = Recorder::new();
    let first = sim.sample();
    observe(&first, &[]);
    samples.push(first);
    let mut observed = 0;
    loop {
        let before = events.len();
        let outcome = sim.step(&mut |e| events.push(e));
        recorder.record(&sim, &events[before..]);
        let done = outcome != StepOutcome::Stepped;
        if done || sim.plant().steps().is_multiple_of(log_every) {
            let sample = sim.sample();
            observe(&sample, &events[observed..]);
            observed = events.len();
            samples.push(sample);
        }
        if done {
            break;
        }
    }
    Ok(RunOutput { summary: recorder.summary(&sim), samples, events })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerKind;

    #[test]
    fn a_run_is_summarised_with_its_picks_and_refuses_an_external_controller() {
        let out = run(ScenarioConfig::default(), 100.0, 0.5).unwrap();
        assert!(out.summary.exit_status.as_ref().is_some_and(ExitStatus::is_success));
        assert_eq!(out.summary.picks.len(), 3, "the paper's swoop picks all three");
        assert_eq!(out.samples.len(), 201, "t = 0 and every 0.5 s");
        let external = ScenarioConfig { controller: ControllerKind::External, ..ScenarioConfig::default() };
        assert!(run(external, 1.0, 0.01).is_err());
    }

    #[test]
    fn an_observer_sees_every_sample_as_it_is_taken_and_every_event_before_it() {
        let (mut seen, mut heard) = (Vec::new(), Vec::new());
        let out = run_observed(ScenarioConfig::default(), 100.0, 0.5, |s, events| {
            assert!(events.iter().all(|e| e.t() <= s.t), "an event after its sample");
            seen.push(s.t);
            heard.extend_from_slice(events);
        })
        .unwrap();
        assert_eq!(seen, out.samples.iter().map(|s| s.t).collect::<Vec<_>>());
        assert_eq!(heard, out.events);
        assert!(heard.len() >= 3, "the picks at least: {}", heard.len());
    }
}
