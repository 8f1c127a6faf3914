//! Geofence plans (mission type `FENCE`) as the sim's fence: each area a ground station draws on
//! the map is projected on the chain's line (through home, along the heading) as the spans of x it
//! covers ([`mluas_sim::fence`]). The items, as MAVLink's fence protocol has them:
//!
//! | item | what |
//! |---|---|
//! | `NAV_FENCE_POLYGON_VERTEX_INCLUSION` (5001), `_EXCLUSION` (5002) | a vertex, lat/lon; param 1 the polygon's vertex count (at least 3), its vertices consecutive; param 2 (inclusion group) is read as PX4 reads it: every inclusion area is one of the areas the vehicle may be in |
//! | `NAV_FENCE_CIRCLE_INCLUSION` (5003), `_EXCLUSION` (5004) | a circle: centre lat/lon, param 1 its radius, m |
//! | `NAV_FENCE_RETURN_POINT` (5000) | kept and downloaded back, not used: Return flies over the start |
//!
//! What a breach does is the flavour's parameter (`GF_ACTION`, `FENCE_ACTION`; see
//! [`super::params`]). The fence, like the wind, stays for later runs until cleared.

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_sim::fence::{MAX_SPANS, MAX_ZONES, Zone, ZoneKind};

use super::plan::{Item, PlanError};
use super::world::Home;

/// The areas of a fence plan, or why it is not one (naming the item).
pub fn zones_of(home: &Home, items: &[Item]) -> Result<Vec<Zone>, PlanError> {
    use apm::MavCmd as C;
    let mut zones = Vec::new();
    let mut k = 0;
    while k < items.len() {
        let it = &items[k];
        let refuse = |seq: usize, text: String| PlanError {
            text: format!("fence item {seq}: {text}"),
            result: apm::MavMissionResult::MAV_MISSION_INVALID,
        };
        let at = |it: &Item| home.plane_of(f64::from(it.x) * 1e-7, f64::from(it.y) * 1e-7);
        let kind = match it.command {
            C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION => {
                ZoneKind::Inclusion
            }
            C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION | C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                ZoneKind::Exclusion
            }
            C::MAV_CMD_NAV_FENCE_RETURN_POINT => {
                k += 1;
                continue;
            }
            other => return Err(refuse(k, format!("{other:?} is not a fence item"))),
        };
        if !matches!(it.frame as u8, 0 | 3 | 5 | 6 | 10 | 11) {
            return Err(PlanError {
                text: format!("fence item {k}: frame {:?} is not a global frame", it.frame),
                result: apm::MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
            });
        }
        let spans = match it.command {
            C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                let r = f64::from(it.params[0]);
                if !(r.is_finite() && r > 0.0) {
                    return Err(refuse(
                        k,
                        format!("param 1 is the circle's radius, a positive number of m (got {r})"),
                    ));
                }
                k += 1;
                circle(at(it), r)
            }
            _ => {
                let n = f64::from(it.params[0]);
                let count = super::number::whole::<usize>(n).filter(|&n| n >= 3);
                let Some(n) = count else {
                    return Err(refuse(
                        k,
                        format!("param 1 is the polygon's vertex count, at least 3 (got {n})"),
                    ));
                };
                let Some(vertices) = items.get(k..k + n) else {
                    return Err(refuse(k, format!("the polygon has {n} vertices; the plan ends first")));
                };
                if let Some(j) =
                    vertices.iter().position(|v| v.command != it.command || v.params[0] != it.params[0])
                {
                    return Err(refuse(
                        k + j,
                        format!("vertex {j} of a {n}-vertex polygon begun at item {k} is not one"),
                    ));
                }
                let points: Vec<(f64, f64)> = vertices.iter().map(at).collect();
                k += n;
                polygon(&points)
            }
        };
        if spans.len() > MAX_SPANS {
            return Err(refuse(
                k - 1,
                format!("the area crosses the chain's line more than {MAX_SPANS} times"),
            ));
        }
        zones.push(Zone { kind, spans });
        if zones.len() > MAX_ZONES {
            return Err(refuse(k - 1, format!("at most {MAX_ZONES} areas")));
        }
    }
    Ok(zones)
}

