//! PNG figures matching the paper's Figs 4–9, drawn with plotters from logged samples. One run
//! draws alone; `compare` draws several runs on the same axes, as the paper does. Phase boundaries
//! are the dashed vertical lines.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::FontStyle;

use mluas_sim::geometry::{IBETA, ITHETA};
use mluas_sim::simulation::Sample;

/// A run to draw: its legend label and its samples.
pub struct Series<'a> {
    /// Legend label, e.g. `AISMC`.
    pub label: &'a str,
    /// Logged samples.
    pub samples: &'a [Sample],
}

type Extract = fn(&Sample) -> f64;

/// One panel: a title, a y label, the curves of each run, and an optional reference curve.
struct Panel {
    title: &'static str,
    y_label: &'static str,
    value: Extract,
    reference: Option<Extract>,
}

/// A figure: file name and its panels, laid out in `cols` columns.
struct Figure {
    file: &'static str,
    title: &'static str,
    cols: usize,
    panels: Vec<Panel>,
}

fn panel(title: &'static str, y_label: &'static str, value: Extract, reference: Option<Extract>) -> Panel {
    Panel { title, y_label, value, reference }
}

fn figures() -> Vec<Figure> {
    vec![
        Figure {
            file: "fig4_translation.png",
            title: "Fig. 4: translational behaviour",
            cols: 2,
            panels: vec![
                panel("x", "m", |s| s.state.q[0], Some(|s| s.reference.q[0])),
                panel("z", "m", |s| s.state.q[1], Some(|s| s.reference.q[1])),
                panel("e_x", "m", |s| s.error[0], None),
                panel("e_z", "m", |s| s.error[1], None),
            ],
        },
        Figure {
            file: "fig5_links.png",
            title: "Fig. 5: link angles",
            cols: 1,
            panels: vec![
                panel("Θ1", "rad", |s| s.state.q[ITHETA], Some(|s| s.reference.q[2])),
                panel("Θ2", "rad", |s| s.state.q[ITHETA + 1], Some(|s| s.reference.q[3])),
                panel("Θ3", "rad", |s| s.state.q[ITHETA + 2], Some(|s| s.reference.q[4])),
            ],
        },
        Figure {
            file: "fig6_payloads.png",
            title: "Fig. 6: payload angles",
            cols: 1,
            panels: vec![
                panel("β1", "rad", |s| s.state.q[IBETA], None),
                panel("β2", "rad", |s| s.state.q[IBETA + 1], None),
                panel("β3", "rad", |s| s.state.q[IBETA + 2], None),
            ],
        },
        Figure {
            file: "fig7_translational_disturbances.png",
            title: "Fig. 7: translational disturbances ρ (ERRATA §7)",
            cols: 1,
            panels: vec![panel("ρ_x", "N", |s| s.rho[0], None), panel("ρ_z", "N", |s| s.rho[1], None)],
        },
        Figure {
            file: "fig8_rotational_disturbances.png",
            title: "Fig. 8: rotational disturbances ρ (ERRATA §7)",
            cols: 1,
            panels: vec![
                panel("ρ_Θ1", "N m", |s| s.rho[2], None),
                panel("ρ_Θ2", "N m", |s| s.rho[3], None),
                panel("ρ_Θ3", "N m", |s| s.rho[4], None),
            ],
        },
        Figure {
            file: "fig9_mavs.png",
            title: "Fig. 9: MAV attitudes θ_i and thrusts f_i",
            cols: 2,
            panels: vec![
                panel("θ1", "rad", |s| s.state.attitude[0], Some(|s| s.attitude_setpoint[0])),
                panel("f1", "N", |s| s.allocation.thrust[0], None),
                panel("θ2", "rad", |s| s.state.attitude[1], Some(|s| s.attitude_setpoint[1])),
                panel("f2", "N", |s| s.allocation.thrust[1], None),
                panel("θ3", "rad", |s| s.state.attitude[2], Some(|s| s.attitude_setpoint[2])),
                panel("f3", "N", |s| s.allocation.thrust[2], None),
                panel("θ4", "rad", |s| s.state.attitude[3], Some(|s| s.attitude_setpoint[3])),
                panel("f4", "N", |s| s.allocation.thrust[3], None),
            ],
        },
    ]
}

/// The file names [`draw_all`] writes.
pub fn figure_files() -> Vec<&'static str> {
    figures().iter().map(|f| f.file).collect()
}

/// The series colours, in order.
pub(crate) const COLOURS: [RGBColor; 4] =
    [RGBColor(0, 90, 200), RGBColor(220, 60, 30), RGBColor(0, 150, 70), RGBColor(150, 0, 150)];

/// Registers the bundled font (once) under `sans-serif`.
pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            unreachable!("the bundled DejaVu Sans is a valid TrueType font");
        }
    });
}

/// Draws every figure of `runs` into `dir`, with dashed lines at the times in `marks`.
pub fn draw_all(dir: &Path, runs: &[Series], marks: &[f64]) -> anyhow::Result<()> {
    register_font();
    for fig in figures() {
        draw(&dir.join(fig.file), &fig, runs, marks)?;
    }
    Ok(())
}

fn draw(path: &Path, fig: &Figure, runs: &[Series], marks: &[f64]) -> anyhow::Result<()> {
    let rows = fig.panels.len().div_ceil(fig.cols);
    let root = BitMapBackend::new(path, (1200, (260 * rows + 40) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(fig.title, ("sans-serif", 22))?;
    let areas = root.split_evenly((rows, fig.cols));
    let t_max = runs.iter().filter_map(|r| r.samples.last()).map(|s| s.t).fold(1e-3, f64::max);
    for (p, area) in fig.panels.iter().zip(areas) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for r in runs {
            for s in r.samples {
                for v in std::iter::once((p.value)(s)).chain(p.reference.map(|f| f(s))) {
                    if v.is_finite() {
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            (lo, hi) = (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.08).max(1e-6);
        let (lo, hi) = (lo - pad, hi + pad);
        let mut chart = ChartBuilder::on(&area)
            .caption(p.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..t_max, lo..hi)?;
        chart.configure_mesh().x_desc("t [s]").y_desc(p.y_label).light_line_style(WHITE.mix(0.0)).draw()?;
        for &m in marks {
            chart.draw_series(DashedLineSeries::new([(m, lo), (m, hi)], 6, 4, BLACK.stroke_width(1)))?;
        }
        if let (Some(reference), Some(first)) = (p.reference, runs.first()) {
            chart
                .draw_series(LineSeries::new(
                    first.samples.iter().map(|s| (s.t, reference(s))),
                    BLACK.mix(0.6).stroke_width(1),
                ))?
                .label("reference")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.6)));
        }
        for (k, r) in runs.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let points = r.samples.iter().map(|s| (s.t, (p.value)(s))).filter(|(_, v)| v.is_finite());
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
                .label(r.label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    root.present()?;
    Ok(())
}
