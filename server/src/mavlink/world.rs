//! How the planar simulation maps onto the world: a home position and a heading (the sim's x
//! along the heading, z up), and the conversions between sim coordinates and latitude, longitude
//! and altitude.

pub use crate::config::Home;

use super::number::given;

/// Mean Earth radius used for the local flat-Earth mapping, m.
const EARTH_RADIUS: f64 = 6_371_000.0;

impl Home {
    /// (lat, lon) in degrees of a point `x` m along the heading from the origin.
    pub fn lat_lon(&self, x: f64) -> (f64, f64) {
        let (s, c) = self.heading.to_radians().sin_cos();
        let (north, east) = (x * c, x * s);
        let lat = self.lat + (north / EARTH_RADIUS).to_degrees();
        let lon = self.lon + (east / (EARTH_RADIUS * self.lat.to_radians().cos())).to_degrees();
        (lat, lon)
    }

    /// The sim's x of a world (lat, lon), projected on the heading, m.
    pub fn x_of(&self, lat: f64, lon: f64) -> f64 {
        self.plane_of(lat, lon).0
    }

    /// A world (lat, lon) in the chain's frame on the ground, m: along the heading from the origin
    /// (the sim's x), and across it (positive to the right of the heading).
    pub fn plane_of(&self, lat: f64, lon: f64) -> (f64, f64) {
        let north = (lat - self.lat).to_radians() * EARTH_RADIUS;
        let east = (lon - self.lon).to_radians() * EARTH_RADIUS * self.lat.to_radians().cos();
        let (s, c) = self.heading.to_radians().sin_cos();
        (north * c + east * s, -north * s + east * c)
    }

    /// North, east, down of a sim velocity (ẋ, ż), m/s.
    pub fn ned_velocity(&self, vx: f64, vz: f64) -> (f64, f64, f64) {
        let (s, c) = self.heading.to_radians().sin_cos();
        (vx * c, vx * s, -vz)
    }
}

/// How a message carries a position's x and y: as MISSION_ITEM_INT and COMMAND_INT do (global
/// frames: degrees·1e7; local frames: metres·1e4), or as plain floats (COMMAND_LONG, MISSION_ITEM:
/// degrees or metres).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scaling {
    /// Integers: degrees·1e7 or metres·1e4.
    Int,
    /// Floats: degrees or metres.
    Float,
}

/// A frame the sim cannot place a position in (body frames, a reserved number).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnsupportedFrame(pub u8);

impl std::fmt::Display for UnsupportedFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frame {} is not supported: use GLOBAL (AMSL), GLOBAL_RELATIVE_ALT, their _INT forms or LOCAL_NED",
            self.0
        )
    }
}

/// A position read from a message, in the sim's terms; a NaN coordinate (MAVLink's "unchanged")
/// gives `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimPoint {
    /// Distance along the heading from the origin, m.
    pub x: Option<f64>,
    /// Height above home (the flat ground), m.
    pub z: Option<f64>,
}

impl Home {
    /// Where `(x, y, z)` in MAVLink frame `frame` is in the sim, for every frame with a position:
    /// GLOBAL and GLOBAL_INT (0, 5: altitude above mean sea level), GLOBAL_RELATIVE_ALT and its INT
    /// form (3, 6: above home), GLOBAL_TERRAIN_ALT and its INT form (10, 11: above the ground,
    /// which is flat at home's altitude), LOCAL_NED (1: metres north, east, down of the origin).
    /// The one conversion every command and mission item goes through.
    pub fn from_frame(
        &self,
        frame: u8,
        x: f64,
        y: f64,
        z: f64,
        scaling: Scaling,
    ) -> Result<SimPoint, UnsupportedFrame> {
        let (deg, metres) = match scaling {
            Scaling::Int => (1e-7, 1e-4),
            Scaling::Float => (1.0, 1.0),
        };
        let global = |above: f64| {
            let along = match (given(x), given(y)) {
                (Some(lat), Some(lon)) => Some(self.x_of(lat * deg, lon * deg)),
                _ => None,
            };
            SimPoint { x: along, z: given(z).map(|z| z - above) }
        };
        match frame {
            0 | 5 => Ok(global(self.alt)),
            3 | 6 | 10 | 11 => Ok(global(0.0)),
            1 => {
                let (s, c) = self.heading.to_radians().sin_cos();
                let along = match (given(x), given(y)) {
                    (Some(n), Some(e)) => Some(n * metres * c + e * metres * s),
                    _ => None,
                };
                Ok(SimPoint { x: along, z: given(z).map(|d| -d) })
            }
            other => Err(UnsupportedFrame(other)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_world_mapping_round_trips_and_follows_the_heading() {
        let home = Home { heading: 90.0, ..Home::default() };
        let (lat, lon) = home.lat_lon(100.0);
        assert!((lat - home.lat).abs() < 1e-9, "flying east keeps the latitude");
        assert!(lon > home.lon);
        assert!((home.x_of(lat, lon) - 100.0).abs() < 1e-6);
        let (vn, ve, vd) = home.ned_velocity(2.0, 1.0);
        assert!(vn.abs() < 1e-12 && (ve - 2.0).abs() < 1e-12 && vd == -1.0);
        let north = Home::default();
        let (lat, _) = north.lat_lon(111.195);
        assert!((lat - north.lat - 0.001).abs() < 1e-6, "1 mdeg of latitude is 111.2 m");
    }

    #[test]
    fn every_frame_with_a_position_gives_the_same_point() {
        let home = Home::default();
        let (lat, lon) = home.lat_lon(12.5);
        let int = |v: f64| (v * 1e7).round();
        let cases = [
            home.from_frame(0, lat, lon, home.alt + 0.5, Scaling::Float),
            home.from_frame(5, int(lat), int(lon), home.alt + 0.5, Scaling::Int),
            home.from_frame(3, lat, lon, 0.5, Scaling::Float),
            home.from_frame(6, int(lat), int(lon), 0.5, Scaling::Int),
            home.from_frame(1, 12.5e4, 0.0, -0.5, Scaling::Int),
            home.from_frame(1, 12.5, 0.0, -0.5, Scaling::Float),
        ];
        for p in cases {
            let p = p.unwrap();
            assert!((p.x.unwrap() - 12.5).abs() < 0.01 && (p.z.unwrap() - 0.5).abs() < 1e-3, "{p:?}");
        }
        let unchanged = home.from_frame(0, f64::NAN, f64::NAN, f64::NAN, Scaling::Float).unwrap();
        assert_eq!(unchanged, SimPoint { x: None, z: None });
        assert_eq!(home.from_frame(8, 0.0, 0.0, 0.0, Scaling::Int), Err(UnsupportedFrame(8)));
    }
}
