//! Physics of the full plant checked against first principles: energy conservation and
//! dissipation, virtual power, the mass matrix from body Jacobians, the reduced model of eq (9),
//! hover equilibrium, and plastic capture.

mod common;

use common::{Rng, max_abs};
use mluas_sim::dynamics::{ChainModel, Q5, reduced};
use mluas_sim::geometry::{BODIES, Body, IBETA, ITHETA, Q, rotor};
use mluas_sim::params::PlantParams;
use mluas_sim::plant::{Actuation, Plant, PlantState};
use nalgebra::{Matrix4, SMatrix, Vector2, Vector4};

fn loaded_plant(params: PlantParams, state: PlantState, dt: f64) -> Plant {
    let mut plant = Plant::new(params, state, dt);
    for j in 0..3 {
        plant.capture(j, params.m_p[j], Vector2::zeros());
    }
    plant.set_state(state);
    plant
}

fn swinging_state() -> PlantState {
    PlantState {
        q: Q::from([0.0, 20.0, 0.3, -0.2, 0.4, 0.5, -0.3, 0.2]),
        qd: Q::from([0.5, 1.0, 0.8, -0.6, 0.7, -1.5, 1.2, 0.9]),
        attitude: [0.1, -0.1, 0.2, 0.0],
        attitude_rate: [0.3, -0.2, 0.1, 0.5],
    }
}

#[test]
fn energy_is_conserved_without_thrust_friction_and_air() {
    let params = PlantParams { gamma: [0.0; 3], rho: 0.0, ..Default::default() };
    let mut plant = loaded_plant(params, swinging_state(), 1e-4);
    let e0 = plant.energy();
    let zero = Actuation::default();
    let mut worst: f64 = 0.0;
    for _ in 0..100_000 {
        plant.step(&zero).unwrap();
        worst = worst.max(((plant.energy() - e0) / e0).abs());
    }
    assert!((plant.time() - 10.0).abs() < 1e-12);
    // The payloads really swung: β moved far from its start.
    assert!(plant.state().qd.iter().skip(IBETA).any(|w| w.abs() > 0.1));
    assert!(worst < 1e-9, "relative energy drift {worst:e}");
}

#[test]
fn energy_lost_equals_integrated_friction_power() {
    let params = PlantParams { rho: 0.0, ..Default::default() };
    let mut plant = loaded_plant(params, swinging_state(), 1e-4);
    let e0 = plant.energy();
    let zero = Actuation::default();
    let (mut dissipated, mut p_prev) = (0.0, plant.friction_power());
    for _ in 0..50_000 {
        plant.step(&zero).unwrap();
        let p = plant.friction_power();
        assert!(p <= 0.0);
        dissipated += 0.5 * (p + p_prev) * plant.dt();
        p_prev = p;
    }
    let lost = plant.energy() - e0;
    assert!(lost < -1e-3, "friction must dissipate noticeably, lost {lost}");
    let rel = ((lost - dissipated) / dissipated).abs();
    assert!(rel < 1e-6, "ΔE {lost} vs ∫P {dissipated}: relative {rel:e}");
}

#[test]
fn energy_lost_in_still_air_equals_integrated_drag_power() {
    let params = PlantParams { gamma: [0.0; 3], ..Default::default() };
    let mut plant = loaded_plant(params, swinging_state(), 1e-4);
    let e0 = plant.energy();
    let zero = Actuation::default();
    let still = Vector2::zeros();
    let (mut dissipated, mut p_prev) = (0.0, plant.drag_power(&still));
    for _ in 0..30_000 {
        plant.step(&zero).unwrap();
        let p = plant.drag_power(&still);
        assert!(p <= 0.0, "still air only dissipates: {p}");
        dissipated += 0.5 * (p + p_prev) * plant.dt();
        p_prev = p;
    }
    let lost = plant.energy() - e0;
    assert!(lost < -1e-2, "the chain falls 3 s through the air: drag must dissipate, lost {lost}");
    let rel = ((lost - dissipated) / dissipated).abs();
    assert!(rel < 1e-6, "ΔE {lost} vs ∫P_drag {dissipated}: relative {rel:e}");
}

/// ṙ_b by central differences of eqs (1)–(3): independent of the Jacobian code.
fn fd_velocity(body: &Body, q: &Q, qd: &Q, params: &PlantParams) -> Vector2<f64> {
    let h = 1e-6;
    let p = |s: f64| body.position(&(q + qd * s), params.l_l, &params.l_p);
    (p(h) - p(-h)) / (2.0 * h)
}

