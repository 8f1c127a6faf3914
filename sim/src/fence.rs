//! Geofences on the chain's plane. A ground station's fence is areas on the map (polygons and
//! circles, inclusion or exclusion); the chain flies along one line of it (through the origin,
//! along the heading), so each area is what it leaves of that line: spans of x, m. A MAV is
//! inside the fence when it is inside some inclusion area (if there is any) and inside no
//! exclusion area, as PX4's geofence reads several areas; the chain is inside when its four MAVs
//! are. An inclusion area that does not cross the line leaves no span: every point is outside it.
//! Altitude is not fenced (PX4's polygons are not; neither are ArduPilot's).

use serde::{Deserialize, Serialize};

pub use mluas_protocol::FenceAction;

/// Most areas of a fence.
pub const MAX_ZONES: usize = 16;
/// Most spans one area leaves on the line (a polygon of n vertices leaves at most n / 2).
pub const MAX_SPANS: usize = 32;
/// Farthest a span's end may be from the origin, m.
pub const MAX_REACH: f64 = 10_000.0;

/// Whether an area is to be stayed in or out of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZoneKind {
    /// Stay inside (one of the inclusion areas).
    Inclusion,
    /// Stay outside.
    Exclusion,
}

/// One area, as the spans of x it covers on the chain's line, m (`[from, to]`, from ≤ to).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Zone {
    /// Inclusion or exclusion.
    pub kind: ZoneKind,
    /// The spans, m.
    #[serde(default)]
    pub spans: Vec<[f64; 2]>,
}

impl Zone {
    fn covers(&self, x: f64) -> bool {
        self.spans.iter().any(|&[a, b]| a <= x && x <= b)
    }
}

/// The fence (`[fence]`; none by default) and what a breach does.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FenceConfig {
    /// What a breach does (default: hold).
    pub action: FenceAction,
    /// Return's altitude above the start for `action = "return"`, m (absent: the mission's
    /// cruise altitude A_z).
    pub return_altitude: Option<f64>,
    /// The areas, at most [`MAX_ZONES`]; none: no fence.
    pub zones: Vec<Zone>,
}

impl FenceConfig {
    /// Whether there is a fence at all.
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty()
    }

    /// Whether `x`, m, is inside the fence.
    pub fn contains(&self, x: f64) -> bool {
        let mut bounded = false;
        let mut inside = false;
        for z in &self.zones {
            match z.kind {
                ZoneKind::Inclusion => {
                    bounded = true;
                    inside |= z.covers(x);
                }
                ZoneKind::Exclusion if z.covers(x) => return false,
                ZoneKind::Exclusion => {}
            }
        }
        !bounded || inside
    }

    /// Checks the counts and spans; the field and the rule broken.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if self.zones.len() > MAX_ZONES {
            return Err((
                "fence.zones".into(),
                format!("at most {MAX_ZONES} areas (got {})", self.zones.len()),
            ));
        }
        for (k, z) in self.zones.iter().enumerate() {
            let field = format!("fence.zones[{k}].spans");
            if z.spans.len() > MAX_SPANS {
                return Err((field, format!("at most {MAX_SPANS} spans (got {})", z.spans.len())));
            }
            for &[a, b] in &z.spans {
                let reach = crate::rule::Range::closed(-MAX_REACH, MAX_REACH, "m");
                if let Err(rule) = reach.check(a).and_then(|_| reach.check(b)) {
                    return Err((field, rule));
                }
                if a > b {
                    return Err((field, format!("a span is [from, to] with from ≤ to (got [{a}, {b}])")));
                }
            }
        }
        if let Some(alt) = self.return_altitude {
            crate::rule::Range::closed(0.0, crate::mission::MAX_ALTITUDE, "m")
                .check(alt)
                .map_err(|rule| ("fence.return_altitude".to_string(), rule))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zone(kind: ZoneKind, spans: &[[f64; 2]]) -> Zone {
        Zone { kind, spans: spans.to_vec() }
    }

    #[test]
    fn inside_some_inclusion_and_no_exclusion() {
        let mut f = FenceConfig::default();
        assert!(f.contains(1e6), "no fence: everywhere inside");
        f.zones.push(zone(ZoneKind::Inclusion, &[[-5.0, 10.0], [20.0, 30.0]]));
        f.zones.push(zone(ZoneKind::Inclusion, &[[8.0, 12.0]]));
        f.zones.push(zone(ZoneKind::Exclusion, &[[25.0, 26.0]]));
        let inside = [-5.0, 0.0, 11.0, 12.0, 20.0, 24.9, 30.0].map(|x| f.contains(x));
        assert_eq!(inside, [true; 7]);
        let outside = [-5.1, 15.0, 25.5, 30.1].map(|x| f.contains(x));
        assert_eq!(outside, [false; 4]);
        // An inclusion area off the line: nowhere inside it.
        let off = FenceConfig { zones: vec![zone(ZoneKind::Inclusion, &[])], ..Default::default() };
        assert!(!off.contains(0.0));
    }

    #[test]
    fn a_bad_fence_names_its_field() {
        let mut f =
            FenceConfig { zones: vec![zone(ZoneKind::Exclusion, &[[3.0, 1.0]])], ..Default::default() };
        assert_eq!(f.validate().unwrap_err().0, "fence.zones[0].spans");
        f.zones[0].spans[0] = [f64::NAN, 1.0];
        assert!(f.validate().unwrap_err().1.contains("got NaN"));
        f.zones = vec![zone(ZoneKind::Inclusion, &[]); MAX_ZONES + 1];
        assert_eq!(f.validate().unwrap_err().0, "fence.zones");
        f.zones.clear();
        f.return_altitude = Some(-1.0);
        assert_eq!(f.validate().unwrap_err().0, "fence.return_altitude");
    }
}
