//! mluas-record: recordings of a run that the tools robotics people already use read as they are.
//!
//! **What this crate owns:** the topics a run is recorded on and how each sample becomes a message
//! on each ([`channels`]), the chain drawn in 3-D in Foxglove's well-known schemas ([`scene`]), the
//! JSON Schemas of the JSON topics ([`schema`]), the MCAP file ([`file`]), a recording read back
//! for replay ([`playback`]) and as the dashboard's state at any moment of it ([`moment`]), and a
//! MAVLink tlog as MCAP ([`tlog`]). The topics hang off a Foxglove SDK `Context`, so any of its
//! sinks (an MCAP file, a live WebSocket view) gets the same messages. **What it must not touch:**
//! the loop's timing: a caller logs from a thread of its own.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use mluas_record::{Item, Recording, Setup};
//! use mluas_sim::scenario::ScenarioConfig;
//!
//! let cfg = ScenarioConfig::default();
//! let mut rec = Recording::create("run.mcap".as_ref(), Setup::new(&cfg), &Default::default())?;
//! mluas_sim::run::run_observed(cfg, 100.0, 0.01, |sample, events| {
//!     for e in events {
//!         rec.channels.log(&Item::Event { run: 1, event: e.clone() });
//!     }
//!     rec.channels.sample(1, sample, 0.0);
//! })?;
//! rec.close()?;
//! # Ok(())
//! # }
//! ```

pub mod channels;
pub mod file;
pub mod moment;
pub mod playback;
pub mod scene;
pub mod schema;
pub mod tlog;

pub use channels::{Channels, ControlTelemetry, Item, SCENE_RATE, Setup};
pub use file::{RecordError, Recording};
pub use moment::Moments;
pub use playback::{Playhead, Tape, TapeError};
pub use tlog::{Converted, convert_tlog};
