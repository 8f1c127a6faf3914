//! The side view of a run as an RGB image (an environment's `render_mode="rgb_array"`): the
//! chain, its MAVs tilted with their thrust, the payloads, the objects and the reference, in a
//! window that follows the chain. Drawn with tiny-skia.

use mluas_sim::geometry::{FIRST_PAYLOAD, Point};
use mluas_sim::simulation::Simulation;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

/// Width of the window, m.
const SPAN: f64 = 8.0;
/// Largest image side accepted, px.
pub const MAX_SIDE: u32 = 4096;

/// The side view of `sim` now, `width` × `height` px, as rows of RGB bytes (why not, if the size
/// is refused).
pub fn side_view(sim: &Simulation, width: u32, height: u32) -> Result<Vec<u8>, String> {
    if !(16..=MAX_SIDE).contains(&width) || !(16..=MAX_SIDE).contains(&height) {
        return Err(format!("must each be 16 to {MAX_SIDE} px (got {width} × {height})"));
    }
    let mut pixmap = Pixmap::new(width, height).ok_or("no memory for the image")?;
    pixmap.fill(Color::from_rgba8(246, 247, 249, 255));
    let at = sim.plant().positions();
    let s = sim.plant().state();
    let centre = Point::new(s.q[0], s.q[1]);
    let view = View::new(centre, width, height);
    grid(&mut pixmap, &view);
    let ground = view.px(Point::new(centre.x, 0.0)).1;
    if ground < height as f32 {
        let mut p = PathBuilder::new();
        p.push_rect(
            tiny_skia::Rect::from_xywh(0.0, ground, width as f32, height as f32 - ground).ok_or("ground")?,
        );
        fill(&mut pixmap, p, (214, 204, 186));
    }
    let r = sim.tick_reference();
    let cross = view.px(Point::new(r.q[0], r.q[1]));
    let mut p = PathBuilder::new();
    p.move_to(cross.0 - 6.0, cross.1);
    p.line_to(cross.0 + 6.0, cross.1);
    p.move_to(cross.0, cross.1 - 6.0);
    p.line_to(cross.0, cross.1 + 6.0);
    stroke(&mut pixmap, p, (40, 160, 90), 2.0);
    for (o, waiting) in sim.objects().iter().zip(sim.waiting()) {
        let (x, y) = view.px(*o);
        let colour = if waiting { (200, 120, 30) } else { (170, 170, 170) };
        let mut p = PathBuilder::new();
        let half = (0.08 * view.scale).max(3.0) as f32;
        if let Some(rect) = tiny_skia::Rect::from_xywh(x - half, y - 2.0 * half, 2.0 * half, 2.0 * half) {
            p.push_rect(rect);
            fill(&mut pixmap, p, colour);
        }
    }
    let mut links = PathBuilder::new();
    links.move_to(view.px(at[0]).0, view.px(at[0]).1);
    for rotor in &at[1..4] {
        let (x, y) = view.px(*rotor);
        links.line_to(x, y);
    }
    for j in 0..3 {
        let (a, b) = (view.px(at[4 + j]), view.px(at[FIRST_PAYLOAD + j]));
        links.move_to(a.0, a.1);
        links.line_to(b.0, b.1);
    }
    stroke(&mut pixmap, links, (60, 70, 90), 3.0);
    let loads = sim.plant().model().loads;
    for j in 0..3 {
        let (x, y) = view.px(at[FIRST_PAYLOAD + j]);
        let colour = if loads[j] > 0.0 { (200, 120, 30) } else { (90, 100, 120) };
        disc(&mut pixmap, (x, y), 5.0, colour);
    }
    let f_max = sim.config().allocation.f_max;
    for (i, (rotor, f)) in at[..4].iter().zip(sim.delivered_thrust()).enumerate() {
        let theta = s.attitude[i];
        let (x, y) = view.px(*rotor);
        // Thrust along (sin θ, cos θ) in (x, z); the image's y grows downwards.
        let (dx, dy) = (theta.sin() as f32, -theta.cos() as f32);
        let arm = 0.18 * view.scale as f32;
        let mut bar = PathBuilder::new();
        bar.move_to(x + dy * arm, y - dx * arm);
        bar.line_to(x - dy * arm, y + dx * arm);
        stroke(&mut pixmap, bar, (30, 90, 200), 4.0);
        let length = (f / f_max) as f32 * 0.6 * view.scale as f32;
        let mut arrow = PathBuilder::new();
        arrow.move_to(x, y);
        arrow.line_to(x + dx * length, y + dy * length);
        stroke(&mut pixmap, arrow, (220, 60, 60), 2.0);
    }
    Ok(pixmap.data().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect())
}

