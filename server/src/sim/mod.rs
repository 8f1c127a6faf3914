//! The pure simulation core: parameters, kinematics, dynamics and the plant integrator.
//!
//! Nothing in this tree does I/O, async or global state; every step is deterministic and works on
//! fixed-size nalgebra types without heap allocation. Services sit around it.

pub mod allocation;
pub mod attitude;
pub mod control;
pub mod dynamics;
pub mod geometry;
pub mod mission;
pub mod params;
pub mod plant;
pub mod scenario;
pub mod trajectory;
