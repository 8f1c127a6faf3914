//! The `run` command end to end, as a user runs it: its files (summary.json, timeseries.csv, the
//! figures), their determinism and its refusals. The closed loop's physics is tested in
//! `sim/tests/closed_loop.rs`; here the same run is checked through the binary.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mluas-closed-loop-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `mluas-server run ARGS --out DIR` and returns the parsed summary.json.
fn run(name: &str, args: &[&str]) -> (PathBuf, Value) {
    let dir = out_dir(name);
    let out = Command::new(env!("CARGO_BIN_EXE_mluas-server"))
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (dir, summary)
}

fn phase<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["phases"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()
}

#[test]
fn the_run_command_writes_the_summary_the_timeseries_and_the_figures() {
    let (dir, s) = run("aismc", &[]);
    assert_eq!(s["exit_status"]["status"], "completed");
    assert_eq!(s["steps"], 100_000);
    let mut hooks: Vec<u64> =
        s["picks"].as_array().unwrap().iter().map(|p| p["hook"].as_u64().unwrap()).collect();
    hooks.sort_unstable();
    assert_eq!(hooks, [1, 2, 3]);
    assert!(s["misses"].as_array().unwrap().is_empty());
    let names: Vec<&str> =
        s["phases"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["reach", "swoop", "stabilise"]);
    for k in ["x", "z", "theta1", "theta2", "theta3"] {
        assert!(phase(&s, "stabilise")["rms"][k].is_number());
    }
    assert_eq!(s["max_payload_swing"].as_array().unwrap().len(), 3);
    assert!(s["max_z_error_after_first_pick"].as_f64().unwrap() < 0.02);
    assert!(s["wall_time_s"].as_f64().unwrap() > 0.0);
    for f in mluas_batch::plots::figure_files() {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 10_000, "{f}");
    }
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in
        ["t", "phase", "beta3", "e_z", "f4", "att2", "eta_theta3", "rho_x", "rho_theta2", "sigma_theta3"]
    {
        assert!(header.split(',').any(|c| c == col), "missing column {col}");
    }
    // 100 s at 100 Hz, plus the first and last rows.
    assert_eq!(csv.lines().count(), 1 + 10_001);
}

#[test]
fn the_pd_sag_shows_in_the_csv() {
    let (dir, s) = run("pd", &["--controller", "pd", "--no-plots"]);
    assert_eq!(s["exit_status"]["status"], "completed");
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|c| *c == "e_z").unwrap();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let ez: f64 = last[col].parse().unwrap();
    let predicted = -(0.3 + 0.3 + 0.4) * 9.81 / 25.02;
    assert!(ez < 0.0 && ((ez - predicted) / predicted).abs() < 0.005, "e_z = {ez}, predicted {predicted}");
    assert!(phase(&s, "stabilise")["rms"]["z"].as_f64().unwrap() > 0.38);
}

#[test]
fn the_printed_allocation_and_switching_end_diverged_through_the_command() {
    let (_, s) = run("paper-alloc", &["--allocation", "paper", "--no-plots"]);
    assert_eq!(s["exit_status"]["status"], "diverged", "{}", s["exit_status"]);
    assert!(s["exit_status"]["t"].as_f64().unwrap() < 0.7);
    assert!(!s["exit_status"]["reason"].as_str().unwrap().is_empty());
    let dir = out_dir("printed-config");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("printed.toml");
    std::fs::write(&cfg, "[aismc]\nswitching = \"sign\"\ndead_zone = false\n").unwrap();
    let (_, s) = run("printed", &["--config", cfg.to_str().unwrap(), "--no-plots"]);
    assert_eq!(s["exit_status"]["status"], "diverged", "{}", s["exit_status"]);
    // Chattering against the thrust limits (4771–6329 saturated steps per MAV measured).
    assert!(s["saturated_steps"].as_array().unwrap().iter().all(|n| n.as_u64().unwrap() > 4000));
}

#[test]
fn same_config_and_seed_give_bit_identical_timeseries() {
    let dir = out_dir("seeded-config");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = |seed: u64| {
        let p = dir.join(format!("noise-{seed}.toml"));
        std::fs::write(
            &p,
            format!("[noise]\nposition_std = 0.002\nangle_std = 0.002\nrate_std = 0.01\nseed = {seed}\n"),
        )
        .unwrap();
        p
    };
    let (a, b, c) = (cfg(7), cfg(7), cfg(8));
    let args = |p: &PathBuf| vec!["--config".to_string(), p.to_str().unwrap().to_string()];
    let read = |name: &str, p: &PathBuf| {
        let a = args(p);
        let (d, _) = run(name, &[a[0].as_str(), a[1].as_str(), "--no-plots", "--duration", "20"]);
        std::fs::read(d.join("timeseries.csv")).unwrap()
    };
    let (ra, rb, rc) = (read("seed7a", &a), read("seed7b", &b), read("seed8", &c));
    assert_eq!(ra, rb, "same seed, same bytes");
    assert_ne!(ra, rc, "the seed matters once noise is on");
}

#[test]
fn bad_configurations_are_refused_with_the_field_named() {
    let dir = out_dir("bad-config");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[mission]\ncruise_speed = -1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mluas-server"))
        .args(["run", "--config", cfg.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mission.cruise_speed"));
}
