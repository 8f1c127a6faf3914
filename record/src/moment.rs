//! A recorded moment as the HTTP [`State`] the dashboard draws, so that `replay` serves a
//! recording to the dashboard as the server served the run: assembled from the topics of
//! [`crate::channels`] (the chain, each MAV and payload, the controller, the mission and the
//! events) as of a place on a [`Tape`].
//!
//! What a recording does not hold is said, not guessed: `steps` is 0 and `loop_stats` are zeros
//! (the loop that stepped it is gone), `target` is none, the faults are the ones the events told
//! (no pending ones), and the wind's setting is the last `wind_changed` of the run (else the
//! default; its velocity at the chain is as recorded). `mode` and `clock` are the replay's: its
//! status and its speed.

use mluas_protocol::ExitStatus;
use mluas_protocol::disturbance::{FaultPhase, FaultRecord, WindConfig, WindState};
use mluas_protocol::events::Event;
use mluas_protocol::mission::ActiveMission;
use mluas_protocol::state::{Clock, ClockKind, LoopStats, MavState, PayloadState, RunMode, State};
use mluas_protocol::streams::{ChainTelemetry, MavTelemetry, PayloadTelemetry};
use serde::de::DeserializeOwned;

use foxglove::Decode;
use foxglove::messages::Log;

use crate::ControlTelemetry;
use crate::playback::{Status, Tape};
use crate::scene::nanos;

/// Something the run told, as its event stream names it.
#[derive(Debug, Clone, PartialEq)]
pub enum Said {
    /// An event of the run.
    Event(Event),
    /// A mission accepted (a run's start or a re-plan).
    Mission(Box<ActiveMission>),
}

impl Said {
    /// Its name on the event stream (`pick`, `exit`, `mission`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Said::Event(e) => e.kind(),
            Said::Mission(_) => "mission",
        }
    }

    /// Its data on the event stream, JSON.
    pub fn json(&self) -> String {
        match self {
            Said::Event(e) => serde_json::to_string(e),
            Said::Mission(m) => serde_json::to_string(m),
        }
        .unwrap_or_else(|_| "null".into())
    }
}

/// One thing told, where it is on the tape.
#[derive(Debug, Clone, PartialEq)]
pub struct Told {
    /// Its message's index on the tape.
    pub at: usize,
    /// Its run.
    pub run: u64,
    /// What.
    pub said: Said,
}

/// How the replay plays, for the state's `mode` and `clock`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Playing {
    /// The playhead's status.
    pub status: Status,
    /// × real time.
    pub speed: f64,
}

/// Where each of the dashboard's topics is on a tape (indices of its messages, in order), and
/// what the run told, decoded once.
#[derive(Debug, Clone, Default)]
pub struct Moments {
    chain: Vec<usize>,
    mavs: [Vec<usize>; 4],
    payloads: [Vec<usize>; 3],
    control: Vec<usize>,
    told: Vec<Told>,
    /// Messages on `/events` or `/mission` that did not decode.
    pub undecoded: usize,
}

impl Moments {
    /// The moments of `tape`; none if it is not an mluas recording (it has no `/chain/state`).
    pub fn of(tape: &Tape) -> Option<Self> {
        let find = |topic: &str| tape.tracks.iter().position(|t| t.topic == topic);
        let chain = find("/chain/state")?;
        let mavs: [Option<usize>; 4] = core::array::from_fn(|i| find(&format!("/mav{}/telemetry", i + 1)));
        let payloads: [Option<usize>; 3] =
            core::array::from_fn(|j| find(&format!("/payload{}/state", j + 1)));
        let (control, mission, events) = (find("/control"), find("/mission"), find("/events"));
        let mut m = Self::default();
        for (k, msg) in tape.messages.iter().enumerate() {
            let track = Some(msg.track);
            if msg.track == chain {
                m.chain.push(k);
            } else if let Some(i) = mavs.iter().position(|&t| t == track) {
                m.mavs[i].push(k);
            } else if let Some(j) = payloads.iter().position(|&t| t == track) {
                m.payloads[j].push(k);
            } else if track == control {
                m.control.push(k);
            } else if track == mission || track == events {
                let told = if track == mission { mission_at(k, &msg.data) } else { event_at(k, &msg.data) };
                match told {
                    Some(t) => m.told.push(t),
                    None => m.undecoded += 1,
                }
            }
        }
        Some(m)
    }

