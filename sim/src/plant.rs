//! The plant: the state of the chain and its four MAVs, the fixed-step RK4 integrator, and the hooks
//! that acquire and release objects.
//!
//! State: q, q̇ (8 each, see [`crate::geometry`]) and the MAV attitudes θ_i, θ̇_i (4 each). The
//! rotor attitudes obey I_r θ̈_i = u_di exactly and independently of the chain (ERRATA §2: a thrust
//! applied at the rotor centre does no work on θ_i). Inputs (thrusts f_i and attitude torques u_di) are
//! held constant over a step (zero-order hold). Plant time is `steps · dt`, never accumulated.
//!
//! Hooks: an empty hook hangs plumb (β_j = β̇_j = 0, not a degree of freedom). [`Plant::capture`]
//! attaches an object at a step boundary as a plastic impact: generalized momentum is conserved,
//! `M⁺ q̇⁺ = M⁻ q̇⁻ + J_oᵀ m_o v_o`. [`Plant::release`] drops it without an impulse.

use crate::dynamics::ChainModel;
use crate::geometry::{IBETA, Point, Q, Trig, link, payload, rotor};
use crate::params::PlantParams;

/// Steps between fresh evaluations of the state's sines and cosines; in between they are rotated
/// step by step ([`Trig::advanced`]), within about TRIG_ANCHOR ulps of the fresh values.
pub const TRIG_ANCHOR: u64 = 64;

/// Continuous state of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// q = [x, z, Θ1, Θ2, Θ3, β1, β2, β3]: m and rad.
    pub q: Q,
    /// q̇: m/s and rad/s.
    pub qd: Q,
    /// θ_i: MAV attitudes, rad, clockwise-positive like Θ (thrust along [sin θ_i, cos θ_i]).
    pub attitude: [f64; 4],
    /// θ̇_i: MAV attitude rates, rad/s.
    pub attitude_rate: [f64; 4],
}

/// Inputs of the plant, held over one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuation {
    /// f_i: thrust of MAV i, N, along [sin θ_i, cos θ_i].
    pub thrust: [f64; 4],
    /// u_di: attitude torque of MAV i, N m (I_r θ̈_i = u_di).
    pub torque: [f64; 4],
    /// w: the air's velocity, m/s in (x, z), the same at every body (the wind's scales are far
    /// longer than the chain).
    pub air: Point,
}

/// Why a step could not be taken.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The state or the input became NaN or infinite.
    #[error("state or input is not finite")]
    NonFinite,
    /// The mass matrix lost positive definiteness (cannot happen with valid parameters).
    #[error("mass matrix is not positive definite")]
    Singular,
}

impl PlantState {
    fn axpy(&self, h: f64, k: &PlantState) -> PlantState {
        PlantState {
            q: self.q + k.q * h,
            qd: self.qd + k.qd * h,
            attitude: core::array::from_fn(|i| self.attitude[i] + h * k.attitude[i]),
            attitude_rate: core::array::from_fn(|i| self.attitude_rate[i] + h * k.attitude_rate[i]),
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(self.qd.iter()).all(|v| v.is_finite())
            && self.attitude.iter().chain(&self.attitude_rate).all(|v| v.is_finite())
    }
}

/// The simulated ML-UAS: parameters, current loads, state and clock.
#[derive(Debug, Clone)]
pub struct Plant {
    params: PlantParams,
    model: ChainModel,
    state: PlantState,
    /// Sines and cosines of the state's angles (always those of `state`).
    trig: Trig,
    dt: f64,
    steps: u64,
}

impl Plant {
    /// A plant at `state` with empty hooks, integrating with step `dt` seconds.
    pub fn new(params: PlantParams, state: PlantState, dt: f64) -> Self {
        let trig = Trig::new(&state.q, &state.attitude);
        Self { params, model: ChainModel::new(&params, [0.0; 3]), state, trig, dt, steps: 0 }
    }

    /// The physical parameters.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }
    /// The inertial model for the current loads.
    pub fn model(&self) -> &ChainModel {
        &self.model
    }
    /// The current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }
    /// Integration step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Steps taken since the start.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// Plant time t = steps · dt, s.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Replaces the state (for example to start a run from chosen initial conditions).
    pub fn set_state(&mut self, state: PlantState) {
        self.state = state;
        self.trig = Trig::new(&state.q, &state.attitude);
    }

