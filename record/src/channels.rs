//! Every topic of a recording (and of a live view: the same [`Channels`] on any Foxglove sink),
//! and how one sample of a run becomes a message on each. Message times are sim time.
//!
//! | topic | schema | encoding | when |
//! |---|---|---|---|
//! | `/chain/state` | `ChainTelemetry` (as on Zenoh) | JSON | every sample |
//! | `/mav{i}/telemetry`, i = 1..4 | `MavTelemetry` (as on Zenoh) | JSON | every sample |
//! | `/payload{j}/state`, j = 1..3 | `PayloadTelemetry` (as on Zenoh) | JSON | every sample |
//! | `/control` | [`ControlTelemetry`]: e, u, η, σ, ρ, f_max | JSON | every sample |
//! | `/mission` | `ActiveMission` (as on Zenoh) | JSON | at its start and each re-plan |
//! | `/events` | `foxglove.Log`, the event as JSON | protobuf | each event |
//! | `/tf` | `foxglove.FrameTransforms` | protobuf | a sample each 1/[`Setup::scene_rate`] s |
//! | `/mavs/poses` | `foxglove.PosesInFrame` | protobuf | the same samples as `/tf` |
//! | `/scene` | `foxglove.SceneUpdate` | protobuf | the same samples as `/tf`; the swoop with each mission |
//! | `/mavlink/{sysid}/{MESSAGE}` | `mavlink.{MESSAGE}`, decoded as `convert` does | JSON | each frame sent or received (served) |

use std::sync::Arc;

use foxglove::messages::{FrameTransforms, Log, PosesInFrame, SceneUpdate, log};
use foxglove::{Context, Encode, FoxgloveError, PartialMetadata, RawChannel, Schema};
use mluas_protocol::events::Event;
use mluas_protocol::mission::ActiveMission;
use mluas_protocol::state::ChainVector;
use mluas_protocol::streams::{ChainTelemetry, MavTelemetry, PayloadTelemetry};
use mluas_sim::params::PlantParams;
use mluas_sim::scenario::ScenarioConfig;
use mluas_sim::simulation::Sample;
use mluas_sim::wire::{self, Bodies, chain_vector, finite};
use serde::{Deserialize, Serialize};

use crate::scene::{self, timestamp};
use crate::tlog::{Logged, MavlinkTopics};

/// The controller's internals at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ControlTelemetry {
    /// Sim time, s.
    pub sim_time: f64,
    /// Sample number on this topic, from 1.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// e = q − q^d.
    pub tracking_error: ChainVector,
    /// u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3], N and N·m.
    pub control: ChainVector,
    /// The AISMC's adaptive gains η (absent for the other controllers).
    pub adaptive_gains: Option<ChainVector>,
    /// The AISMC's sliding variable σ = ė + Λe + ε (eq 11; absent for the other controllers).
    pub sliding_variable: Option<ChainVector>,
    /// ρ = M q̈ + C q̇ + G − Q: what the payloads and friction do to the chain (ERRATA §7).
    pub disturbance: ChainVector,
    /// f_max: each MAV's thrust limit, N (the allocation saturates at it; 0 in a recording made
    /// before it was logged).
    #[serde(default)]
    pub thrust_limit: f64,
}

/// One topic: a channel with its schema, whose messages the caller encodes into a buffer it
/// reuses (JSON, or protobuf for Foxglove's well-known schemas).
struct Topic {
    channel: Arc<RawChannel>,
}

impl Topic {
    /// A JSON topic of `T`, with `T`'s JSON Schema.
    fn json<T: utoipa::ToSchema>(ctx: &Arc<Context>, topic: &str) -> Result<Self, FoxgloveError> {
        let schema = Schema::new(T::name(), "jsonschema", crate::schema::of::<T>());
        let channel = ctx.channel_builder(topic).message_encoding("json").schema(schema).build_raw()?;
        Ok(Self { channel })
    }

    /// JSON topics 1..=N of `T`, named by `topic`.
    fn numbered<T: utoipa::ToSchema, const N: usize>(
        ctx: &Arc<Context>,
        topic: impl Fn(usize) -> String,
    ) -> Result<[Self; N], FoxgloveError> {
        let topics = (1..=N).map(|k| Self::json::<T>(ctx, &topic(k))).collect::<Result<Vec<_>, _>>()?;
        topics.try_into().map_err(|_| FoxgloveError::ValueError(format!("{N} topics")))
    }

