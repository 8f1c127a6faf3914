//! mluas-server: a co-simulation service for the ML-UAS flying kinematic chain of Castillo et al.,
//! "Modeling and Control of an Aerial Multi-Cargo System" (ECC 2019), with the corrections of
//! `shared/paper/ERRATA.md`.
//!
//! - [`sim`]: the pure physics core (no I/O, no async).
//! - [`inspect`]: the `inspect` command, which evaluates the model at one state.
//! - [`run`]: headless runs as fast as possible, with their CSV and summary.

pub mod inspect;
pub mod run;
pub mod sim;
