//! What a run shows: its parts, its state, and the [`Sample`] of the current step (everything
//! worth logging or publishing, ρ with it).

use super::Simulation;
use crate::allocation::Allocated;
use crate::control::Controller;
use crate::dynamics::{Q5, reduced};
use crate::faults::Effects;
use crate::geometry::Point;
use crate::plant::{Actuation, Plant, PlantState};
use crate::route::Route;
use crate::scenario::ScenarioConfig;
use crate::trajectory::{Phase, Reference, Trajectory};
use crate::wind::Wind;
use mluas_protocol::ExitStatus;
use mluas_protocol::disturbance::FaultRecord;
use mluas_protocol::mission::TargetEstimate;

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
    /// Thrust allocation held this step (its f_i as the controller's `actuate` left them).
    pub allocation: Allocated,
    /// θ_i^d: each MAV's attitude set-point held this step (the allocation's θ^d unless the
    /// controller changed it), rad.
    pub attitude_setpoint: [f64; 4],
    /// f_i the motors delivered this step, N (the allocation's after any motor fault).
    pub thrust: [f64; 4],
    /// The air's velocity at the chain this step, m/s in (x, z).
    pub air: Point,
    /// How many faults are acting.
    pub faults_active: usize,
    /// Adaptive gains η (AISMC only).
    pub gains: Option<Q5>,
    /// σ = ė + Λe + ε: the sliding variable (eq 11; AISMC only), at the last control tick.
    pub sigma: Option<Q5>,
    /// Payload disturbance ρ = M q̈ + C q̇ + G − Q with the reduced model and the true thrust force
    /// (ERRATA §7): what the payloads and friction do to the chain.
    pub rho: Q5,
    /// Mass on each hook, kg.
    pub loads: [f64; 3],
    /// Where each hook's object is now (a picked one: where it was picked), m.
    pub objects: [Point; 3],
    /// Whether each hook's object still waits on the ground (not picked, not given up).
    pub waiting: [bool; 3],
    /// How fast each hook's object moves now, m/s.
    pub object_velocities: [Point; 3],
    /// Where the latest live estimate puts the target (hook 2's object) now, extrapolated from
    /// its fix at its velocity, m; `None` without an estimate.
    pub target: Option<Point>,
    /// Where the plan meets the target: (x_o, z_o) at the grasp, m (far ahead after an abort).
    pub intercept: Point,
    /// When the plan meets it, s.
    pub grasp_time: f64,
}

/// What a run shows: its parts, state and the sample of the current step.
impl Simulation {
    /// The configuration.
    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }
    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    /// The controller.
    pub fn controller(&self) -> &dyn Controller {
        &*self.controller
    }
    /// The planned swoop (not flown while a route is).
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
    /// The commanded manoeuvre flown instead of the swoop, if any.
    pub fn route(&self) -> Option<&Route> {
        self.route.as_ref()
    }
    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase_at(self.plant.time())
    }
    /// Where each hook's object is now (a picked one: where it was picked).
    pub fn objects(&self) -> &[Point; 3] {
        self.captures.objects()
    }
    /// Each object's velocity now, m/s (zero once picked: it rides the hook).
    pub fn object_velocities(&self) -> [Point; 3] {
        self.captures.velocities(self.plant.time())
    }
    /// Where the plan predicts each object at the grasp time (the intercept), m: hook 2's from
    /// the latest live estimate if there is one.
    pub fn planned_objects(&self) -> [Point; 3] {
        let grasp = self.trajectory.grasp_time();
        let mut at: [Point; 3] = core::array::from_fn(|j| self.captures.track(j).position(grasp));
        if self.intercept.estimate().is_some() {
            at[1] = Point::new(self.trajectory.spec().x_o, self.trajectory.spec().z_o);
        }
        at
    }
    /// The latest live estimate of the target, if any.
    pub fn target(&self) -> Option<&TargetEstimate> {
        self.intercept.estimate()
    }
    /// How the run ended, once it has.
    pub fn exit(&self) -> Option<&ExitStatus> {
        self.exit.as_ref()
    }
    /// Steps each MAV spent at a thrust limit.
    pub fn saturated_steps(&self) -> [u64; 4] {
        self.watch.saturated_steps()
    }
    /// Control ticks whose allocation was singular.
    pub fn singular_steps(&self) -> u64 {
        self.singular_steps
    }
    /// Whether each hook's object is still waiting on the ground.
    pub fn waiting(&self) -> [bool; 3] {
        self.captures.waiting()
    }
    /// Sim time at which the run completes, s (its [`RunLength`] applied to the current plan).
    pub fn end_time(&self) -> f64 {
        self.end_time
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

    /// The reference of the last control tick (q^d, q̇^d, q̈^d held until the next).
    pub fn tick_reference(&self) -> &Reference {
        &self.held.reference
    }
    /// f_i the motors delivered in the last step, N.
    pub fn delivered_thrust(&self) -> [f64; 4] {
        self.thrust
    }

    /// e = q − q^d over [x, z, Θ1, Θ2, Θ3] against the reference of the last control tick.
    pub fn error(&self) -> Q5 {
        Q5::from_fn(|i, _| self.plant.state().q[i]) - self.held.reference.q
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
        let t = self.plant.time();
        Sample {
            t,
            phase: self.phase_at(t),
            state: s,
            reference: self.held.reference,
            error: q5 - self.held.reference.q,
            u: self.held.u,
            allocation: self.held.alloc,
            attitude_setpoint: self.held.attitude_d,
            thrust: self.thrust,
            air: self.air,
            faults_active: self.faults.active(),
            gains: self.controller.adaptive_gains(),
            sigma: self.controller.sliding_surface(),
            rho: m * qdd + bias - thrust_force,
            loads: self.plant.model().loads,
            objects: *self.captures.objects(),
            waiting: self.waiting(),
            object_velocities: self.object_velocities(),
            target: self.intercept.predicted(t),
            intercept: Point::new(self.trajectory.spec().x_o, self.trajectory.spec().z_o),
            grasp_time: self.trajectory.grasp_time(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerKind;
    use crate::scenario::RunLength;

    #[test]
    fn a_sample_shows_the_error_against_the_reference_and_the_controllers_gains() {
        let sim = Simulation::new(ScenarioConfig::default(), RunLength::fixed(10.0).unwrap()).unwrap();
        let s = sim.sample();
        assert_eq!(s.t, 0.0);
        assert_eq!(s.error, sim.error());
        assert_eq!(s.error[1], -s.reference.q[1], "on the ground, below the reference");
        assert!(s.gains.is_some(), "AISMC has adaptive gains");
        assert_eq!(s.objects, *sim.objects());
        let pd = ScenarioConfig { controller: ControllerKind::Pd, ..ScenarioConfig::default() };
        let sim = Simulation::new(pd, RunLength::fixed(10.0).unwrap()).unwrap();
        assert!(sim.sample().gains.is_none());
    }
}
