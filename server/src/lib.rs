//! mluas-server: a co-simulation service for the ML-UAS flying kinematic chain of Castillo et al.,
//! "Modeling and Control of an Aerial Multi-Cargo System" (ECC 2019), with the corrections of
//! `shared/paper/ERRATA.md`.
//!
//! - [`sim`]: the pure physics core (no I/O, no async).
//! - [`config`]: the TOML configuration file.
//! - [`inspect`]: the `inspect` command, which evaluates the model at one state.
//! - [`run`]: headless runs as fast as possible, with their CSV and summary.
//! - [`plots`]: the PNG figures of a run or a comparison (Figs 4–9).
//! - [`realtime`]: the real-time loop thread that owns the simulation during `serve`.
//! - [`snapshot`]: what the loop publishes after each step, and its wire form.
//! - [`http`]: the HTTP API and `/metrics`.
//! - [`mavlink`]: the MAVLink ground-station interface (four vehicles on one UDP endpoint).
//! - [`streams`]: the Zenoh telemetry, queryables, liveliness and lockstep link.
//! - [`serve`]: starting and stopping the loop and its services.

pub mod config;
pub mod http;
pub mod inspect;
pub mod mavlink;
pub mod plots;
pub mod realtime;
pub mod run;
pub mod serve;
pub mod sim;
pub mod snapshot;
pub mod streams;
