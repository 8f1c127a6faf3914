//! mluas-record: recordings of a run that the tools robotics people already use read as they are.
//!
//! **What this crate owns:** the topics a run is recorded on and how each sample becomes a message
//! on each ([`channels`]), the chain drawn in 3-D in Foxglove's well-known schemas ([`scene`]), the
//! JSON Schemas of the JSON topics ([`schema`]), the MCAP file ([`file`]), a recording read back
//! for replay ([`playback`]) and a MAVLink tlog as MCAP ([`tlog`]). The topics hang off a
//! Foxglove SDK `Context`, so any of its sinks (an MCAP file, a live WebSocket view) gets the same
//! messages. **What it must not touch:** the loop's timing: a caller logs from a thread of its own.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use mluas_record::{Setup, write_run, RunRecord};
//! use mluas_sim::scenario::{RunLength, ScenarioConfig};
//! use mluas_sim::simulation::Simulation;
//!
//! let cfg = ScenarioConfig::default();
//! let out = mluas_sim::run::run(cfg.clone(), 100.0, 0.01)?;
//! let sim = Simulation::new(cfg.clone(), RunLength::fixed(100.0)?)?;
//! let mission = mluas_sim::wire::active_mission(&sim, 1, mluas_protocol::mission::MissionStart::NewRun);
//! let setup = Setup { plant: cfg.plant, f_max: cfg.allocation.f_max };
//! let run = RunRecord { run: 1, mission: &mission, samples: &out.samples, events: &out.events };
//! write_run("run.mcap".as_ref(), setup, &Default::default(), &run)?;
//! # Ok(())
//! # }
//! ```

pub mod channels;
pub mod file;
pub mod playback;
pub mod scene;
pub mod schema;
pub mod tlog;

pub use channels::{Channels, ControlTelemetry, Item, Setup};
pub use file::{RecordError, Recording, RunRecord, write_run};
pub use playback::{Playhead, Tape, TapeError};
pub use tlog::{Converted, convert_tlog};
