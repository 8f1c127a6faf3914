//! A campaign's figures: the success probability against each numeric varied parameter (per
//! controller, in ten bins), a heat map of it over the first two (each cell's successes and runs
//! written in it, a colour bar with its scale), and the histogram of max |e_z| after the first pick
//! over the successful runs. Every axis names its parameter with its unit, and every caption the
//! number of runs it counts.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::*;

use super::rows::{Row, success};
use crate::plots::{COLOURS, register_font};

const BINS: usize = 10;

/// A parameter's value in a row, when it is a number.
fn number(r: &Row, column: &str) -> Option<f64> {
    r.values.get(column).and_then(serde_json::Value::as_f64)
}

/// How a numeric parameter's values fall into cells: one per value when it takes at most
/// [`BINS`] values (a grid), else [`BINS`] equal bins over its range.
pub(super) struct Axis {
    /// The parameter's column.
    pub name: String,
    /// The column with its unit, for an axis: `wind.mean_speed [m/s]`.
    pub label: String,
    /// The cells' edges, increasing (one more than the cells).
    pub edges: Vec<f64>,
    /// The value each cell stands for (a grid's value, a bin's centre).
    pub centres: Vec<f64>,
    /// Whether each cell is one value.
    pub levels: bool,
}

impl Axis {
    /// The axis of `values` (at least two different), finite.
    fn of(name: &str, values: &[f64]) -> Self {
        let mut levels = values.to_vec();
        levels.sort_by(f64::total_cmp);
        levels.dedup();
        let (lo, hi) = (levels[0], levels[levels.len() - 1]);
        let one_each = levels.len() <= BINS;
        let (edges, centres) = if one_each {
            // Between two values, half-way; the ends as far out as the nearest gap's half.
            let gap = |a: usize, b: usize| 0.5 * (levels[b] - levels[a]);
            let n = levels.len();
            let mut edges = vec![lo - gap(0, 1)];
            edges.extend(levels.windows(2).map(|w| 0.5 * (w[0] + w[1])));
            edges.push(hi + gap(n - 2, n - 1));
            (edges, levels)
        } else {
            let w = (hi - lo) / BINS as f64;
            let edges = (0..=BINS).map(|b| lo + w * b as f64).collect();
            (edges, (0..BINS).map(|b| lo + w * (b as f64 + 0.5)).collect())
        };
        Self { name: name.to_string(), label: name.to_string(), edges, centres, levels: one_each }
    }

    /// The number of cells.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// The cell of `x`.
    pub fn cell(&self, x: f64) -> usize {
        self.edges[1..self.len()].iter().take_while(|&&e| x >= e).count()
    }

    /// The axis's range, from the first edge to the last.
    fn range(&self) -> std::ops::Range<f64> {
        self.edges[0]..self.edges[self.len()]
    }
}

/// The numeric varied parameters (every row has a finite number there, not all the same), as axes.
pub(super) fn numeric(columns: &[String], rows: &[&Row]) -> Vec<Axis> {
    columns
        .iter()
        .filter_map(|c| {
            let v: Option<Vec<f64>> = rows.iter().map(|r| number(r, c).filter(|x| x.is_finite())).collect();
            let v = v.filter(|v| v.iter().any(|&x| x != v[0]))?;
            Some(Axis::of(c, &v))
        })
        .collect()
}

/// The successes and runs in each cell of `x` × `y` (`y` of one cell when `None`).
pub(super) fn tally(rows: &[&Row], x: &Axis, y: Option<&Axis>) -> Vec<Vec<(usize, usize)>> {
    let ny = y.map_or(1, Axis::len);
    let mut t = vec![vec![(0, 0); ny]; x.len()];
    for r in rows {
        let Some(i) = number(r, &x.name).map(|v| x.cell(v)) else { continue };
        let j = match y {
            Some(y) => match number(r, &y.name) {
                Some(v) => y.cell(v),
                None => continue,
            },
            None => 0,
        };
        t[i][j].0 += usize::from(success(r));
        t[i][j].1 += 1;
    }
    t
}

