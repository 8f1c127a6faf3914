//! Criterion benchmark: one closed-loop step (plant RK4 + AISMC + allocation + 4 attitude loops +
//! capture and limit checks) of the paper scenario, and the whole 100 s scenario at 1 kHz.

use criterion::{Criterion, criterion_group, criterion_main};
use mluas_sim::scenario::{RunLength, ScenarioConfig};
use mluas_sim::simulation::{Simulation, StepOutcome};

fn closed_loop(c: &mut Criterion) {
    let cfg = ScenarioConfig::default();
    let mut sim = Simulation::new(cfg.clone(), RunLength::fixed(1e9).unwrap()).unwrap();
    c.bench_function("closed_loop_step_aismc", |b| {
        b.iter(|| {
            sim.step(&mut |_| {});
        });
    });
    let mut group = c.benchmark_group("scenario");
    group.sample_size(10);
    group.bench_function("paper_scenario_100s_1khz", |b| {
        b.iter(|| {
            let mut sim = Simulation::new(cfg.clone(), RunLength::fixed(100.0).unwrap()).unwrap();
            while sim.step(&mut |_| {}) == StepOutcome::Stepped {}
            sim.plant().steps()
        });
    });
    group.finish();
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
