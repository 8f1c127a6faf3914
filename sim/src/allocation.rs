//! Thrust allocation: from the generalized control u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3] to the four MAV
//! thrusts f_i and their common attitude set-point θ^d, with actuator limits.
//!
//! Both allocations set θ_i^d = θ^d = atan2(u_x, u_z) (the printed tan⁻¹(u_x/u_z) reverses the force
//! when u_z < 0; ERRATA §8) and F = √(u_x² + u_z²).
//!
//! - `exact` (default) inverts the true generalized-force map Q = Σ J_iᵀ F_i with θ_i = θ^d
//!   (ERRATA §8): f_1 = u_Θ1/(l C_1), f_4 = −u_Θ3/(l C_3), f_2,3 = (s ± d)/2 with s = F − f_1 − f_4 and
//!   d = 2u_Θ2/(l C_2) − f_1 + f_4, where C_j = cos(Θ_j − θ^d).
//! - `paper` is the printed 4×4 matrix, which inverts the paper's u-map but not the physics; on the
//!   exact plant it makes every controller diverge (kept to show exactly that).
//!
//! Both are singular where C_j = 0. A |C_j| below `min_cos` is clamped to ±`min_cos` and the
//! allocation is flagged singular, so no NaN or infinity ever reaches the plant.

use serde::{Deserialize, Serialize};

pub use mluas_protocol::AllocationKind;

use crate::dynamics::Q5;

/// Allocation settings and MAV thrust limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AllocationConfig {
    /// Which allocation.
    pub kind: AllocationKind,
    /// Lowest thrust a MAV can make, N (rotors do not push downwards).
    pub f_min: f64,
    /// Highest thrust a MAV can make, N. Default 15 N: a thrust-to-weight ratio of 2.5 for a
    /// 0.62 kg MAV; the loaded chain needs up to 10.5 N per MAV in hover.
    pub f_max: f64,
    /// Smallest |cos(Θ_j − θ^d)| used in the division; below it the allocation is singular.
    pub min_cos: f64,
}

impl Default for AllocationConfig {
    fn default() -> Self {
        Self { kind: AllocationKind::Exact, f_min: 0.0, f_max: 15.0, min_cos: 0.1 }
    }
}

/// The result of one allocation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Allocated {
    /// f_i after the limits, N.
    pub thrust: [f64; 4],
    /// f_i before the limits, N.
    pub demand: [f64; 4],
    /// θ^d, rad.
    pub attitude: f64,
    /// Whether f_i hit a limit.
    pub saturated: [bool; 4],
    /// Whether a cos(Θ_j − θ^d) was clamped (or u was not finite).
    pub singular: bool,
}