pub(super) fn by_controller<'a>(rows: &[&'a Row]) -> BTreeMap<&'a str, Vec<&'a Row>> {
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

/// Draws every figure into `dir`, each column's axis with its unit from `units`; the files written.
pub fn draw(
    dir: &Path,
    columns: &[String],
    units: &BTreeMap<String, &str>,
    rows: &[&Row],
) -> anyhow::Result<Vec<String>> {
    register_font();
    let mut params = numeric(columns, rows);
    for a in &mut params {
        if let Some(unit) = units.get(&a.name) {
            a.label = format!("{} [{unit}]", a.name);
        }
    }
    let by = by_controller(rows);
    let mut files = Vec::new();
    for axis in &params {
        files.push(success_curve(dir, axis, &by)?);
    }
    if let [ax, ay, ..] = params.as_slice() {
        for (controller, rs) in &by {
            files.push(heat_map(dir, controller, rs, ax, ay)?);
        }
    }
    files.push(error_histogram(dir, rows)?);
    Ok(files)
}

/// The success probability against parameter `axis`, one curve per controller.
fn success_curve(dir: &Path, axis: &Axis, by: &BTreeMap<&str, Vec<&Row>>) -> anyhow::Result<String> {
    let c = &axis.name;
    let file = format!("success_vs_{}.png", slug(c));
    let path = dir.join(&file);
    let root = BitMapBackend::new(&path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let runs = by.values().map(Vec::len).map(|n| n.to_string()).collect::<Vec<_>>().join(" + ");
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("success probability against {c} ({runs} runs)"), ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(axis.range(), 0.0..1.05)?;
    chart.configure_mesh().x_desc(axis.label.as_str()).y_desc("P(success)").draw()?;
    for (k, (controller, rs)) in by.iter().enumerate() {
        let points: Vec<(f64, f64)> = tally(rs, axis, None)
            .iter()
            .zip(&axis.centres)
            .filter(|(t, _)| t[0].1 > 0)
            .map(|(t, &x)| (x, t[0].0 as f64 / t[0].1 as f64))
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
    Ok(file)
}

/// The heat map's colour of success probability `p`: red (never) to green (always).
fn success_colour(p: f64) -> RGBColor {
    RGBColor((220.0 * (1.0 - p)) as u8, (170.0 * p) as u8 + 40, 60)
}

/// Controller `controller`'s success probability over parameters `ax` × `ay`, cell by cell, each
/// cell's successes/runs written in it, with a colour bar.
fn heat_map(dir: &Path, controller: &str, rs: &[&Row], ax: &Axis, ay: &Axis) -> anyhow::Result<String> {
    let file = format!("heatmap_{controller}.png");
    let path = dir.join(&file);
    let root = BitMapBackend::new(&path, (820, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, bar) = root.split_horizontally(700);
    let caption = format!("{}: success probability ({} runs)", controller.to_uppercase(), rs.len());
    let mut chart = ChartBuilder::on(&plot)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(ax.range(), ay.range())?;
    chart.configure_mesh().x_desc(ax.label.as_str()).y_desc(ay.label.as_str()).disable_mesh().draw()?;
    let t = tally(rs, ax, Some(ay));
    let cells: Vec<(usize, usize)> = (0..ax.len())
        .flat_map(|i| (0..ay.len()).map(move |j| (i, j)))
        .filter(|&(i, j)| t[i][j].1 > 0)
        .collect();
    chart.draw_series(cells.iter().map(|&(i, j)| {
        let p = t[i][j].0 as f64 / t[i][j].1 as f64;
        Rectangle::new(
            [(ax.edges[i], ay.edges[j]), (ax.edges[i + 1], ay.edges[j + 1])],
            success_colour(p).filled(),
        )
    }))?;
    chart.draw_series(cells.iter().map(|&(i, j)| {
        let centre = (0.5 * (ax.edges[i] + ax.edges[i + 1]), 0.5 * (ay.edges[j] + ay.edges[j + 1]));
        let style = ("sans-serif", 13).into_font().color(&WHITE).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        Text::new(format!("{}/{}", t[i][j].0, t[i][j].1), centre, style)
    }))?;
    // The colour bar: P(success) from 0 to 1.
    let mut scale = ChartBuilder::on(&bar)
        .margin_top(44)
        .margin_bottom(52)
        .margin_right(30)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    scale
        .configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .y_desc("P(success)")
        .y_labels(6)
        .y_label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    scale.draw_series((0..100).map(|k| {
        let (lo, hi) = (k as f64 / 100.0, (k + 1) as f64 / 100.0);
        Rectangle::new([(0.0, lo), (1.0, hi)], success_colour(0.5 * (lo + hi)).filled())
    }))?;
    root.present()?;
    Ok(file)
}

/// The largest |e_z| after the first pick of the successful runs, per controller.
fn error_histogram(dir: &Path, rows: &[&Row]) -> anyhow::Result<String> {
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
        .caption(
            format!("max |e_z| after the first pick, the {} successful runs", ok.len()),
            ("sans-serif", 20),
        )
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
    Ok(file)
}
