//! mluas-server: a co-simulation service for the ML-UAS flying kinematic chain of Castillo et al.,
//! "Modeling and Control of an Aerial Multi-Cargo System" (ECC 2019), with the corrections of
//! `shared/paper/ERRATA.md`.
//!
//! - [`sim`]: the pure physics core (no I/O, no async).
//! - [`config`]: the TOML configuration file.
//! - [`inspect`]: the `inspect` command, which evaluates the model at one state.
//! - [`run`]: headless runs as fast as possible, with their CSV and summary.
//! - [`plots`]: the PNG figures of a run or a comparison (Figs 4–9).

pub mod config;
pub mod inspect;
pub mod plots;
pub mod run;
pub mod sim;