/// Allocates `u` at link angles `theta` for links of length `l`.
pub fn allocate(cfg: &AllocationConfig, u: &Q5, theta: [f64; 3], l: f64) -> Allocated {
    if !u.iter().all(|v| v.is_finite()) {
        let thrust = [cfg.f_min.max(0.0); 4];
        return Allocated { thrust, demand: thrust, attitude: 0.0, saturated: [true; 4], singular: true };
    }
    let force = u[0].hypot(u[1]);
    let attitude = if force > 0.0 { u[0].atan2(u[1]) } else { 0.0 };
    let mut singular = false;
    let c: [f64; 3] = core::array::from_fn(|j| {
        let c = (theta[j] - attitude).cos();
        if c.abs() < cfg.min_cos {
            singular = true;
            cfg.min_cos.copysign(c)
        } else {
            c
        }
    });
    let demand = match cfg.kind {
        AllocationKind::Exact => {
            let f1 = u[2] / (l * c[0]);
            let f4 = -u[4] / (l * c[2]);
            let s = force - f1 - f4;
            let d = 2.0 * u[3] / (l * c[1]) - f1 + f4;
            [f1, 0.5 * (s + d), 0.5 * (s - d), f4]
        }
        AllocationKind::Paper => {
            let v = [force, 2.0 * u[2] / (l * c[0]), 2.0 * u[3] / (l * c[1]), 2.0 * u[4] / (l * c[2])];
            const A: [[f64; 4]; 4] = [
                [1.0, 3.0, 2.0, 1.0],
                [1.0, -1.0, 2.0, 1.0],
                [1.0, -1.0, -2.0, 1.0],
                [1.0, -1.0, -2.0, -3.0],
            ];
            core::array::from_fn(|i| 0.25 * (0..4).map(|k| A[i][k] * v[k]).sum::<f64>())
        }
    };
    let thrust = demand.map(|f| f.clamp(cfg.f_min, cfg.f_max));
    let saturated = core::array::from_fn(|i| demand[i] < cfg.f_min || demand[i] > cfg.f_max);
    Allocated { thrust, demand, attitude, saturated, singular }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::ChainModel;
    use crate::geometry::Q;
    use crate::params::PlantParams;

    fn unlimited(kind: AllocationKind) -> AllocationConfig {
        AllocationConfig { kind, f_min: -1e9, f_max: 1e9, min_cos: 1e-9 }
    }

    #[test]
    fn exact_allocation_inverts_the_true_generalized_force() {
        let p = PlantParams::default();
        let model = ChainModel::new(&p, [0.0; 3]);
        for (theta, u) in [
            ([0.1, -0.2, 0.3], Q5::new(1.0, 30.0, 2.0, -1.0, -3.0)),
            ([0.6, 0.44, 0.27], Q5::new(-2.0, 25.0, 5.0, 0.5, -6.0)),
        ] {
            let a = allocate(&unlimited(AllocationKind::Exact), &u, theta, p.l_l);
            let q = Q::from([0.0, 5.0, theta[0], theta[1], theta[2], 0.0, 0.0, 0.0]);
            let qf = model.thrust_force(&q, &a.thrust, &[a.attitude; 4]);
            assert!((qf.fixed_rows::<5>(0) - u).amax() < 1e-12, "{qf} vs {u}");
        }
    }

    #[test]
    fn paper_allocation_leaks_total_thrust_into_link_torques() {
        // ERRATA §8: u = [0, 30, 0, 0, 0] gives 7.5 N each, but the true Q_Θ is [7.5, 0, −7.5] N m.
        let p = PlantParams::default();
        let a =
            allocate(&unlimited(AllocationKind::Paper), &Q5::new(0.0, 30.0, 0.0, 0.0, 0.0), [0.0; 3], 1.0);
        assert_eq!(a.thrust, [7.5; 4]);
        let q = Q::from([0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let qf = ChainModel::new(&p, [0.0; 3]).thrust_force(&q, &a.thrust, &[0.0; 4]);
        assert!((qf[2] - 7.5).abs() < 1e-12 && qf[3].abs() < 1e-12 && (qf[4] + 7.5).abs() < 1e-12);
    }

    #[test]
    fn atan2_keeps_the_force_direction_and_limits_hold() {
        let cfg = AllocationConfig::default();
        let a = allocate(&cfg, &Q5::new(1.0, -5.0, 0.0, 0.0, 0.0), [0.0; 3], 1.0);
        // The force points down and right: θ^d beyond ±π/2, not the atan() mirror image.
        assert!(a.attitude > std::f64::consts::FRAC_PI_2);
        // A pure lift with no link torques is carried by MAVs 2 and 3 (Q_Θ1 = l f1 must vanish).
        let a = allocate(&cfg, &Q5::new(0.0, 100.0, 0.0, 0.0, 0.0), [0.0; 3], 1.0);
        assert_eq!(a.demand, [0.0, 50.0, 50.0, 0.0]);
        assert_eq!(a.thrust, [0.0, 15.0, 15.0, 0.0]);
        assert_eq!(a.saturated, [false, true, true, false]);
    }

    #[test]
    fn singular_configurations_never_produce_non_finite_thrust() {
        let cfg = AllocationConfig::default();
        // Link 1 perpendicular to the thrust: cos(Θ_1 − θ^d) = 0.
        let a =
            allocate(&cfg, &Q5::new(0.0, 30.0, 1.0, 0.0, 0.0), [std::f64::consts::FRAC_PI_2, 0.0, 0.0], 1.0);
        assert!(a.singular);
        assert!(a.thrust.iter().chain(&a.demand).all(|f| f.is_finite()));
        let a = allocate(&cfg, &Q5::new(f64::NAN, 30.0, 1.0, 0.0, 0.0), [0.0; 3], 1.0);
        assert!(a.singular && a.thrust.iter().all(|f| f.is_finite()));
    }
}
