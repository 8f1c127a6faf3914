//! Runs the paper scenario headless for a number of closed-loop steps and prints the final state:
//! a fixed workload for `valgrind --tool=callgrind`, whose instruction counts (unlike timings on a
//! shared machine) repeat exactly. `benchmarks/instructions.sh` runs it.
//!
//! `cargo run --release -p mluas-sim --example paper_steps -- [STEPS]` (default 100 000: the whole
//! 100 s scenario at 1 kHz).

use mluas_sim::scenario::{RunLength, ScenarioConfig};
use mluas_sim::simulation::{Simulation, StepOutcome};

fn main() {
    let steps: u64 = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 100_000,
        Some(Ok(n)) => n,
        Some(Err(e)) => {
            eprintln!("STEPS must be a whole number: {e}");
            std::process::exit(2);
        }
    };
    let mut sim = Simulation::new(ScenarioConfig::default(), RunLength::fixed(1e9).expect("a valid length"))
        .expect("the paper scenario is valid");
    let mut taken = 0;
    while taken < steps && sim.step(&mut |_| {}) == StepOutcome::Stepped {
        taken += 1;
    }
    println!("steps {taken}, q = {:?}", sim.plant().state().q.as_slice());
}