    /// A topic in the well-known schema `T` (protobuf).
    fn well_known<T: Encode>(ctx: &Arc<Context>, topic: &str) -> Result<Self, FoxgloveError> {
        let channel = ctx
            .channel_builder(topic)
            .message_encoding(T::get_message_encoding())
            .schema(T::get_schema())
            .build_raw()?;
        Ok(Self { channel })
    }

    fn json_message<T: Serialize>(&self, buf: &mut Vec<u8>, msg: &T, ns: u64) {
        if !self.channel.has_sinks() {
            return;
        }
        buf.clear();
        if serde_json::to_writer(&mut *buf, msg).is_ok() {
            self.channel.log_with_meta(buf, PartialMetadata::with_log_time(ns));
        }
    }

    fn message<T: Encode>(&self, buf: &mut Vec<u8>, msg: &T, ns: u64) {
        if !self.channel.has_sinks() {
            return;
        }
        buf.clear();
        if msg.encode(buf).is_ok() {
            self.channel.log_with_meta(buf, PartialMetadata::with_log_time(ns));
        }
    }
}

/// How often a recording draws the chain in 3-D by default (`/tf`, `/mavs/poses`, `/scene`), Hz
/// of sim time: a screen's rate, the live view's (`foxglove.rate`). Every other topic has every
/// sample. The 3-D topics are 40 % of a sample's bytes and of its writer's time.
pub const SCENE_RATE: f64 = 50.0;

/// The plant's geometry and limits a recording draws with, and how often.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// Table I (l_l, l_p: where the bodies are).
    pub plant: PlantParams,
    /// f_max, N (the length of a thrust arrow at its limit).
    pub f_max: f64,
    /// The 3-D topics at most this often, Hz of sim time (the first sample of each 1/rate s);
    /// none, or not a positive number: every sample.
    pub scene_rate: Option<f64>,
}

impl Setup {
    /// The chain of `cfg`, drawn in 3-D at [`SCENE_RATE`].
    pub fn new(cfg: &ScenarioConfig) -> Self {
        Self { plant: cfg.plant, f_max: cfg.allocation.f_max, scene_rate: Some(SCENE_RATE) }
    }

    /// The same, drawn in 3-D at `rate` Hz (none: every sample).
    #[must_use]
    pub fn scene_rate(self, rate: Option<f64>) -> Self {
        Self { scene_rate: rate, ..self }
    }

    /// 1/[`Setup::scene_rate`], ns (0: every sample).
    fn scene_period(&self) -> u64 {
        self.scene_rate.filter(|r| r.is_finite() && *r > 0.0).map_or(0, |r| scene::nanos(1.0 / r))
    }
}

/// What a served run gives a recording or a live view to log, in the order it happened.
#[derive(Debug, Clone)]
pub enum Item {
    /// Sample `sample` of run `run`, published by the loop at Unix time `wall_clock`, s.
    Sample {
        /// Run number.
        run: u64,
        /// The sample.
        sample: Box<Sample>,
        /// Unix time the loop published it, s.
        wall_clock: f64,
    },
    /// An event of run `run`.
    Event {
        /// Run number.
        run: u64,
        /// The event.
        event: Event,
    },
    /// A mission accepted (a new run's or a re-plan).
    Mission(Box<ActiveMission>),
    /// A MAVLink frame sent or received, as the tlog has it (logged at the latest log time).
    Frame(Vec<u8>),
}

impl Item {
    /// The run it belongs to (none for a frame: the link outlives runs).
    pub fn run(&self) -> Option<u64> {
        match self {
            Item::Sample { run, .. } | Item::Event { run, .. } => Some(*run),
            Item::Mission(m) => Some(m.run),
            Item::Frame(_) => None,
        }
    }
}