    /// Time derivative of `s` under `u` (the right-hand side the integrator samples).
    pub fn derivative(&self, s: &PlantState, u: &Actuation) -> Result<PlantState, PlantError> {
        self.rate(s, &Trig::new(&s.q, &s.attitude), u)
    }

    /// [`Self::derivative`] with `t` the sines and cosines of `s`'s angles.
    fn rate(&self, s: &PlantState, t: &Trig, u: &Actuation) -> Result<PlantState, PlantError> {
        let qdd = self.model.accel_with(t, &s.qd, &u.thrust, &u.air).ok_or(PlantError::Singular)?;
        Ok(PlantState {
            q: s.qd,
            qd: qdd,
            attitude: s.attitude_rate,
            attitude_rate: u.torque.map(|t| t / self.params.i_r),
        })
    }

    /// Advances one step of classical RK4 with `u` held. On error the state is left unchanged.
    /// Each stage is a small step from the start, so its sines and cosines are the start's rotated
    /// ([`Trig::advanced`]): one evaluation of the ten angles' trigonometry per step, at its end.
    pub fn step(&mut self, u: &Actuation) -> Result<(), PlantError> {
        if !u.thrust.iter().chain(&u.torque).chain(u.air.iter()).all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite);
        }
        let (s, t, h) = (self.state, self.trig, self.dt);
        let stage = |c: f64, k: &PlantState| {
            let at = s.axpy(c * h, k);
            let trig = t.advanced(&at.q, &at.attitude, c * h, &k.q, &k.attitude);
            (at, trig)
        };
        let k1 = self.rate(&s, &t, u)?;
        let (s2, t2) = stage(0.5, &k1);
        let k2 = self.rate(&s2, &t2, u)?;
        let (s3, t3) = stage(0.5, &k2);
        let k3 = self.rate(&s3, &t3, u)?;
        let (s4, t4) = stage(1.0, &k3);
        let k4 = self.rate(&s4, &t4, u)?;
        // x + h/6 (k1 + 2 k2 + 2 k3 + k4), one axpy per stage.
        let next = s.axpy(h / 6.0, &k1).axpy(h / 3.0, &k2).axpy(h / 3.0, &k3).axpy(h / 6.0, &k4);
        if !next.is_finite() {
            return Err(PlantError::NonFinite);
        }
        self.steps += 1;
        // The end's sines and cosines: the start's rotated by the step, evaluated afresh every
        // TRIG_ANCHOR steps so that the rotations' rounding (about an ulp each) cannot accumulate.
        self.trig = if self.steps.is_multiple_of(TRIG_ANCHOR) {
            Trig::new(&next.q, &next.attitude)
        } else {
            let turned = core::array::from_fn(|i| next.attitude[i] - s.attitude[i]);
            t.advanced(&next.q, &next.attitude, 1.0, &(next.q - s.q), &turned)
        };
        self.state = next;
        Ok(())
    }

    /// Attaches an object of `mass` kg moving at `velocity` (m/s) to hook j, at the hook's current
    /// position, conserving generalized momentum (plastic capture). Does nothing if the hook is
    /// already loaded or `mass` is not positive.
    pub fn capture(&mut self, j: usize, mass: f64, velocity: Point) {
        if self.model.loaded(j) || mass.is_nan() || mass <= 0.0 || mass.is_infinite() {
            return;
        }
        let s = &mut self.state;
        let (m_before, _) = self.model.mass_and_bias(&s.q, &s.qd);
        let mut momentum = m_before * s.qd;
        // An empty hook's β row is the identity, not momentum: the massless hook carries none.
        momentum[IBETA + j] = 0.0;
        let jac = payload(j).jacobian(&s.q, self.params.l_l, &self.params.l_p);
        momentum += jac.transpose() * velocity * mass;
        let mut loads = self.model.loads;
        loads[j] = mass;
        self.model = ChainModel::new(&self.params, loads);
        if let Some(qd) = self.model.solve(&s.q, &momentum) {
            s.qd = qd;
        }
    }

    /// Releases the object on hook j without an impulse; the hook snaps back to plumb.
    pub fn release(&mut self, j: usize) {
        if !self.model.loaded(j) {
            return;
        }
        let mut loads = self.model.loads;
        loads[j] = 0.0;
        self.model = ChainModel::new(&self.params, loads);
        let mut state = self.state;
        state.q[IBETA + j] = 0.0;
        state.qd[IBETA + j] = 0.0;
        self.set_state(state);
    }

    /// Every body's position, m, in the order of [`crate::geometry::BODIES`] (rotors 1–4, link
    /// centres 1–3, hooks 1–3), with the trigonometry done once.
    pub fn positions(&self) -> [Point; 10] {
        crate::geometry::positions_with(&self.state.q, &self.trig, self.params.l_l, &self.params.l_p)
    }

    /// Position of MAV i (0-based), m.
    pub fn rotor_position(&self, i: usize) -> Point {
        rotor(i).position(&self.state.q, self.params.l_l, &self.params.l_p)
    }
    /// Velocity of MAV i (0-based), m/s.
    pub fn rotor_velocity(&self, i: usize) -> Point {
        rotor(i).velocity(&self.state.q, &self.state.qd, self.params.l_l, &self.params.l_p)
    }
    /// Position of the centre of link j (0-based), m.
    pub fn link_position(&self, j: usize) -> Point {
        link(j).position(&self.state.q, self.params.l_l, &self.params.l_p)
    }
    /// Position of hook j (0-based): the payload if loaded, else the plumb end of the empty hook, m.
    pub fn hook_position(&self, j: usize) -> Point {
        payload(j).position(&self.state.q, self.params.l_l, &self.params.l_p)
    }
    /// Velocity of hook j (0-based), m/s.
    pub fn hook_velocity(&self, j: usize) -> Point {
        payload(j).velocity(&self.state.q, &self.state.qd, self.params.l_l, &self.params.l_p)
    }

    /// Total mechanical energy, J: chain kinetic + rotor spin + potential (g Σ m z).
    pub fn energy(&self) -> f64 {
        let s = &self.state;
        let spin: f64 = s.attitude_rate.iter().map(|w| 0.5 * self.params.i_r * w * w).sum();
        self.model.kinetic_energy(&s.q, &s.qd) + spin + self.model.potential_energy(&s.q)
    }

    /// Power of the air's drag on the chain, W: Q_drag · q̇ (≤ 0 in still air).
    pub fn drag_power(&self, air: &Point) -> f64 {
        self.model.drag_force(&self.state.q, &self.state.qd, air).dot(&self.state.qd)
    }

    /// Power dissipated by payload–link friction, W (≤ 0): Q_friction · q̇.
    pub fn friction_power(&self) -> f64 {
        self.model.friction_force(&self.state.qd).dot(&self.state.qd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{IX, IZ};

    #[test]
    fn with_no_thrust_the_chain_falls_at_g_and_time_advances_by_steps() {
        let mut p = Plant::new(PlantParams::default(), PlantState::default(), 1e-3);
        let u = Actuation { thrust: [0.0; 4], torque: [0.0; 4], air: Point::zeros() };
        for _ in 0..10 {
            p.step(&u).unwrap();
        }
        assert_eq!(p.steps(), 10);
        assert!((p.time() - 0.01).abs() < 1e-15);
        let g = PlantParams::default().g;
        let zd = p.state().qd[IZ];
        // ż = −g t, less what the drag takes at 0.1 m/s (never more than a few µm/s here).
        assert!(zd >= -g * 0.01 && zd + g * 0.01 < 1e-5, "ż = {zd}");
        assert!(p.state().qd[IX].abs() < 1e-12);
    }

    #[test]
    fn a_capture_loads_the_hook_and_a_release_empties_it() {
        let mut p = Plant::new(PlantParams::default(), PlantState::default(), 1e-3);
        assert!(!p.model().loaded(1));
        p.capture(1, 0.4, Point::zeros());
        assert!(p.model().loaded(1) && p.model().loads[1] == 0.4);
        let before = p.model().total_mass();
        p.release(1);
        assert!(!p.model().loaded(1));
        assert!((before - p.model().total_mass() - 0.4).abs() < 1e-12);
        let mut bad = *p.state();
        bad.q[IX] = f64::NAN;
        assert!(!bad.is_finite());
    }
}