    /// What was told before message `at`, in order, from message `from` on.
    pub fn told(&self, from: usize, at: usize) -> &[Told] {
        let (a, b) = (self.told.partition_point(|t| t.at < from), self.told.partition_point(|t| t.at < at));
        &self.told[a..b.max(a)]
    }

    /// The mission flown as of message `at`: the last told before it (else the first).
    pub fn mission(&self, at: usize) -> Option<&ActiveMission> {
        fn mission(t: &Told) -> Option<&ActiveMission> {
            match &t.said {
                Said::Mission(m) => Some(m),
                Said::Event(_) => None,
            }
        }
        self.told(0, at).iter().rev().find_map(mission).or_else(|| self.told.iter().find_map(mission))
    }

    /// The run of the latest sample before message `at`.
    pub fn run(&self, tape: &Tape, at: usize) -> Option<u64> {
        last(&self.chain, at).and_then(|k| json::<ChainTelemetry>(tape, k)).map(|c| c.run)
    }

    /// The state as of just before message `at` (none before the first sample).
    pub fn state(&self, tape: &Tape, at: usize, playing: Playing) -> Option<State> {
        let k = last(&self.chain, at)?;
        self.state_of(tape, k, playing)
    }

    /// Up to `most` states of the run at `at`, `spacing` s of sim time apart, over the `window` s
    /// before it, oldest first, ending with the one at `at`. Found by log time (sim time plus the
    /// run's offset, so the same spacing), a binary search a state: a history of a 1 kHz
    /// recording costs what one of a 10 Hz one does.
    pub fn recent(
        &self,
        tape: &Tape,
        at: usize,
        playing: Playing,
        window: f64,
        spacing: f64,
        most: usize,
    ) -> Vec<State> {
        let log = |i: usize| tape.messages[self.chain[i]].log_time;
        let Some(mut hi) = self.chain.partition_point(|&k| k < at).checked_sub(1) else { return Vec::new() };
        let Some(latest) = json::<ChainTelemetry>(tape, self.chain[hi]) else { return Vec::new() };
        let (end, window, spacing) = (log(hi), nanos(window), nanos(spacing));
        let mut picked = vec![self.chain[hi]];
        while picked.len() < most {
            // The latest sample at least `spacing` before the last picked (2 ns for rounding).
            let limit = log(hi).saturating_sub(spacing).saturating_add(2);
            let Some(i) =
                self.chain[..hi].partition_point(|&k| tape.messages[k].log_time <= limit).checked_sub(1)
            else {
                break;
            };
            if end - log(i) > window.saturating_add(2)
                || json::<ChainTelemetry>(tape, self.chain[i]).is_none_or(|c| c.run != latest.run)
            {
                break;
            }
            picked.push(self.chain[i]);
            hi = i;
        }
        picked.iter().rev().filter_map(|&k| self.state_of(tape, k, playing)).collect()
    }

