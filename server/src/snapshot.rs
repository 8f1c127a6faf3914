//! What the real-time loop publishes after each step: a [`Snapshot`] of the simulation, the active
//! mission and the loop's statistics, and its conversion to the wire [`State`] that every service
//! (HTTP, MAVLink and Zenoh) reads. Snapshots are plain values: a reader holds one as long as it
//! likes without touching the loop.

use mluas_protocol::ExitStatus;
use mluas_protocol::disturbance::{FaultRecord, WindConfig, WindState};
use mluas_protocol::mission::ActiveMission;
use mluas_protocol::state::{Clock, LoopStats, RunMode, State};

use mluas_sim::simulation::{Sample, Simulation};
use mluas_sim::wire::{self, Bodies, chain_vector, finite};

/// The simulation as of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Run number.
    pub run: u64,
    /// Steps taken in this run.
    pub steps: u64,
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// Pacing.
    pub clock: Clock,
    /// Everything the scenario logs.
    pub sample: Sample,
    /// The mission flown.
    pub mission: ActiveMission,
    /// How the run ended, once it has.
    pub exit: Option<ExitStatus>,
    /// Where the MAVs and hooks are.
    pub bodies: Bodies,
    /// The latest live estimate of the target.
    pub target: Option<mluas_protocol::mission::TargetEstimate>,
    /// Loop statistics.
    pub stats: LoopStats,
    /// Unix time of the capture, s.
    pub wall_clock: f64,
    /// The physics step, s.
    pub dt: f64,
    /// f_max, the thrust limit of each MAV, N.
    pub f_max: f64,
    /// The wind's setting (the air's velocity is in `sample`).
    pub wind: WindConfig,
    /// The run's faults (no allocation while there are none).
    pub faults: Vec<FaultRecord>,
    /// Whether the run's controller paces its steps (it has held a control tick: lockstep), so
    /// that a step is due when it answers rather than by the clock.
    pub paced_by_controller: bool,
}

/// What the loop adds to the simulation's state in a snapshot.
#[derive(Debug, Clone, Copy)]
pub struct LoopState {
    /// Run number.
    pub run: u64,
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// Pacing.
    pub clock: Clock,
    /// The mission flown.
    pub mission: ActiveMission,
    /// Loop statistics.
    pub stats: LoopStats,
    /// Whether the run's controller paces its steps.
    pub paced_by_controller: bool,
}

impl Snapshot {
    /// Captures `sim` now.
    pub fn capture(sim: &Simulation, l: LoopState) -> Self {
        let LoopState { run, mode, clock, mission, stats, paced_by_controller } = l;
        let plant = sim.plant();
        let sample = sim.sample();
        Self {
            run,
            steps: plant.steps(),
            mode,
            clock,
            bodies: Bodies::at(&sample, plant.params()),
            sample,
            mission,
            exit: sim.exit().cloned(),
            target: sim.target().copied(),
            stats,
            wall_clock: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            dt: sim.config().dt,
            f_max: sim.config().allocation.f_max,
            wind: sim.wind().config().clone(),
            faults: sim.faults().to_vec(),
            paced_by_controller,
        }
    }

    /// Sim time, s.
    pub fn sim_time(&self) -> f64 {
        self.sample.t
    }

    /// The wire form.
    pub fn to_state(&self) -> State {
        let s = &self.sample;
        State {
            sim_time: finite(s.t),
            wall_clock: self.wall_clock,
            run: self.run,
            steps: self.steps,
            mode: self.mode,
            clock: self.clock,
            real_time_factor: finite(self.stats.real_time_factor),
            phase: s.phase,
            mission: self.mission.mission,
            controller: self.mission.controller,
            allocation: self.mission.allocation,
            exit_status: self.exit.clone(),
            chain: wire::chain(s),
            mavs: core::array::from_fn(|i| self.bodies.mav(s, i)),
            payloads: core::array::from_fn(|j| self.bodies.payload(s, j)),
            reference: wire::reference(s),
            tracking_error: chain_vector(&s.error),
            control: chain_vector(&s.u),
            adaptive_gains: s.gains.as_ref().map(chain_vector),
            thrust_limit: self.f_max,
            wind: WindState { config: self.wind.clone(), velocity: [finite(s.air.x), finite(s.air.y)] },
            faults: self.faults.clone(),
            target: self.target,
            loop_stats: self.stats,
        }
    }
}