/// ½ ρ (C_d A) of each body of [`BODIES`] for `params` with every hook loaded.
fn drag_coefficients(params: &PlantParams) -> [f64; 10] {
    core::array::from_fn(|n| {
        let cda = match BODIES[n].kind {
            mluas_sim::geometry::BodyKind::Rotor(_) => params.cda_mav,
            mluas_sim::geometry::BodyKind::Link(_) => params.cda_link,
            mluas_sim::geometry::BodyKind::Payload(_) => params.cda_payload,
        };
        0.5 * params.rho * cda
    })
}

#[test]
fn drag_does_virtual_power_through_body_velocities() {
    let params = PlantParams::default();
    let model = ChainModel::new(&params, params.m_p);
    let k = drag_coefficients(&params);
    let mut rng = Rng(5);
    for _ in 0..200 {
        let (q, qd) = (rng.q(), rng.qd());
        let air = Vector2::new(rng.uniform(-8.0, 8.0), rng.uniform(-3.0, 3.0));
        // Σ F_b · ṙ_b with F_b = k_b |w − ṙ_b| (w − ṙ_b).
        let power: f64 = BODIES
            .iter()
            .zip(k)
            .map(|(body, kb)| {
                let v = fd_velocity(body, &q, &qd, &params);
                let rel = air - v;
                kb * rel.norm() * rel.dot(&v)
            })
            .sum();
        let q_dot_qd = model.drag_force(&q, &qd, &air).dot(&qd);
        assert!((power - q_dot_qd).abs() < 1e-6 * (1.0 + power.abs()), "{power} vs {q_dot_qd}");
    }
}

#[test]
fn a_one_minus_cosine_gust_pushes_a_resting_chain_as_its_formula() {
    use mluas_sim::wind::{Gust, Wind, WindConfig};
    let params = PlantParams::default();
    let model = ChainModel::new(&params, params.m_p);
    let gust = Gust { start: 2.0, duration: 1.5, amplitude_x: 6.0, amplitude_z: -2.0 };
    let wind = Wind::new(WindConfig { gusts: vec![gust], ..Default::default() }).unwrap();
    let (q, qd) = (Q::from([0.0, 10.0, 0.2, 0.0, -0.2, 0.1, 0.0, -0.1]), Q::zeros());
    let k_total: f64 = drag_coefficients(&params).iter().sum();
    for n in 0..=400 {
        let t = 1.5 + 0.00625 * f64::from(n);
        let force = model.drag_force(&q, &qd, &wind.velocity(t));
        // v(t) = (A/2)(1 − cos(2π(t − t0)/T)) inside the window: F = Σ k_b |v| v on ξ.
        let s = (t - gust.start) / gust.duration;
        let shape =
            if (0.0..=1.0).contains(&s) { 0.5 * (1.0 - (std::f64::consts::TAU * s).cos()) } else { 0.0 };
        let v = Vector2::new(gust.amplitude_x, gust.amplitude_z) * shape;
        let expected = v * v.norm() * k_total;
        assert!((force[0] - expected.x).abs() < 1e-12 && (force[1] - expected.y).abs() < 1e-12, "t = {t}");
    }
}

#[test]
fn thrust_does_virtual_power_through_rotor_velocities() {
    let params = PlantParams::default();
    let model = ChainModel::new(&params, params.m_p);
    let mut rng = Rng(7);
    for _ in 0..200 {
        let (q, qd) = (rng.q(), rng.qd());
        let thrust: [f64; 4] = core::array::from_fn(|_| rng.uniform(0.0, 15.0));
        let att: [f64; 4] = core::array::from_fn(|_| rng.uniform(-1.0, 1.0));
        let power: f64 = (0..4)
            .map(|i| {
                let v = fd_velocity(rotor(i), &q, &qd, &params);
                thrust[i] * (att[i].sin() * v.x + att[i].cos() * v.y)
            })
            .sum();
        let q_dot_qd = model.thrust_force(&q, &thrust, &att).dot(&qd);
        assert!((power - q_dot_qd).abs() < 1e-7 * (1.0 + power.abs()), "{power} vs {q_dot_qd}");
    }
}

