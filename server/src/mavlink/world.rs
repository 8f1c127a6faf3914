//! How the planar simulation maps onto the world: a home position and a heading (the sim's x
//! along the heading, z up), and the conversions between sim coordinates and latitude, longitude
//! and altitude.

use serde::{Deserialize, Serialize};

/// Mean Earth radius used for the local flat-Earth mapping, m.
const EARTH_RADIUS: f64 = 6_371_000.0;

/// Where the sim's origin is in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Home {
    /// Latitude of the origin, deg.
    pub lat: f64,
    /// Longitude of the origin, deg.
    pub lon: f64,
    /// Altitude of the ground at the origin (AMSL), m.
    pub alt: f64,
    /// Direction of the sim's +x, deg clockwise from north.
    pub heading: f64,
}

impl Default for Home {
    fn default() -> Self {
        // PX4 SITL's default home (Zürich), flying north.
        Self { lat: 47.397742, lon: 8.545594, alt: 488.0, heading: 0.0 }
    }
}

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
        let north = (lat - self.lat).to_radians() * EARTH_RADIUS;
        let east = (lon - self.lon).to_radians() * EARTH_RADIUS * self.lat.to_radians().cos();
        let (s, c) = self.heading.to_radians().sin_cos();
        north * c + east * s
    }

    /// North, east, down of a sim velocity (ẋ, ż), m/s.
    pub fn ned_velocity(&self, vx: f64, vz: f64) -> (f64, f64, f64) {
        let (s, c) = self.heading.to_radians().sin_cos();
        (vx * c, vx * s, -vz)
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
}
