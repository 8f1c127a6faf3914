//! mluas-batch: mluas without a clock. Headless runs of a scenario with their files and figures,
//! and Monte-Carlo campaigns on every core with their reports, over the
//! pure core of `mluas-sim`. The command line (`mluas-server run`, `compare`, `inspect`,
//! `campaign`) calls it; the real-time service (`mluas-server`, the library) does not.
//!
//! **What it must not touch:** the services (no HTTP, MAVLink or Zenoh here) and any global
//! state: a campaign is stopped through the flag its caller hands it.
//!
//! - [`run`]: a run stepped to its end, its `timeseries.csv` and `summary.json`.
//! - [`plots`]: the figures of a run, and the fonts and colours every figure shares.
//! - [`campaign`]: campaigns, their record, results, report and figures.

pub mod campaign;
pub mod plots;
pub mod run;