    /// The state of the sample at chain message `k`.
    fn state_of(&self, tape: &Tape, k: usize, playing: Playing) -> Option<State> {
        let chain = json::<ChainTelemetry>(tape, k)?;
        // The sample's messages share its log time, the chain's first among them.
        let t = tape.messages[k].log_time;
        let at = tape.index_at(t.saturating_add(1));
        let latest = |list: &[usize]| last(list, at).filter(|&i| tape.messages[i].log_time == t);
        let mav = |i: usize| latest(&self.mavs[i]).and_then(|m| json::<MavTelemetry>(tape, m));
        let mavs: [Option<MavTelemetry>; 4] = core::array::from_fn(mav);
        let payloads: [PayloadState; 3] = core::array::from_fn(|j| {
            let p = latest(&self.payloads[j]).and_then(|m| json::<PayloadTelemetry>(tape, m));
            p.map_or(PayloadState { index: j + 1, ..Default::default() }, |p| p.payload)
        });
        let control = latest(&self.control).and_then(|m| json::<ControlTelemetry>(tape, m));
        let run = chain.run;
        let told = self.told(0, at);
        let mission = self.mission(at)?;
        let events = told.iter().filter(|t| t.run == run).filter_map(|t| match &t.said {
            Said::Event(e) => Some(e),
            Said::Mission(_) => None,
        });
        let Fold { exit, faults, wind } = Fold::of(events);
        let status = if exit.is_some() { Status::Ended } else { playing.status };
        let mode = match status {
            Status::Playing => RunMode::Running,
            Status::Paused => RunMode::Paused,
            Status::Ended => RunMode::Ended,
        };
        Some(State {
            sim_time: chain.sim_time,
            wall_clock: mavs[0].as_ref().map_or(0.0, |m| m.wall_clock),
            run,
            steps: 0,
            mode,
            clock: Clock { kind: ClockKind::Scaled, time_scale: playing.speed },
            real_time_factor: if mode == RunMode::Running { playing.speed } else { 0.0 },
            phase: chain.phase,
            mission: mission.mission,
            controller: mission.controller,
            allocation: mission.allocation,
            exit_status: exit,
            chain: chain.chain,
            mavs: core::array::from_fn(|i| {
                mavs[i].as_ref().map_or(MavState { index: i + 1, ..MavState::default() }, |m| m.mav)
            }),
            payloads,
            reference: chain.reference,
            tracking_error: chain.tracking_error,
            control: chain.control,
            adaptive_gains: control.and_then(|c| c.adaptive_gains),
            thrust_limit: control.map_or(0.0, |c| c.thrust_limit),
            wind: WindState { config: wind, velocity: chain.wind },
            faults,
            target: None,
            loop_stats: LoopStats::default(),
        })
    }
}

/// What a run's events say of its state so far.
struct Fold {
    exit: Option<ExitStatus>,
    faults: Vec<FaultRecord>,
    wind: WindConfig,
}

impl Fold {
    /// The most faults a state lists (as the server's does).
    const MAX_FAULTS: usize = 16;

    fn of<'a>(events: impl Iterator<Item = &'a Event>) -> Self {
        let mut f = Self { exit: None, faults: Vec::new(), wind: WindConfig::default() };
        for e in events {
            match e {
                Event::Exit { status } => f.exit = Some(status.clone()),
                Event::WindChanged { wind, .. } => f.wind = wind.clone(),
                Event::FaultInjected { id, fault, .. } => {
                    f.faults.retain(|r| r.id != *id);
                    f.faults.push(FaultRecord { id: *id, fault: *fault, phase: FaultPhase::Active });
                }
                Event::FaultCleared { id, fault, .. } => {
                    f.faults.retain(|r| r.id != *id);
                    f.faults.push(FaultRecord { id: *id, fault: *fault, phase: FaultPhase::Cleared });
                }
                _ => {}
            }
        }
        // Every active one, then the latest cleared, as many as a state lists.
        let (mut active, cleared): (Vec<_>, Vec<_>) =
            f.faults.drain(..).partition(|r| r.phase == FaultPhase::Active);
        let room = Self::MAX_FAULTS.saturating_sub(active.len());
        active.extend(cleared.iter().skip(cleared.len().saturating_sub(room)));
        f.faults = active;
        f
    }
}

/// The last of `list` before `at`.
fn last(list: &[usize], at: usize) -> Option<usize> {
    list.partition_point(|&k| k < at).checked_sub(1).map(|i| list[i])
}

fn json<T: DeserializeOwned>(tape: &Tape, k: usize) -> Option<T> {
    serde_json::from_slice(&tape.messages[k].data).ok()
}

fn mission_at(at: usize, data: &[u8]) -> Option<Told> {
    let m: ActiveMission = serde_json::from_slice(data).ok()?;
    Some(Told { at, run: m.run, said: Said::Mission(Box::new(m)) })
}

