//! A campaign's figures: the success probability against each numeric varied parameter (per
//! controller, in ten bins), a heat map of it over the first two, and the histogram of max |e_z|
//! after the first pick over the successful runs.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::*;

use super::report::success;
use super::rows::Row;
use crate::plots::{COLOURS, register_font};

const BINS: usize = 10;

/// A parameter's value in a row, when it is a number.
fn number(r: &Row, column: &str) -> Option<f64> {
    r.values.get(column).and_then(serde_json::Value::as_f64)
}

/// The numeric varied parameters (every row has a number there) and their ranges.
fn numeric(columns: &[String], rows: &[&Row]) -> Vec<(String, f64, f64)> {
    columns
        .iter()
        .filter_map(|c| {
            let v: Option<Vec<f64>> = rows.iter().map(|r| number(r, c)).collect();
            let v = v.filter(|v| !v.is_empty())?;
            let (lo, hi) =
                v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            (hi > lo).then(|| (c.clone(), lo, hi))
        })
        .collect()
}

fn bin(x: f64, lo: f64, hi: f64) -> usize {
    (((x - lo) / (hi - lo) * BINS as f64) as usize).min(BINS - 1)
}

fn by_controller<'a>(rows: &[&'a Row]) -> BTreeMap<&'a str, Vec<&'a Row>> {
    let mut by: BTreeMap<&str, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        by.entry(r.controller.as_str()).or_default().push(r);
    }
    by
}

/// File-name form of a column (`wind.mean_speed` → `wind_mean_speed`).
fn slug(c: &str) -> String {
    c.chars().map(|ch| if ch.is_ascii_alphanumeric() { ch } else { '_' }).collect()
}

/// Draws every figure into `dir`; the files written.
pub fn draw(dir: &Path, columns: &[String], rows: &[&Row]) -> anyhow::Result<Vec<String>> {
    register_font();
    let mut files = Vec::new();
    let params = numeric(columns, rows);
    let by = by_controller(rows);
    for (c, lo, hi) in &params {
        let file = format!("success_vs_{}.png", slug(c));
        let path = dir.join(&file);
        let root = BitMapBackend::new(&path, (900, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("success probability against {c}"), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(*lo..*hi, 0.0..1.05)?;
        chart.configure_mesh().x_desc(c.as_str()).y_desc("P(success)").draw()?;
        for (k, (controller, rs)) in by.iter().enumerate() {
            let mut n = [0usize; BINS];
            let mut ok = [0usize; BINS];
            for r in rs {
                if let Some(x) = number(r, c) {
                    let b = bin(x, *lo, *hi);
                    n[b] += 1;
                    ok[b] += usize::from(success(r));
                }
            }
            let width = (hi - lo) / BINS as f64;
            let points: Vec<(f64, f64)> = (0..BINS)
                .filter(|&b| n[b] > 0)
                .map(|b| (lo + (b as f64 + 0.5) * width, ok[b] as f64 / n[b] as f64))
                .collect();
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                .label(controller.to_uppercase())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2)));
            chart.draw_series(points.into_iter().map(|p| Circle::new(p, 4, colour.filled())))?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        root.present()?;
        files.push(file);
    }
    if let [(cx, x0, x1), (cy, y0, y1), ..] = params.as_slice() {
        for (controller, rs) in &by {
            let file = format!("heatmap_{controller}.png");
            let path = dir.join(&file);
            let root = BitMapBackend::new(&path, (700, 600)).into_drawing_area();
            root.fill(&WHITE)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(format!("{}: success probability", controller.to_uppercase()), ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(*x0..*x1, *y0..*y1)?;
            chart.configure_mesh().x_desc(cx.as_str()).y_desc(cy.as_str()).disable_mesh().draw()?;
            let mut n = [[0usize; BINS]; BINS];
            let mut ok = [[0usize; BINS]; BINS];
            for r in rs {
                if let (Some(x), Some(y)) = (number(r, cx), number(r, cy)) {
                    let (i, j) = (bin(x, *x0, *x1), bin(y, *y0, *y1));
                    n[i][j] += 1;
                    ok[i][j] += usize::from(success(r));
                }
            }
            let (wx, wy) = ((x1 - x0) / BINS as f64, (y1 - y0) / BINS as f64);
            chart.draw_series(
                (0..BINS).flat_map(|i| (0..BINS).map(move |j| (i, j))).filter(|&(i, j)| n[i][j] > 0).map(
                    |(i, j)| {
                        let p = ok[i][j] as f64 / n[i][j] as f64;
                        // Red (never) to green (always).
                        let colour = RGBColor((220.0 * (1.0 - p)) as u8, (170.0 * p) as u8 + 40, 60);
                        let (xa, ya) = (x0 + i as f64 * wx, y0 + j as f64 * wy);
                        Rectangle::new([(xa, ya), (xa + wx, ya + wy)], colour.filled())
                    },
                ),
            )?;
            root.present()?;
            files.push(file);
        }
    }
    let file = "hist_max_ez_after_pick.png".to_string();
    let ok: Vec<&Row> = rows.iter().copied().filter(|r| success(r)).collect();
    let top = ok.iter().map(|r| r.max_z_error_after_first_pick).fold(1e-3, f64::max) * 1.05;
    let path = dir.join(&file);
    let root = BitMapBackend::new(&path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut counts: BTreeMap<&str, [usize; 20]> = BTreeMap::new();
    for r in &ok {
        let b = ((r.max_z_error_after_first_pick / top * 20.0) as usize).min(19);
        counts.entry(r.controller.as_str()).or_insert([0; 20])[b] += 1;
    }
    let peak = counts.values().flat_map(|c| c.iter()).copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption("max |e_z| after the first pick, successful runs", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..top, 0..peak + 1)?;
    chart.configure_mesh().x_desc("max |e_z| [m]").y_desc("runs").draw()?;
    for (k, (controller, c)) in counts.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let w = top / 20.0;
        chart
            .draw_series((0..20).filter(|&b| c[b] > 0).map(|b| {
                Rectangle::new([(b as f64 * w, 0), ((b as f64 + 1.0) * w, c[b])], colour.mix(0.5).filled())
            }))?
            .label(controller.to_uppercase())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], colour.mix(0.5).filled()));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    files.push(file);
    Ok(files)
}