/// The spans of the line (across = 0) inside a circle at (along, across) of radius `r`, m.
fn circle((along, across): (f64, f64), r: f64) -> Vec<[f64; 2]> {
    if across.abs() > r {
        return Vec::new();
    }
    let half = (r * r - across * across).sqrt();
    vec![[along - half, along + half]]
}

/// The spans of the line (across = 0) inside a polygon of (along, across) vertices: where its
/// edges cross the line, in pairs (a vertex on the line counted once, by the half-open rule).
fn polygon(points: &[(f64, f64)]) -> Vec<[f64; 2]> {
    let mut crossings = Vec::new();
    for (k, &(a0, c0)) in points.iter().enumerate() {
        let (a1, c1) = points[(k + 1) % points.len()];
        if (c0 >= 0.0) != (c1 >= 0.0) {
            crossings.push(a0 + (0.0 - c0) * (a1 - a0) / (c1 - c0));
        }
    }
    crossings.sort_by(f64::total_cmp);
    crossings.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vertex(home: &Home, along: f64, across: f64, n: usize, command: apm::MavCmd) -> Item {
        // Heading 0: along is north, across is east.
        let (lat, _) = home.lat_lon(along);
        let (_, lon) = Home { heading: 90.0, ..*home }.lat_lon(across);
        Item {
            command,
            frame: apm::MavFrame::MAV_FRAME_GLOBAL,
            params: [n as f32, 0.0, 0.0, 0.0],
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z: 0.0,
        }
    }

    #[test]
    fn polygons_and_circles_become_spans_of_the_line() {
        let home = Home::default();
        let inc = apm::MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        // A square 40 m long, 20 m wide, around the line; a U that crosses it twice.
        let square: Vec<Item> = [(-10.0, -10.0), (30.0, -10.0), (30.0, 10.0), (-10.0, 10.0)]
            .iter()
            .map(|&(a, c)| vertex(&home, a, c, 4, inc))
            .collect();
        let zones = zones_of(&home, &square).unwrap();
        let [Zone { kind: ZoneKind::Inclusion, spans }] = &zones[..] else { panic!("{zones:?}") };
        assert_eq!(spans.len(), 1);
        assert!((spans[0][0] + 10.0).abs() < 0.02 && (spans[0][1] - 30.0).abs() < 0.02, "{spans:?}");
        let exc = apm::MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
        let u: Vec<Item> = [
            (0.0, -5.0),
            (10.0, -5.0),
            (10.0, 5.0),
            (8.0, 5.0),
            (8.0, -2.0),
            (2.0, -2.0),
            (2.0, 5.0),
            (0.0, 5.0),
        ]
        .iter()
        .map(|&(a, c)| vertex(&home, a, c, 8, exc))
        .collect();
        let zones = zones_of(&home, &u).unwrap();
        assert_eq!(zones[0].spans.len(), 2, "{zones:?}");
        let mut circle = vertex(&home, 50.0, 3.0, 0, apm::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION);
        circle.params[0] = 5.0;
        let zones = zones_of(&home, &[circle]).unwrap();
        let [a, b] = zones[0].spans[0];
        assert!((a - 46.0).abs() < 0.02 && (b - 54.0).abs() < 0.02, "{a} {b}");
        circle.params[0] = 2.0;
        assert!(zones_of(&home, &[circle]).unwrap()[0].spans.is_empty(), "off the line");
    }

    #[test]
    fn a_broken_fence_names_its_item() {
        let home = Home::default();
        let inc = apm::MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        let two: Vec<Item> = (0..2).map(|k| vertex(&home, k as f64, 1.0, 2, inc)).collect();
        assert!(
            zones_of(&home, &two)
                .unwrap_err()
                .text
                .starts_with("fence item 0: param 1 is the polygon's vertex count")
        );
        let short: Vec<Item> = (0..3).map(|k| vertex(&home, k as f64, 1.0, 4, inc)).collect();
        assert!(zones_of(&home, &short).unwrap_err().text.contains("the plan ends first"));
        let wp = Item { command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT, ..short[0] };
        assert!(zones_of(&home, &[wp]).unwrap_err().text.contains("is not a fence item"));
    }
}
