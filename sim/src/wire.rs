//! The wire form of a [`Sample`]'s parts: the state types of `mluas_protocol::state`, which the
//! server's API and streams and the recordings (`mluas-record`) all carry. No NaN or infinity goes
//! out: a value that is not finite is sent as 0 (the loop ends a run whose state stops being
//! finite, so this only guards the step that found it).

use mluas_protocol::mission::{ActiveMission, MissionStart, SWOOP_PATH_POINTS};
use mluas_protocol::state::{ChainState, ChainVector, MavState, PayloadState, ReferenceState, Vec2};

use crate::dynamics::Q5;
use crate::geometry::{IBETA, ITHETA, Point, payload, rotor};
use crate::params::PlantParams;
use crate::simulation::{Sample, Simulation};

/// `v`, or 0 if it is not finite.
pub fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

/// A point of the vertical plane (x, z), m or m/s.
pub fn vec2(p: Point) -> Vec2 {
    Vec2 { x: finite(p.x), z: finite(p.y) }
}

/// [x, z, Θ1, Θ2, Θ3] or anything shaped like them.
pub fn chain_vector(v: &Q5) -> ChainVector {
    let i = ITHETA;
    ChainVector {
        x: finite(v[0]),
        z: finite(v[1]),
        theta: [finite(v[i]), finite(v[i + 1]), finite(v[i + 2])],
    }
}

/// q and q̇ of the chain.
pub fn chain(s: &Sample) -> ChainState {
    let st = &s.state;
    ChainState {
        position: chain_vector(&st.q.fixed_rows::<5>(0).into()),
        rate: chain_vector(&st.qd.fixed_rows::<5>(0).into()),
    }
}

/// q^d, q̇^d and q̈^d.
pub fn reference(s: &Sample) -> ReferenceState {
    ReferenceState {
        position: chain_vector(&s.reference.q),
        rate: chain_vector(&s.reference.qd),
        acceleration: chain_vector(&s.reference.qdd),
    }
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

/// Where the bodies the wire reports are at a sample: each MAV's position and velocity and each
/// hook's position, m and m/s (eqs 1–3, as the plant computes them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bodies {
    /// MAV i's position, m.
    pub mav_position: [Point; 4],
    /// MAV i's velocity, m/s.
    pub mav_velocity: [Point; 4],
    /// Hook j's position, m.
    pub hooks: [Point; 3],
}

impl Bodies {
    /// The bodies at the state of `s`, for the plant `p`.
    pub fn at(s: &Sample, p: &PlantParams) -> Self {
        let (q, qd) = (&s.state.q, &s.state.qd);
        Self {
            mav_position: core::array::from_fn(|i| rotor(i).position(q, p.l_l, &p.l_p)),
            mav_velocity: core::array::from_fn(|i| rotor(i).velocity(q, qd, p.l_l, &p.l_p)),
            hooks: core::array::from_fn(|j| payload(j).position(q, p.l_l, &p.l_p)),
        }
    }

    /// MAV `i` (0-based) at `s`.
    pub fn mav(&self, s: &Sample, i: usize) -> MavState {
        let alloc = &s.allocation;
        MavState {
            index: i + 1,
            position: vec2(self.mav_position[i]),
            velocity: vec2(self.mav_velocity[i]),
            attitude: finite(s.state.attitude[i]),
            attitude_rate: finite(s.state.attitude_rate[i]),
            attitude_setpoint: finite(s.attitude_setpoint[i]),
            thrust: finite(alloc.thrust[i]),
            thrust_demand: finite(alloc.demand[i]),
            thrust_applied: finite(s.thrust[i]),
            saturated: alloc.saturated[i],
        }
    }

    /// Payload `j` (0-based) at `s`, with its object while that waits on the ground.
    pub fn payload(&self, s: &Sample, j: usize) -> PayloadState {
        let waiting = s.waiting[j];
        PayloadState {
            index: j + 1,
            attached: s.loads[j] > 0.0,
            mass: finite(s.loads[j]),
            beta: finite(s.state.q[IBETA + j]),
            beta_rate: finite(s.state.qd[IBETA + j]),
            position: vec2(self.hooks[j]),
            object: waiting.then(|| vec2(s.objects[j])),
            object_velocity: waiting.then(|| vec2(s.object_velocities[j])),
        }
    }
}
