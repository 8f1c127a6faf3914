use mluas_server::run::run;
use mluas_server::sim::scenario::ScenarioConfig;
fn main() {
    let mut cfg = ScenarioConfig::default();
    let args: Vec<String> = std::env::args().collect();
    for a in &args[1..] {
        match a.as_str() {
            "pd" => cfg.controller = mluas_server::sim::control::ControllerKind::Pd,
            "paperalloc" => cfg.allocation.kind = mluas_server::sim::allocation::AllocationKind::Paper,
            "printed" => cfg.aismc = mluas_server::sim::control::AismcConfig::printed(),
            "smooth" => cfg.mission.trajectory = mluas_server::sim::trajectory::TrajectoryKind::Smooth,
            x if x.starts_with("eta=") => {
                let v: Vec<f64> = x[4..].split(',').map(|t| t.parse().unwrap()).collect();
                cfg.aismc.eta0 = [v[0], v[1], v[2], v[3], v[4]];
            }
            x if x.starts_with("phi=") => {
                cfg.aismc.boundary_layer = [x[4..].parse().unwrap(); 5];
            }
            x if x.starts_with("lam=") => {
                cfg.aismc.lambda = [x[4..].parse().unwrap(); 5];
            }
            x if x.starts_with("fmax=") => {
                cfg.allocation.f_max = x[5..].parse().unwrap();
            }
            x if x.starts_with("fmin=") => {
                cfg.allocation.f_min = x[5..].parse().unwrap();
            }
            x if x.starts_with("alpha=") => {
                cfg.aismc.alpha = [x[6..].parse().unwrap(); 5];
            }
            _ => {}
        }
    }
    let out = run(cfg, 100.0, 0.01).unwrap();
    let s = &out.summary;
    println!("{}", serde_json::to_string(&s.exit_status).unwrap());
    println!("picks {}", serde_json::to_string(&s.picks).unwrap());
    println!("misses {}", serde_json::to_string(&s.misses).unwrap());
    for p in &s.phases {
        println!("{} {:.1}-{:.1} max {:?}", p.name, p.t_start, p.t_end, p.max);
    }
    println!(
        "swing {:?} ez_after {:.4} sat {:?} sing {} gains {:?} wall {:.3}",
        s.max_payload_swing,
        s.max_z_error_after_first_pick,
        s.saturated_steps,
        s.singular_allocations,
        s.final_gains,
        s.wall_time_s
    );
    let maxf = out.samples.iter().flat_map(|x| x.allocation.demand).fold(f64::MIN, f64::max);
    let minf = out.samples.iter().flat_map(|x| x.allocation.demand).fold(f64::MAX, f64::min);
    println!("demand range {minf:.2}..{maxf:.2}");
}