/// An `/events` log line: its name is `run {run}: {kind}`, its message the event's JSON.
fn event_at(at: usize, data: &[u8]) -> Option<Told> {
    let log = Log::decode(data).ok()?;
    let run = log.name.strip_prefix("run ")?.split(':').next()?.parse().ok()?;
    let event = serde_json::from_str(&log.message).ok()?;
    Some(Told { at, run, said: Said::Event(event) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Item, Recording, Setup};
    use mluas_protocol::mission::MissionStart;
    use mluas_sim::scenario::{RunLength, ScenarioConfig};
    use mluas_sim::simulation::Simulation;

    /// A 12 s run of the paper's scenario, recorded every 0.05 s, read back.
    fn recorded(name: &str) -> (Tape, Vec<mluas_sim::simulation::Sample>, f64) {
        let cfg = ScenarioConfig::default();
        let f_max = cfg.allocation.f_max;
        let path = std::env::temp_dir().join(format!("mluas-moment-{name}-{}.mcap", std::process::id()));
        let mut rec = Recording::create(&path, Setup::new(&cfg), &Default::default()).unwrap();
        let sim = Simulation::new(cfg.clone(), RunLength::fixed(12.0).unwrap()).unwrap();
        rec.channels.mission(0.0, &mluas_sim::wire::active_mission(&sim, 1, MissionStart::NewRun));
        let mut samples = Vec::new();
        mluas_sim::run::run_observed(cfg, 12.0, 0.05, |s, events| {
            for e in events {
                rec.channels.log(&Item::Event { run: 1, event: e.clone() });
            }
            rec.channels.sample(1, s, 0.0);
            samples.push(*s);
        })
        .unwrap();
        rec.close().unwrap();
        let tape = Tape::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        (tape, samples, f_max)
    }

    #[test]
    fn a_recorded_moment_is_the_state_of_that_sample_with_what_the_run_told_so_far() {
        let (tape, samples, f_max) = recorded("state");
        let m = Moments::of(&tape).expect("an mluas recording");
        assert_eq!(m.undecoded, 0);
        let playing = Playing { status: Status::Playing, speed: 2.0 };
        assert!(m.state(&tape, 0, playing).is_none(), "nothing before the first sample");
        // Halfway: the sample at 6 s, playing.
        let at = tape.index_at(6_000_000_000 + 1);
        let s = m.state(&tape, at, playing).unwrap();
        let want = samples.iter().find(|x| (x.t - 6.0).abs() < 1e-9).unwrap();
        assert_eq!(s.sim_time, want.t);
        assert_eq!(s.chain.position.x, want.state.q[0], "the chain as recorded, to the digit");
        assert_eq!(s.thrust_limit, f_max);
        assert_eq!((s.mode, s.clock.time_scale, s.real_time_factor), (RunMode::Running, 2.0, 2.0));
        assert!(s.adaptive_gains.is_some() && s.exit_status.is_none());
        assert_eq!(s.mavs.map(|v| v.index), [1, 2, 3, 4]);
        assert_eq!(s.mission.object.x, ScenarioConfig::default().mission.object.x);
        // At the end: the run's exit, and the picks the events told.
        let end =
            m.state(&tape, tape.messages.len(), Playing { status: Status::Paused, speed: 1.0 }).unwrap();
        assert_eq!(end.mode, RunMode::Ended, "after the run's exit the mode is ended, as served");
        assert!(end.exit_status.is_some());
        let told: Vec<&str> = m.told(0, tape.messages.len()).iter().map(|t| t.said.name()).collect();
        assert_eq!(told.first(), Some(&"mission"));
        assert_eq!(told.last(), Some(&"exit"));
        assert!(m.told(at, at).is_empty());
        // The recent past: spaced 0.2 s, within 5 s, ending at the moment.
        let recent = m.recent(&tape, at, playing, 5.0, 0.2, 151);
        let ts: Vec<f64> = recent.iter().map(|s| s.sim_time).collect();
        assert_eq!(ts.last(), Some(&6.0));
        assert!(ts.windows(2).all(|w| w[1] - w[0] >= 0.2 - 1e-9), "{ts:?}");
        assert!(6.0 - ts[0] <= 5.0 && ts.len() >= 24, "{ts:?}");
    }

    #[test]
    fn a_recording_that_is_not_ours_has_no_moments() {
        let (mut tape, _, _) = recorded("not-ours");
        tape.tracks.iter_mut().for_each(|t| t.topic = format!("/other{}", t.topic));
        assert!(Moments::of(&tape).is_none());
    }
}