#[test]
fn mass_matrix_equals_sum_of_body_jacobians_and_kinetic_energy() {
    let params = PlantParams::default();
    let model = ChainModel::new(&params, params.m_p);
    let mut rng = Rng(11);
    for _ in 0..100 {
        let (q, qd) = (rng.q(), rng.qd());
        let mut expected = SMatrix::<f64, 8, 8>::zeros();
        let mut kinetic = 0.0;
        for (body, m) in BODIES.iter().zip(model.body_mass) {
            let j = body.jacobian(&q, params.l_l, &params.l_p);
            expected += j.transpose() * j * m;
            let v = fd_velocity(body, &q, &qd, &params);
            kinetic += 0.5 * m * v.norm_squared();
        }
        for k in 0..3 {
            expected[(ITHETA + k, ITHETA + k)] += params.i_l;
            kinetic += 0.5 * params.i_l * qd[ITHETA + k].powi(2);
        }
        let (m, _) = model.mass_and_bias(&q, &qd);
        assert!(max_abs(m.iter(), expected.iter()) < 1e-12);
        assert!((model.kinetic_energy(&q, &qd) - kinetic).abs() < 1e-8 * kinetic);
    }
}

#[test]
fn reduced_model_equals_full_model_with_massless_payloads() {
    let params = PlantParams::default();
    let massless = ChainModel::new(&params, [0.0; 3]);
    let mut rng = Rng(3);
    for _ in 0..500 {
        let (q, qd) = (rng.q(), rng.qd());
        let (m, b) = massless.mass_and_bias(&q, &qd);
        let (m5, b5) = reduced(&params, &Q5::from_fn(|i, _| q[i]), &Q5::from_fn(|i, _| qd[i]));
        assert!(max_abs(m.fixed_view::<5, 5>(0, 0).iter(), m5.iter()) < 1e-12);
        assert!(max_abs(b.fixed_rows::<5>(0).iter(), b5.iter()) < 1e-12);
        // With empty hooks the chain does not couple to β at all.
        assert!(m.fixed_view::<5, 3>(0, IBETA).iter().all(|v| *v == 0.0));
    }
}

