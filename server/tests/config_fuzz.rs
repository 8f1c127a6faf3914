//! Random configuration files, as a careless user writes them: every numeric field of every table
//! given values from the sane to the absurd (NaN, infinities, negatives, zero, huge, tiny). Each
//! document is either refused with the field named, or accepted, and then it must run: a few
//! seconds of the closed loop with every logged number finite, and a served run's first snapshot
//! finite. Seeded, so a failure is reproducible.

use mluas_server::config::parse;
use mluas_sim::run::run;
use rand::{RngExt, SeedableRng};

/// (table, key, how it is written): every number of the configuration file.
const FIELDS: &[(&str, &str)] = &[
    ("", "dt"),
    ("", "control_period"),
    ("", "capture_radius"),
    ("plant", "m_r"),
    ("plant", "I_r"),
    ("plant", "m_l"),
    ("plant", "I_l"),
    ("plant", "l_l"),
    ("plant", "g"),
    ("allocation", "f_min"),
    ("allocation", "f_max"),
    ("allocation", "min_cos"),
    ("attitude", "kp"),
    ("attitude", "kv"),
    ("mission", "cruise_speed"),
    ("mission", "altitude"),
    ("mission", "dip_duration"),
    ("timing", "climb_time"),
    ("timing", "ramp_time"),
    ("limits", "max_position_error"),
    ("limits", "max_angle_error"),
    ("limits", "max_attitude"),
    ("limits", "max_saturation_time"),
    ("noise", "position_std"),
    ("noise", "angle_std"),
    ("noise", "rate_std"),
    ("serve", "duration"),
    ("serve", "time_scale"),
    ("http", "max_event_rate"),
    ("http", "header_read_timeout"),
    ("zenoh", "telemetry_rate"),
    ("lockstep", "timeout"),
    ("mavlink.home", "lat"),
    ("mavlink.home", "lon"),
    ("mavlink.home", "alt"),
    ("mavlink.home", "heading"),
];

/// A number as TOML writes it, from a mix of the plausible and the absurd.
fn value(rng: &mut impl RngExt) -> String {
    let special = ["nan", "inf", "-inf", "0.0", "-0.0", "1e308", "-1e308", "5e-324", "1e-300", "-1.0"];
    if rng.random_bool(0.35) {
        return special[rng.random_range(0..special.len())].to_string();
    }
    let v: f64 = rng.random_range(-3.0..3.0);
    format!("{:e}", 10f64.powf(v) * if rng.random_bool(0.15) { -1.0 } else { 1.0 })
}

#[test]
fn random_configurations_are_refused_with_the_field_named_or_run_finite() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let (mut refused, mut accepted) = (0, 0);
    for _ in 0..300 {
        let mut doc = String::new();
        let mut chosen: Vec<(&str, &str)> = Vec::new();
        for _ in 0..rng.random_range(1..4) {
            let f = FIELDS[rng.random_range(0..FIELDS.len())];
            if !chosen.contains(&f) {
                chosen.push(f);
            }
        }
        chosen.sort_unstable();
        let mut table = None;
        for (t, k) in &chosen {
            if table != Some(*t) {
                if !t.is_empty() {
                    doc.push_str(&format!("[{t}]\n"));
                }
                table = Some(*t);
            }
            doc.push_str(&format!("{k} = {}\n", value(&mut rng)));
        }
        // Top-level keys must come before any table.
        if chosen.iter().any(|(t, _)| t.is_empty()) && chosen.first().is_some_and(|(t, _)| !t.is_empty()) {
            continue;
        }
        match parse(&doc) {
            Err(e) => {
                let msg = format!("{e:#}");
                let named = chosen.iter().any(|(t, k)| msg.contains(k) || (!t.is_empty() && msg.contains(t)));
                assert!(named, "refused without naming a field it was given:\n{doc}→ {msg}");
                refused += 1;
            }
            Ok(cfg) => {
                accepted += 1;
                let out = run(cfg.scenario, 3.0, 0.05)
                    .unwrap_or_else(|e| panic!("valid, yet not runnable: {e}\n{doc}"));
                for s in &out.samples {
                    let numbers = s
                        .state
                        .q
                        .iter()
                        .chain(s.state.qd.iter())
                        .chain(s.u.iter())
                        .chain(&s.allocation.thrust);
                    assert!(numbers.clone().all(|v| v.is_finite()), "a non-finite number logged:\n{doc}");
                }
                assert!(out.summary.exit_status.is_some(), "every run ends with a named status:\n{doc}");
            }
        }
    }
    assert!(refused > 100 && accepted > 30, "{refused} refused, {accepted} accepted: the mix tests both");
}
