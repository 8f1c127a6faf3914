//! What the real-time loop publishes after each step: a [`Snapshot`] of the simulation, the active
//! mission and the loop's statistics, and its conversion to the wire [`State`] that every service
//! (HTTP, MAVLink and Zenoh) reads. Snapshots are plain values: a reader holds one as long as it
//! likes without touching the loop.

use mluas_protocol::ExitStatus;
use mluas_protocol::disturbance::{FaultRecord, WindConfig, WindState};
use mluas_protocol::mission::{ActiveMission, MissionStart, SWOOP_PATH_POINTS};
use mluas_protocol::state::{
    ChainState, ChainVector, Clock, LoopStats, MavState, PayloadState, ReferenceState, RunMode, State, Vec2,
};

use mluas_sim::dynamics::Q5;
use mluas_sim::geometry::{IBETA, ITHETA, Point};
use mluas_sim::simulation::{Sample, Simulation};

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
    /// MAV positions, m.
    pub mav_position: [Point; 4],
    /// MAV velocities, m/s.
    pub mav_velocity: [Point; 4],
    /// Hook positions, m.
    pub hooks: [Point; 3],
    /// Where each waiting object lies, m.
    pub objects: [Option<Point>; 3],
    /// Each waiting object's velocity, m/s.
    pub object_velocities: [Option<Point>; 3],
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

/// The active mission of `sim`, as the wire reports it.
pub fn active_mission(sim: &Simulation, run: u64, start: MissionStart) -> ActiveMission {
    let cfg = sim.config();
    let tr = sim.trajectory();
    let (swoop_start, swoop_end) = tr.swoop_window();
    ActiveMission {
        run,
        start,
        mission: cfg.mission,
        controller: cfg.controller,
        allocation: cfg.allocation.kind,
        start_time: tr.start().t,
        swoop_start,
        swoop_end,
        grasp_time: tr.grasp_time(),
        end_time: sim.end_time(),
        objects: sim.planned_objects().map(vec2),
        swoop_path: core::array::from_fn(|k| {
            let t = swoop_start + (swoop_end - swoop_start) * k as f64 / (SWOOP_PATH_POINTS - 1) as f64;
            let q = tr.at(t).q;
            vec2(Point::new(q[0], q[1]))
        }),
    }
}

impl Snapshot {
    /// Captures `sim` now.
    pub fn capture(sim: &Simulation, l: LoopState) -> Self {
        let LoopState { run, mode, clock, mission, stats, paced_by_controller } = l;
        let plant = sim.plant();
        let waiting = sim.waiting();
        Self {
            run,
            steps: plant.steps(),
            mode,
            clock,
            sample: sim.sample(),
            mission,
            exit: sim.exit().cloned(),
            mav_position: core::array::from_fn(|i| plant.rotor_position(i)),
            mav_velocity: core::array::from_fn(|i| plant.rotor_velocity(i)),
            hooks: core::array::from_fn(|j| plant.hook_position(j)),
            objects: core::array::from_fn(|j| waiting[j].then_some(sim.objects()[j])),
            target: sim.target().copied(),
            object_velocities: {
                let v = sim.object_velocities();
                core::array::from_fn(|j| waiting[j].then_some(v[j]))
            },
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
        let st = &s.state;
        let alloc = &s.allocation;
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
            chain: ChainState {
                position: chain_vector(&st.q.fixed_rows::<5>(0).into()),
                rate: chain_vector(&st.qd.fixed_rows::<5>(0).into()),
            },
            mavs: core::array::from_fn(|i| MavState {
                index: i + 1,
                position: vec2(self.mav_position[i]),
                velocity: vec2(self.mav_velocity[i]),
                attitude: finite(st.attitude[i]),
                attitude_rate: finite(st.attitude_rate[i]),
                attitude_setpoint: finite(alloc.attitude),
                thrust: finite(alloc.thrust[i]),
                thrust_demand: finite(alloc.demand[i]),
                thrust_applied: finite(s.thrust[i]),
                saturated: alloc.saturated[i],
            }),
            payloads: core::array::from_fn(|j| PayloadState {
                index: j + 1,
                attached: s.loads[j] > 0.0,
                mass: finite(s.loads[j]),
                beta: finite(st.q[IBETA + j]),
                beta_rate: finite(st.qd[IBETA + j]),
                position: vec2(self.hooks[j]),
                object: self.objects[j].map(vec2),
                object_velocity: self.object_velocities[j].map(vec2),
            }),
            reference: ReferenceState {
                position: chain_vector(&s.reference.q),
                rate: chain_vector(&s.reference.qd),
                acceleration: chain_vector(&s.reference.qdd),
            },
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

/// `v`, or 0 if it is not finite: no NaN or infinity goes on the wire. The loop ends a run whose
/// state stops being finite, so this only guards the step that found it.
pub fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

fn vec2(p: Point) -> Vec2 {
    Vec2 { x: finite(p.x), z: finite(p.y) }
}

fn chain_vector(v: &Q5) -> ChainVector {
    let i = ITHETA;
    ChainVector {
        x: finite(v[0]),
        z: finite(v[1]),
        theta: [finite(v[i]), finite(v[i + 1]), finite(v[i + 2])],
    }
}