#[test]
fn hover_thrusts_hold_the_chain_still() {
    let params = PlantParams::default();
    let model = ChainModel::new(&params, params.m_p);
    let mut rng = Rng(5);
    for _ in 0..100 {
        let mut q = rng.q();
        for j in 0..3 {
            q[IBETA + j] = 0.0; // payloads hang plumb at rest
        }
        let qd = Q::zeros();
        let (_, g) = model.mass_and_bias(&q, &qd);
        // Q(f) is linear in f at θ_i = 0: build its z and Θ rows and solve Q = G.
        let att = [0.0; 4];
        let col = |i: usize| {
            let mut f = [0.0; 4];
            f[i] = 1.0;
            model.thrust_force(&q, &f, &att)
        };
        let a = Matrix4::from_fn(|r, c| col(c)[1 + r]);
        let rhs = Vector4::from_fn(|r, _| g[1 + r]);
        let f = a.lu().solve(&rhs).unwrap();
        let thrust = [f[0], f[1], f[2], f[3]];
        let qdd = model.accel(&q, &qd, &model.thrust_force(&q, &thrust, &att)).unwrap();
        assert!(qdd.amax() < 1e-12, "q̈ = {qdd}");
    }
    // At Θ = 0 the outer MAVs carry m_r + m_l/2 + m_p/2 (ERRATA §8's free-body check).
    let f1 = params.g * (params.m_r + params.m_l / 2.0 + params.m_p[0] / 2.0);
    let q = Q::from([0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (_, g) = model.mass_and_bias(&q, &Q::zeros());
    assert!((g[ITHETA] / params.l_l - f1).abs() < 1e-12);
}

#[test]
fn empty_hooks_are_not_degrees_of_freedom() {
    let params = PlantParams::default();
    let mut plant = Plant::new(params, swinging_state(), 1e-3);
    let mut s = *plant.state();
    s.q[IBETA + 1] = 0.0;
    s.qd[IBETA + 1] = 0.0;
    plant.set_state(s);
    for _ in 0..1000 {
        plant.step(&Actuation { thrust: [7.0; 4], torque: [0.0; 4], ..Default::default() }).unwrap();
    }
    assert_eq!(plant.state().q[IBETA + 1], 0.0);
    assert_eq!(plant.state().qd[IBETA + 1], 0.0);
}

#[test]
fn capture_conserves_momentum_and_loses_energy() {
    let params = PlantParams::default();
    let mut state = swinging_state();
    state.q.fixed_rows_mut::<3>(IBETA).fill(0.0);
    state.qd.fixed_rows_mut::<3>(IBETA).fill(0.0);
    let mut plant = Plant::new(params, state, 1e-3);
    let momentum = |p: &Plant| -> Vector2<f64> {
        let s = p.state();
        BODIES
            .iter()
            .zip(p.model().body_mass)
            .map(|(b, m)| b.velocity(&s.q, &s.qd, params.l_l, &params.l_p) * m)
            .sum()
    };
    let v_obj = Vector2::new(-0.2, 0.1);
    let before = momentum(&plant) + v_obj * 0.3;
    let hook_at = plant.hook_position(1);
    // The object's energy before: its kinetic energy and its potential energy at the hook.
    let e_before = plant.energy() + 0.5 * 0.3 * v_obj.norm_squared() + 0.3 * params.g * hook_at.y;
    plant.capture(1, 0.3, v_obj);
    assert!(plant.model().loaded(1));
    assert!((momentum(&plant) - before).norm() < 1e-12);
    assert!(plant.energy() < e_before, "a plastic capture dissipates");
    assert!((plant.hook_position(1) - hook_at).norm() < 1e-15, "capture moves nothing");
    // Release: no impulse on the chain; the hook is empty and plumb again.
    let qd = plant.state().qd;
    plant.release(1);
    assert!(!plant.model().loaded(1));
    assert_eq!(plant.state().qd.fixed_rows::<5>(0), qd.fixed_rows::<5>(0));
    assert_eq!(plant.state().q[IBETA + 1], 0.0);
}

#[test]
fn the_step_refuses_non_finite_inputs_and_keeps_its_state() {
    let mut plant = Plant::new(PlantParams::default(), swinging_state(), 1e-3);
    let before = *plant.state();
    let bad = Actuation { thrust: [f64::NAN, 0.0, 0.0, 0.0], torque: [0.0; 4], ..Default::default() };
    assert!(plant.step(&bad).is_err());
    assert_eq!(*plant.state(), before);
    assert_eq!(plant.steps(), 0);
}

#[test]
fn all_positions_at_once_are_each_bodys_position_bit_for_bit() {
    let params = PlantParams::default();
    let mut rng = Rng(3);
    for _ in 0..100 {
        let q = rng.q();
        let all = mluas_sim::geometry::positions(&q, params.l_l, &params.l_p);
        for (body, p) in BODIES.iter().zip(all) {
            assert_eq!(p, body.position(&q, params.l_l, &params.l_p));
        }
    }
}

/// Textbook RK4 of the plant's own right-hand side (fresh sines and cosines at every stage).
fn rk4_reference(plant: &Plant, s: &PlantState, u: &Actuation) -> PlantState {
    let h = plant.dt();
    let add = |a: &PlantState, k: &PlantState, c: f64| PlantState {
        q: a.q + k.q * c,
        qd: a.qd + k.qd * c,
        attitude: core::array::from_fn(|i| a.attitude[i] + c * k.attitude[i]),
        attitude_rate: core::array::from_fn(|i| a.attitude_rate[i] + c * k.attitude_rate[i]),
    };
    let f = |x: &PlantState| plant.derivative(x, u).unwrap();
    let k1 = f(s);
    let k2 = f(&add(s, &k1, 0.5 * h));
    let k3 = f(&add(s, &k2, 0.5 * h));
    let k4 = f(&add(s, &k3, h));
    add(&add(&add(&add(s, &k1, h / 6.0), &k2, h / 3.0), &k3, h / 3.0), &k4, h / 6.0)
}

#[test]
fn the_step_shares_its_trigonometry_without_changing_the_integration() {
    let params = PlantParams::default();
    // Fast and slow rotations: MAV 4 spins at 60 rad/s, past the angle step the series take.
    let mut state = swinging_state();
    state.attitude_rate[3] = 60.0;
    let mut plant = loaded_plant(params, state, 1e-3);
    let u = Actuation {
        thrust: [8.0, 9.0, 9.5, 8.5],
        torque: [0.02, -0.01, 0.0, 0.03],
        air: Vector2::new(-4.0, 1.0),
    };
    let (mut worst_step, mut worst_position) = (0.0f64, 0.0f64);
    for _ in 0..1000 {
        let s = *plant.state();
        let want = rk4_reference(&plant, &s, &u);
        plant.step(&u).unwrap();
        let got = plant.state();
        let diff = (got.q - want.q).amax().max((got.qd - want.qd).amax());
        worst_step = worst_step.max(diff / want.qd.amax().max(1.0));
        let at = plant.positions();
        for (body, p) in BODIES.iter().zip(at) {
            worst_position = worst_position.max((p - body.position(&got.q, params.l_l, &params.l_p)).amax());
        }
    }
    assert!(worst_step < 1e-12, "a step differs from RK4 by {worst_step:e}");
    // The positions come from the rotated sines and cosines, re-evaluated every TRIG_ANCHOR steps.
    assert!(worst_position < 1e-13, "positions differ by {worst_position:e} m");
}