/// Every topic, on one context.
pub struct Channels {
    setup: Setup,
    chain: Topic,
    mavs: [Topic; 4],
    payloads: [Topic; 3],
    control: Topic,
    mission: Topic,
    events: Topic,
    tf: Topic,
    poses: Topic,
    scene: Topic,
    /// `/mavlink/{system id}/{MESSAGE}`, opened as frames come ([`Item::Frame`]).
    mavlink: MavlinkTopics,
    seq: u64,
    buf: Vec<u8>,
    /// Log time = sim time + this, ns: a served recording's later runs continue after its earlier
    /// ones ([`Channels::next_run`]); 0 for a headless run.
    offset: u64,
    /// The latest log time given, ns.
    latest: u64,
    /// The run of the latest [`Item`] logged.
    run: Option<u64>,
    /// 1/[`Setup::scene_rate`], ns (0: every sample).
    scene_period: u64,
    /// The 1/rate interval of log time of the latest sample drawn in 3-D (none yet in this run).
    scene_slot: Option<u64>,
}

impl Channels {
    /// Every topic on `ctx`, for a chain built as `setup` says.
    pub fn new(ctx: &Arc<Context>, setup: Setup) -> Result<Self, FoxgloveError> {
        Ok(Self {
            setup,
            chain: Topic::json::<ChainTelemetry>(ctx, "/chain/state")?,
            mavs: Topic::numbered::<MavTelemetry, 4>(ctx, |i| format!("/mav{i}/telemetry"))?,
            payloads: Topic::numbered::<PayloadTelemetry, 3>(ctx, |j| format!("/payload{j}/state"))?,
            control: Topic::json::<ControlTelemetry>(ctx, "/control")?,
            mission: Topic::json::<ActiveMission>(ctx, "/mission")?,
            events: Topic::well_known::<Log>(ctx, "/events")?,
            tf: Topic::well_known::<FrameTransforms>(ctx, "/tf")?,
            poses: Topic::well_known::<PosesInFrame>(ctx, "/mavs/poses")?,
            scene: Topic::well_known::<SceneUpdate>(ctx, "/scene")?,
            mavlink: MavlinkTopics::new(ctx),
            seq: 0,
            buf: Vec::with_capacity(4096),
            offset: 0,
            latest: 0,
            run: None,
            scene_period: setup.scene_period(),
            scene_slot: None,
        })
    }

    /// A new run begins (its sim time starts again at 0): its messages go after everything
    /// logged so far, 1 ms after the latest.
    pub fn next_run(&mut self) {
        self.offset = self.latest.saturating_add(1_000_000);
        self.scene_slot = None;
    }

    /// Logs `item`, a later run's after everything logged so far ([`Channels::next_run`]).
    pub fn log(&mut self, item: &Item) {
        if let Some(run) = item.run() {
            if self.run.is_some_and(|r| r < run) {
                self.next_run();
            }
            self.run = Some(self.run.map_or(run, |r| r.max(run)));
        }
        match item {
            Item::Sample { run, sample, wall_clock } => self.sample(*run, sample, *wall_clock),
            Item::Event { run, event } => self.event(*run, event),
            Item::Mission(m) => self.mission(0.0, m),
            Item::Frame(bytes) => drop(self.frame(bytes)),
        }
    }

    /// A MAVLink frame on its `/mavlink/{system id}/{MESSAGE}` topic, at the latest log time
    /// (frames carry no sim time). One not decoded is dropped; `false` says so.
    pub fn frame(&mut self, bytes: &[u8]) -> bool {
        matches!(self.mavlink.log(bytes, self.latest), Ok(Logged::Message))
    }

    /// The latest log time given, ns (sim time, with the offset of the runs before).
    pub fn latest(&self) -> u64 {
        self.latest
    }

    /// The log time of sim time `t`, ns: never before the latest given (a served run's notices
    /// and samples come by different paths).
    fn log_time(&mut self, t: f64) -> u64 {
        let ns = scene::nanos(t).saturating_add(self.offset).max(self.latest);
        self.latest = self.latest.max(ns);
        ns
    }

