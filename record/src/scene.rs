//! The chain in 3-D, in Foxglove's well-known schemas, so that any viewer draws it without
//! configuration: the frame transforms (`/tf`), the MAVs' poses and the scene (`/scene`): links,
//! MAVs with their thrust arrows, pendulums and payloads, the objects waiting on the ground, the
//! reference as a ghost, and the planned swoop.
//!
//! Frame `world`: x along the flight direction, y to the left, z up, m (the chain flies in the x–z
//! plane, y = 0). MAV i's frame `mav{i}` is turned by its attitude θ_i about +y (clockwise-positive
//! seen from −y, eq 1, so the thrust along its z axis is [sin θ_i, cos θ_i]).

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose,
    PosesInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3, line_primitive,
};
use mluas_protocol::mission::ActiveMission;
use mluas_sim::geometry::{self, Point, Q};
use mluas_sim::params::PlantParams;
use mluas_sim::simulation::Sample;
use mluas_sim::wire::{Bodies, finite};

/// The root frame.
pub const WORLD: &str = "world";
/// The longest thrust arrow (a MAV at its thrust limit), m.
const ARROW_AT_LIMIT: f64 = 0.6;

const LINK: Color = rgba(0.20, 0.22, 0.25, 1.0);
const MAV: Color = rgba(0.12, 0.42, 0.80, 1.0);
const SATURATED: Color = rgba(0.85, 0.15, 0.12, 1.0);
const THRUST: Color = rgba(0.98, 0.62, 0.10, 0.9);
const PAYLOAD: Color = rgba(0.55, 0.33, 0.12, 1.0);
const HOOK: Color = rgba(0.45, 0.45, 0.45, 1.0);
const OBJECT: Color = rgba(0.20, 0.65, 0.30, 1.0);
const GHOST: Color = rgba(0.50, 0.50, 0.55, 0.35);
const SWOOP: Color = rgba(0.35, 0.70, 0.95, 0.8);

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// Sim time `t` (s) as a Foxglove timestamp (and as nanoseconds, the MCAP log time).
pub fn timestamp(t: f64) -> (Timestamp, u64) {
    let ns = nanos(t);
    let ts = Timestamp::new_checked(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
    .unwrap_or(Timestamp::MAX);
    (ts, ns)
}

/// Sim time `t` (s) in whole nanoseconds (0 for a negative or non-finite time).
pub fn nanos(t: f64) -> u64 {
    let ns = (finite(t) * 1e9).round();
    if ns <= 0.0 {
        0
    } else if ns >= u64::MAX as f64 {
        u64::MAX
    } else {
        ns as u64
    }
}

fn point(p: Point) -> Point3 {
    Point3 { x: finite(p.x), y: 0.0, z: finite(p.y) }
}

fn vector(p: Point) -> Vector3 {
    Vector3 { x: finite(p.x), y: 0.0, z: finite(p.y) }
}

/// A turn by `angle` (rad) about +y.
fn about_y(angle: f64) -> Quaternion {
    let h = finite(angle) / 2.0;
    Quaternion { x: 0.0, y: h.sin(), z: 0.0, w: h.cos() }
}

fn pose(at: Point, angle: f64) -> Pose {
    Pose { position: Some(vector(at)), orientation: Some(about_y(angle)) }
}

/// `world` → `mav{i}` (turned by θ_i) and `world` → `payload{j}`.
pub fn transforms(s: &Sample, b: &Bodies) -> FrameTransforms {
    let (ts, _) = timestamp(s.t);
    let frame = |child: String, at: Point, angle: f64| FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: WORLD.into(),
        child_frame_id: child,
        translation: Some(vector(at)),
        rotation: Some(about_y(angle)),
    };
    let mavs = (0..4).map(|i| frame(format!("mav{}", i + 1), b.mav_position[i], s.state.attitude[i]));
    let hooks = (0..3).map(|j| frame(format!("payload{}", j + 1), b.hooks[j], 0.0));
    FrameTransforms { transforms: mavs.chain(hooks).collect() }
}

/// The four MAVs' poses in `world`.
pub fn mav_poses(s: &Sample, b: &Bodies) -> PosesInFrame {
    let (ts, _) = timestamp(s.t);
    PosesInFrame {
        timestamp: Some(ts),
        frame_id: WORLD.into(),
        poses: (0..4).map(|i| pose(b.mav_position[i], s.state.attitude[i])).collect(),
    }
}

fn entity(id: &str, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts),
        frame_id: WORLD.into(),
        id: id.into(),
        frame_locked: true,
        ..Default::default()
    }
}

fn lines(
    kind: line_primitive::Type,
    points: impl IntoIterator<Item = Point>,
    thickness: f64,
    color: Color,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(Point::zeros(), 0.0)),
        thickness,
        points: points.into_iter().map(point).collect(),
        color: Some(color),
        ..Default::default()
    }
}