/// Metres to pixels: the window centred on the chain.
struct View {
    centre: Point,
    scale: f64,
    width: f64,
    height: f64,
}

impl View {
    /// Centred on `centre`, or with the ground 0.8 m above the bottom edge while the chain is
    /// low enough for both to show.
    fn new(centre: Point, width: u32, height: u32) -> Self {
        let (width, height) = (f64::from(width), f64::from(height));
        let scale = width / SPAN;
        let half = 0.5 * height / scale;
        let y = if centre.y < 2.0 * half - 1.8 { half - 0.8 } else { centre.y };
        let centre = Point::new(centre.x, y);
        Self { centre, scale, width, height }
    }

    /// The metre lines in the window: (x in px, y in px) of each whole metre.
    fn metres(&self) -> (impl Iterator<Item = f32> + '_, impl Iterator<Item = f32> + '_) {
        let (half_w, half_h) = (0.5 * self.width / self.scale, 0.5 * self.height / self.scale);
        let (x0, z0) = ((self.centre.x - half_w).ceil(), (self.centre.y - half_h).ceil());
        let xs = (0..=(2.0 * half_w) as usize).map(move |k| self.px(Point::new(x0 + k as f64, 0.0)).0);
        let zs = (0..=(2.0 * half_h) as usize).map(move |k| self.px(Point::new(0.0, z0 + k as f64)).1);
        (xs, zs)
    }

    #[allow(clippy::cast_possible_truncation)]
    fn px(&self, p: Point) -> (f32, f32) {
        let x = 0.5 * self.width + (p.x - self.centre.x) * self.scale;
        let y = 0.5 * self.height - (p.y - self.centre.y) * self.scale;
        (x as f32, y as f32)
    }
}

/// Faint lines every metre: the chain's motion shows against them.
fn grid(pixmap: &mut Pixmap, view: &View) {
    let (w, h) = (view.width as f32, view.height as f32);
    let mut p = PathBuilder::new();
    let (xs, zs) = view.metres();
    for x in xs {
        p.move_to(x, 0.0);
        p.line_to(x, h);
    }
    for y in zs {
        p.move_to(0.0, y);
        p.line_to(w, y);
    }
    stroke(pixmap, p, (228, 231, 236), 1.0);
}

fn paint(rgb: (u8, u8, u8)) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color_rgba8(rgb.0, rgb.1, rgb.2, 255);
    paint.anti_alias = true;
    paint
}

fn stroke(pixmap: &mut Pixmap, path: PathBuilder, rgb: (u8, u8, u8), width: f32) {
    if let Some(path) = path.finish() {
        let stroke = Stroke { width, ..Stroke::default() };
        pixmap.stroke_path(&path, &paint(rgb), &stroke, Transform::identity(), None);
    }
}

fn fill(pixmap: &mut Pixmap, path: PathBuilder, rgb: (u8, u8, u8)) {
    if let Some(path) = path.finish() {
        pixmap.fill_path(&path, &paint(rgb), FillRule::Winding, Transform::identity(), None);
    }
}

fn disc(pixmap: &mut Pixmap, (x, y): (f32, f32), r: f32, rgb: (u8, u8, u8)) {
    if let Some(path) = PathBuilder::from_circle(x, y, r) {
        pixmap.fill_path(&path, &paint(rgb), FillRule::Winding, Transform::identity(), None);
    }
}