    /// Sample `s` of run `run` on every per-sample topic, and on the 3-D ones when it is the first
    /// of its 1/[`Setup::scene_rate`] s (`wall_clock`: the Unix time the loop published it, s; 0 in
    /// a headless run).
    pub fn sample(&mut self, run: u64, s: &Sample, wall_clock: f64) {
        self.seq += 1;
        let ns = self.log_time(s.t);
        let drawn = self.scene_due(ns);
        let (seq, buf) = (self.seq, &mut self.buf);
        let sim_time = finite(s.t);
        let b = Bodies::at(s, &self.setup.plant);
        let chain = ChainTelemetry {
            sim_time,
            seq,
            run,
            phase: s.phase,
            chain: wire::chain(s),
            reference: wire::reference(s),
            tracking_error: chain_vector(&s.error),
            control: chain_vector(&s.u),
            wind: [finite(s.air.x), finite(s.air.y)],
            active_faults: s.faults_active,
        };
        self.chain.json_message(buf, &chain, ns);
        for (i, topic) in self.mavs.iter().enumerate() {
            topic.json_message(buf, &MavTelemetry { sim_time, wall_clock, seq, run, mav: b.mav(s, i) }, ns);
        }
        for (j, topic) in self.payloads.iter().enumerate() {
            topic.json_message(buf, &PayloadTelemetry { sim_time, seq, run, payload: b.payload(s, j) }, ns);
        }
        let control = ControlTelemetry {
            sim_time,
            seq,
            run,
            tracking_error: chain.tracking_error,
            control: chain.control,
            adaptive_gains: s.gains.as_ref().map(chain_vector),
            sliding_variable: s.sigma.as_ref().map(chain_vector),
            disturbance: chain_vector(&s.rho),
            thrust_limit: finite(self.setup.f_max),
        };
        self.control.json_message(buf, &control, ns);
        if !drawn {
            return;
        }
        self.tf.message(buf, &scene::transforms(s, &b), ns);
        self.poses.message(buf, &scene::mav_poses(s, &b), ns);
        self.scene.message(buf, &scene::chain(s, &b, &self.setup.plant, self.setup.f_max), ns);
    }

    /// Whether the sample at log time `ns` is drawn in 3-D: the first of its 1/rate interval.
    fn scene_due(&mut self, ns: u64) -> bool {
        let Some(slot) = ns.checked_div(self.scene_period) else {
            return true; // every sample
        };
        let due = self.scene_slot.is_none_or(|last| slot > last);
        if due {
            self.scene_slot = Some(slot);
        }
        due
    }

    /// A mission accepted at sim time `t`: on `/mission`, and its swoop on `/scene`.
    pub fn mission(&mut self, t: f64, m: &ActiveMission) {
        let ns = self.log_time(t);
        self.mission.json_message(&mut self.buf, m, ns);
        self.scene.message(&mut self.buf, &scene::swoop(t, m), ns);
    }

    /// An event of run `run`, as a log line (a miss, a fence breach, a fault or an unsuccessful
    /// exit as a warning).
    pub fn event(&mut self, run: u64, e: &Event) {
        let (ts, _) = timestamp(e.t());
        let ns = self.log_time(e.t());
        let warning = match e {
            Event::Miss { .. }
            | Event::FenceBreach { .. }
            | Event::FaultInjected { .. }
            | Event::InterceptAborted { .. } => true,
            Event::Exit { status } => !status.is_success(),
            _ => false,
        };
        let level = if warning { log::Level::Warning } else { log::Level::Info };
        let msg = Log {
            timestamp: Some(ts),
            level: level as i32,
            message: serde_json::to_string(e).unwrap_or_default(),
            name: format!("run {run}: {}", e.kind()),
            ..Default::default()
        };
        self.events.message(&mut self.buf, &msg, ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channels(rate: Option<f64>) -> Channels {
        Channels::new(&Context::new(), Setup::new(&ScenarioConfig::default()).scene_rate(rate)).unwrap()
    }

    #[test]
    fn the_3d_topics_take_the_first_sample_of_each_interval_and_each_new_run_starts_drawn() {
        let ms = 1_000_000;
        let mut c = channels(Some(50.0));
        let drawn: Vec<bool> = [0, 10, 20, 30, 39, 40, 61].map(|t| c.scene_due(t * ms)).into();
        assert_eq!(drawn, [true, false, true, false, false, true, true]);
        // A later run's first sample is drawn, even in the interval of the run before's last.
        c.latest = 61 * ms;
        c.next_run();
        assert!(c.scene_due(c.offset) && !c.scene_due(c.offset + 5 * ms));
        // None, zero or not a number: every sample.
        for rate in [None, Some(0.0), Some(f64::NAN)] {
            let mut c = channels(rate);
            assert!([0, 1, 1, 2].iter().all(|&t| c.scene_due(t)), "{rate:?}");
        }
    }
}