fn sphere(at: Point, diameter: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(pose(at, 0.0)),
        size: Some(Vector3 { x: diameter, y: diameter, z: diameter }),
        color: Some(color),
    }
}

/// The chain as it is at `s`: its links (a strip through the MAVs), MAVs (red at a thrust limit)
/// with thrust arrows scaled to f_i / f_max, pendulums (one line list) and payloads (a loaded hook drawn larger), and the objects still waiting.
pub fn chain(s: &Sample, b: &Bodies, p: &PlantParams, f_max: f64) -> SceneUpdate {
    let (ts, _) = timestamp(s.t);
    let mut chain = entity("chain", ts);
    chain.lines.push(lines(line_primitive::Type::LineStrip, b.mav_position, 0.04, LINK));
    let pendulums = (0..3).flat_map(|j| [geometry::link(j).position(&s.state.q, p.l_l, &p.l_p), b.hooks[j]]);
    chain.lines.push(lines(line_primitive::Type::LineList, pendulums, 0.01, HOOK));
    for j in 0..3 {
        let loaded = s.loads[j] > 0.0;
        chain.spheres.push(sphere(
            b.hooks[j],
            if loaded { 0.16 } else { 0.06 },
            if loaded { PAYLOAD } else { HOOK },
        ));
    }
    for i in 0..4 {
        let theta = s.state.attitude[i];
        chain.cubes.push(CubePrimitive {
            pose: Some(pose(b.mav_position[i], theta)),
            size: Some(Vector3 { x: 0.32, y: 0.32, z: 0.06 }),
            color: Some(if s.allocation.saturated[i] { SATURATED } else { MAV }),
        });
        let length = ARROW_AT_LIMIT * (finite(s.thrust[i]) / f_max).clamp(0.0, 1.0);
        // An arrow points along its pose's +x: turned by θ − π/2 about +y, +x is the thrust.
        chain.arrows.push(ArrowPrimitive {
            pose: Some(pose(b.mav_position[i], theta - std::f64::consts::FRAC_PI_2)),
            shaft_length: 0.75 * length,
            shaft_diameter: 0.02,
            head_length: 0.25 * length,
            head_diameter: 0.05,
            color: Some(THRUST),
        });
    }
    let mut objects = entity("objects", ts);
    for j in (0..3).filter(|&j| s.waiting[j]) {
        objects.spheres.push(sphere(s.objects[j], 0.15, OBJECT));
    }
    let mut ghost = entity("reference", ts);
    let mut q = Q::zeros();
    q.fixed_rows_mut::<5>(0).copy_from(&s.reference.q);
    ghost.lines.push(lines(
        line_primitive::Type::LineStrip,
        (0..4).map(|i| geometry::rotor(i).position(&q, p.l_l, &p.l_p)),
        0.03,
        GHOST,
    ));
    SceneUpdate { deletions: Vec::new(), entities: vec![chain, objects, ghost] }
}

/// The planned swoop of `mission`: the path of the chain's centre from the swoop's start to its end.
pub fn swoop(t: f64, mission: &ActiveMission) -> SceneUpdate {
    let (ts, _) = timestamp(t);
    let mut e = entity("swoop", ts);
    e.lines.push(lines(
        line_primitive::Type::LineStrip,
        mission.swoop_path.iter().map(|v| Point::new(v.x, v.z)),
        0.015,
        SWOOP,
    ));
    SceneUpdate { deletions: Vec::new(), entities: vec![e] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_time_is_whole_nanoseconds_and_never_wraps() {
        assert_eq!(nanos(1.5), 1_500_000_000);
        assert_eq!(nanos(0.001), 1_000_000);
        assert_eq!(nanos(-1.0), 0);
        assert_eq!(nanos(f64::NAN), 0);
        assert_eq!(nanos(1e30), u64::MAX);
        let (ts, ns) = timestamp(2.25);
        assert_eq!((ts.sec(), ts.nsec(), ns), (2, 250_000_000, 2_250_000_000));
    }

    #[test]
    fn a_thrust_arrow_points_along_the_thrust() {
        // The arrow's +x, turned by θ − π/2 about +y, is [sin θ, 0, cos θ].
        for theta in [0.0_f64, 0.3, -0.7] {
            let q = about_y(theta - std::f64::consts::FRAC_PI_2);
            let (x, y, z, w) = (q.x, q.y, q.z, q.w);
            // The first column of the rotation matrix of (x, y, z, w).
            let col = [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)];
            assert!((col[0] - theta.sin()).abs() < 1e-12 && col[1].abs() < 1e-12, "{theta}: {col:?}");
            assert!((col[2] - theta.cos()).abs() < 1e-12, "{theta}: {col:?}");
        }
    }
}
