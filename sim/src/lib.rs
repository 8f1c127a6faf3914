//! mluas-sim: the pure core of mluas, the ML-UAS flying kinematic chain of Castillo et al.,
//! "Modeling and Control of an Aerial Multi-Cargo System" (ECC 2019), with the corrections of
//! `docs/ERRATA.md`.
//!
//! **What this crate owns:** the physics (parameters, kinematics, dynamics, the plant integrator),
//! the chain controllers, thrust allocation and MAV attitude loops, the reference trajectory and
//! missions, and the closed loop that steps them together. **What it must not touch:** any I/O,
//! async, clock or global state. Its dependencies are nalgebra, serde, rand and the wire types of
//! `mluas-protocol`, so the compiler keeps that promise; every step is deterministic and works on
//! fixed-size nalgebra types without heap allocation. Services (the real-time loop, HTTP, MAVLink,
//! Zenoh) sit around it in `mluas-server`.
//!
//! A headless user builds a [`simulation::Simulation`] from a validated
//! [`scenario::ScenarioConfig`], steps it, and reads its state ([`simulation::Simulation::sample`])
//! and events, or lets [`run::run`] do it and summarise:
//!
//! ```
//! # fn main() -> Result<(), mluas_sim::scenario::ConfigError> {
//! use mluas_sim::scenario::{RunLength, ScenarioConfig};
//! use mluas_sim::simulation::{Simulation, StepOutcome};
//!
//! let mut sim = Simulation::new(ScenarioConfig::default(), RunLength::fixed(100.0)?)?;
//! while sim.step(&mut |event| println!("{event:?}")) == StepOutcome::Stepped {}
//! println!("{:?} at x = {:.3} m", sim.exit(), sim.plant().state().q[0]);
//! # assert!(sim.exit().is_some_and(|e| e.is_success()));
//! # Ok(())
//! # }
//! ```
//!
//! - [`params`]: Table I and its validation.
//! - [`geometry`]: eqs (1)–(3), every body as ξ + Σ a_k d(Θ_k) (+ l_p e(β)).
//! - [`dynamics`]: the full M(q), C q̇ + G and generalized forces, and the reduced model of eq (9);
//!   [`inspect`]: both evaluated at one state given as JSON.
//! - [`plant`]: state, fixed-step RK4, hooks that acquire and release objects.
//! - [`trajectory`], [`mission`]: the avian swoop of eq (18) and the missions that plan it;
//!   [`route`]: the commanded manoeuvres flown instead (goto, Land, Return).
//! - [`control`] (`aismc`, `pd`), [`allocation`], [`attitude`]: the chain controllers, thrust
//!   allocation and the MAV attitude loop.
//! - [`scenario`]: everything a run needs, its validation and when it ends.
//! - [`simulation`]: the closed loop, its control source, events and exit statuses.
//! - [`run`]: a run stepped to its end, sampled and summarised; [`campaign`]: the samples of a
//!   Monte-Carlo campaign, each a pure function of the campaign and its index.
//! - [`wind`]: the air: a mean wind, Dryden turbulence and "1 − cosine" gusts; the plant's drag
//!   makes it act ([`dynamics`]).
//! - [`tracker`]: a simulated tracker of the target, its fixes noisy and late as configured.
//! - [`rule`]: the interval a number must lie in, checked and said one way everywhere.
//! - [`wire`]: a sample's parts in the protocol's state types, never NaN.
//! - [`faults`]: injected faults (motors, attitude loops, loads, sensors, data link), their
//!   schedule and combined effect.

pub mod allocation;
pub mod attitude;
pub mod campaign;
mod capture;
pub mod control;
pub mod dynamics;
pub mod faults;
pub mod fence;
pub mod geometry;
pub mod inspect;
mod intercept;
mod limits;
pub mod mission;
pub mod objects;
pub mod params;
pub mod plant;
pub mod route;
pub mod rule;
pub mod run;
pub mod scenario;
mod sensors;
pub mod simulation;
pub mod tracker;
pub mod trajectory;
pub mod wind;
pub mod wire;
