//! Criterion benchmark: one RK4 step of the full 8-DOF plant with all three payloads attached.

use criterion::{Criterion, criterion_group, criterion_main};
use mluas_sim::geometry::Q;
use mluas_sim::params::PlantParams;
use mluas_sim::plant::{Actuation, Plant, PlantState};
use nalgebra::Vector2;

fn plant_step(c: &mut Criterion) {
    let params = PlantParams::default();
    let state = PlantState {
        q: Q::from([0.3, 7.0, 0.2, -0.1, 0.15, 0.1, -0.2, 0.05]),
        qd: Q::from([0.25, 0.1, 0.05, -0.02, 0.03, 0.2, -0.1, 0.1]),
        ..Default::default()
    };
    let mut plant = Plant::new(params, state, 1e-3);
    for j in 0..3 {
        plant.capture(j, params.m_p[j], Vector2::zeros());
    }
    let u =
        Actuation { thrust: [7.0, 7.5, 7.5, 7.0], torque: [0.01, -0.01, 0.0, 0.02], ..Default::default() };
    c.bench_function("plant_rk4_step_8dof_loaded", |b| {
        b.iter(|| {
            plant.set_state(std::hint::black_box(state));
            plant.step(std::hint::black_box(&u)).unwrap();
        });
    });
}

criterion_group!(benches, plant_step);
criterion_main!(benches);
