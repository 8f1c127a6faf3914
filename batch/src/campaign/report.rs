//! A campaign's report: per controller, how often the swoop succeeds (completed, every object picked)
//! with a 95 % Wilson interval, quantiles of the error metrics over the successful runs, and the
//! failure causes counted.

use std::collections::BTreeMap;
use std::fmt::Write;

use super::figures::{by_controller, numeric, tally};
use super::rows::Row;
use super::rows::success;

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, n, p) = (1.959_963_984_540_054, n as f64, k as f64 / n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The q-quantile of sorted `v` (linear between order statistics).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let x = q * (v.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
}

/// A failure's cause without its numbers (`diverged: |e_theta3| exceeds`), so alike failures count
/// together.
fn cause(r: &Row) -> String {
    let words: Vec<&str> = r
        .exit_reason
        .split_whitespace()
        .filter(|w| !w.chars().next().is_some_and(|c| c.is_ascii_digit() || c == '-' || c == '='))
        .collect();
    if words.is_empty() { r.exit.clone() } else { format!("{}: {}", r.exit, words.join(" ")) }
}

/// The report, as Markdown, with the figures (files next to it).
pub fn markdown(paths: &[String], rows: &[&Row], figures: &[String]) -> String {
    let mut md = String::from("# Campaign report\n\n");
    let _ = writeln!(
        md,
        "{} runs; varied: {}.\n",
        rows.len(),
        if paths.is_empty() { "nothing".into() } else { paths.join(", ") }
    );
    let by = by_controller(rows);
    md.push_str("| controller | runs | success | 95 % interval |\n|---|---|---|---|\n");
    for (c, rs) in &by {
        let k = rs.iter().filter(|r| success(r)).count();
        let (lo, hi) = wilson(k, rs.len());
        let _ = writeln!(
            md,
            "| {c} | {} | {:.1} % | {:.1}–{:.1} % |",
            rs.len(),
            100.0 * k as f64 / rs.len() as f64,
            100.0 * lo,
            100.0 * hi
        );
    }
    grid_table(&mut md, paths, rows, &by);
    md.push_str("\nOver the successful runs: quantiles p5 / p50 / p95.\n\n");
    md.push_str("| controller | max \\|e_z\\| after 1st pick (m) | swoop RMS e_z (m) | max payload swing (deg) |\n|---|---|---|---|\n");
    for (c, rs) in &by {
        let ok: Vec<&&Row> = rs.iter().filter(|r| success(r)).collect();
        let q = |f: fn(&Row) -> f64| {
            let mut v: Vec<f64> = ok.iter().map(|r| f(r)).collect();
            v.sort_by(f64::total_cmp);
            format!("{:.4} / {:.4} / {:.4}", quantile(&v, 0.05), quantile(&v, 0.5), quantile(&v, 0.95))
        };
        let _ = writeln!(
            md,
            "| {c} | {} | {} | {} |",
            q(|r| r.max_z_error_after_first_pick),
            q(|r| r.swoop_rms_z),
            q(|r| r.max_payload_swing.to_degrees())
        );
    }
    failure_table(&mut md, &by);
    if !figures.is_empty() {
        md.push_str("\n## Figures\n\n");
        for f in figures {
            let _ = writeln!(md, "![{f}]({f})\n");
        }
    }
    md
}

/// Success by grid cell, when the first two numeric parameters are grid levels.
fn grid_table(md: &mut String, paths: &[String], rows: &[&Row], by: &BTreeMap<&str, Vec<&Row>>) {
    let axes = numeric(paths, rows);
    let [x, y, ..] = axes.as_slice() else { return };
    if !(x.levels && y.levels) {
        return;
    }
    let _ = writeln!(
        md,
        "\nSuccess by grid cell: successes / runs, {} down, {} across.",
        x.name.replace('|', "\\|"),
        y.name.replace('|', "\\|")
    );
    for (c, rs) in by {
        let _ = write!(md, "\n| {c} |");
        for v in &y.centres {
            let _ = write!(md, " {v} |");
        }
        let _ = writeln!(md, "\n|---|{}", "---|".repeat(y.len()));
        for (v, cells) in x.centres.iter().zip(tally(rs, x, Some(y))) {
            let _ = write!(md, "| {v} |");
            for (k, n) in cells {
                let _ = if n == 0 { write!(md, " – |") } else { write!(md, " {k}/{n} |") };
            }
            md.push('\n');
        }
    }
}

/// Failures by cause, per controller.
fn failure_table(md: &mut String, by: &BTreeMap<&str, Vec<&Row>>) {
    md.push_str("\nFailures by cause.\n\n| controller | cause | runs |\n|---|---|---|\n");
    for (c, rs) in by {
        let mut causes: BTreeMap<String, usize> = BTreeMap::new();
        for r in rs.iter().filter(|r| !success(r)) {
            *causes
                .entry(match r.exit.as_str() {
                    "completed" if r.misses > 0 => "completed with a miss".into(),
                    "completed" => "completed, an object never swooped for (intercept aborted)".into(),
                    _ => cause(r),
                })
                .or_default() += 1;
        }
        for (why, n) in causes {
            let _ = writeln!(md, "| {c} | {} | {n} |", why.replace('|', "\\|"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wilson_interval_and_quantiles_match_their_formulas() {
        // 8 of 10: the textbook interval 0.490–0.943.
        let (lo, hi) = wilson(8, 10);
        assert!((lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!((quantile(&v, 0.0), quantile(&v, 0.5), quantile(&v, 1.0)), (1.0, 3.0, 5.0));
        assert_eq!(quantile(&v, 0.125), 1.5);
    }

    #[test]
    fn a_two_parameter_grid_is_tabled_cell_by_cell_and_an_unpicked_object_is_no_success() {
        let paths = ["v".to_string(), "d".to_string()];
        let row = |i: u64, v: f64, d: f64, unpicked: u64| {
            let values = [("v".to_string(), v.into()), ("d".to_string(), d.into())].into();
            Row { exit: "completed".into(), unpicked, ..Row::invalid(i, 0, values, "aismc", String::new()) }
        };
        let rows = [row(0, -1.0, 0.0, 0), row(1, -1.0, 0.0, 3), row(2, 0.5, 0.0, 0), row(3, 0.5, 2.0, 1)];
        let refs: Vec<&Row> = rows.iter().collect();
        let md = markdown(&paths, &refs, &[]);
        assert!(
            md.contains("| aismc | 0 | 2 |\n|---|---|---|\n| -1 | 1/2 | – |\n| 0.5 | 1/1 | 0/1 |"),
            "{md}"
        );
        assert!(md.contains("| aismc | 4 | 50.0 % |"), "{md}");
        assert!(md.contains("an object never swooped for"), "{md}");
    }
}
