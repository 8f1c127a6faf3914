//! mluas-server: the co-simulation service around the pure core of `mluas-sim` (the ML-UAS flying
//! kinematic chain of Castillo et al., "Modeling and Control of an Aerial Multi-Cargo System",
//! ECC 2019, with the corrections of `docs/ERRATA.md`).
//!
//! The flow is one way: the loop steps the simulation and publishes; the services read and queue
//! commands; no service imports another.
//!
//! - [`config`]: the TOML configuration file, one table per service, each validating itself;
//!   [`config::access`]: who may change the simulation, over every interface.
//! - [`realtime`]: the real-time loop thread that owns the simulation during `serve`.
//! - [`snapshot`]: what the loop publishes after each step, and its wire form.
//! - [`problem`]: problem bodies and strict JSON parsing, shared by every interface.
//! - [`metrics`]: the registry each service adds its metric source to.
//! - [`supervise`]: service tasks under supervision (a panic is logged, counted and restarted).
//! - [`health`]: what the server says of its own health.
//! - [`http`]: the HTTP API and `/metrics`; [`dashboard`]: the live web page at `/`.
//! - [`mavlink`]: the MAVLink ground-station interface (four vehicles on one UDP endpoint, and TCP).
//! - [`streams`]: the Zenoh telemetry, queryables, liveliness and lockstep link.
//! - [`lockstep_udp`]: the lockstep link over UDP (no Zenoh on the controller's side).
//! - [`recording`]: what is served, recorded as MCAP (`serve --record`); [`rotation`]: the old
//!   files kept beside a log or recording; [`writer`]: the thread each of them writes on.
//! - [`foxglove_view`]: the live view in Foxglove (`serve --foxglove`); [`follow`]: what it and the
//!   recording hear of the loop.
//! - [`replay`]: a recording served to Foxglove with play, pause, speed and seek (`replay`).
//! - [`serve`]: starting and stopping the loop and its services.
//!
//! The headless commands (runs, figures, campaigns) are `mluas-batch`'s; the command line that
//! calls both is `mluas-cli`.

pub mod config;
pub(crate) mod dashboard;
pub(crate) mod follow;
pub(crate) mod foxglove_view;
pub(crate) mod health;
pub(crate) mod history;
pub(crate) mod http;
pub(crate) mod lockstep_udp;
pub(crate) mod mavlink;
pub(crate) mod metrics;
pub(crate) mod problem;
pub(crate) mod realtime;
pub(crate) mod recording;
pub mod replay;
pub(crate) mod rotation;
pub mod serve;
pub(crate) mod snapshot;
pub(crate) mod streams;
pub(crate) mod supervise;
pub(crate) mod writer;
