//! The recent past, for a client that joins late (the dashboard opened mid-run or after the end):
//! the run's states over the last [`WINDOW`] s of sim time, one every [`SPACING`] s and the latest, and its events
//! so far (at most [`MAX_EVENTS`], the oldest dropped and counted), served as
//! `GET /api/v1/history`. A supervised task keeps it from the loop's snapshots and notices; a new
//! run starts it afresh.
//!
//! **Owns:** that record. **Must not touch:** the loop: it reads what every reader reads.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use mluas_protocol::streams::BusEvent;

use crate::realtime::{Handle, Heard, Listener};

/// Sim time of states kept, s.
pub const WINDOW: f64 = 30.0;
/// Sim time between two states kept, s.
pub const SPACING: f64 = 0.2;
/// Most states kept: [`WINDOW`] / [`SPACING`], and one.
pub const MAX_STATES: usize = 151;
/// Most events kept per run.
pub const MAX_EVENTS: usize = 512;
/// How often the snapshot is looked at, wall time.
const POLL: Duration = Duration::from_millis(20);

/// One event as the event stream names it: its name and its data's JSON.
struct Kept {
    name: &'static str,
    data: String,
}

#[derive(Default)]
struct Record {
    run: u64,
    /// (sim time, the state's JSON), oldest first, [`SPACING`] apart.
    states: VecDeque<(f64, Arc<str>)>,
    /// The latest state seen, when newer than the last of `states` (the run's end, say).
    latest: Option<(f64, Arc<str>)>,
    events: VecDeque<Kept>,
    dropped: u64,
}

impl Record {
    /// Starts afresh if `run` is a new run.
    fn follow(&mut self, run: u64) {
        if run != self.run {
            *self = Self { run, ..Self::default() };
        }
    }
}

/// The record, shared between its task and the route.
#[derive(Default, Clone)]
pub struct History(Arc<Mutex<Record>>);

impl History {
    fn lock(&self) -> std::sync::MutexGuard<'_, Record> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Keeps the loop's current state (`json` renders it): the poll's, and the route's before it
    /// answers, so that the last state answered is the current one (a run that has just ended
    /// ends the history, whatever the poll's phase).
    pub fn observe(&self, handle: &Handle, json: impl Fn(&Handle) -> Arc<str>) {
        let snap = handle.snapshot();
        self.state(snap.run, snap.sample.t, || json(handle));
    }

    /// Keeps the state `json` of `run` at sim time `t`: among the spaced ones if [`SPACING`] has
    /// passed since the last, else as the latest.
    fn state(&self, run: u64, t: f64, json: impl FnOnce() -> Arc<str>) {
        let mut r = self.lock();
        r.follow(run);
        if r.states.back().is_some_and(|(last, _)| t - last < SPACING - 1e-9 && t >= *last) {
            r.latest = Some((t, json()));
        } else {
            r.latest = None;
            r.states.push_back((t, json()));
        }
        // The window is measured to the state answered last, the latest one too: trimmed to the
        // last spaced state only, the answer spanned up to a spacing more than the window.
        while r.states.front().is_some_and(|(first, _)| t - first > WINDOW) || r.states.len() > MAX_STATES {
            r.states.pop_front();
        }
    }

    /// Keeps event `name` of `run`.
    fn event(&self, run: u64, name: &'static str, data: String) {
        let mut r = self.lock();
        r.follow(run);
        if r.events.len() == MAX_EVENTS {
            r.events.pop_front();
            r.dropped += 1;
        }
        r.events.push_back(Kept { name, data });
    }

    /// The record as `GET /api/v1/history` answers it:
    /// `{"run", "window_s", "states": [State…], "events": [{"event", "data"}…], "events_dropped"}`.
    pub fn json(&self) -> String {
        let r = self.lock();
        let states = r.states.iter().chain(&r.latest).map(|(_, s)| s.as_ref());
        body(r.run, states, r.events.iter().map(|e| (e.name, e.data.as_str())), r.dropped, None)
    }
}

/// `GET /api/v1/history`'s body: run `run`'s `states` (JSON each) and `events` (name, data's
/// JSON), `dropped` earlier events not kept; and, served by `replay`, where its playhead is
/// (`replay`: a `ReplayStatus`'s JSON), which tells the dashboard it shows a recording.
pub fn body<'a>(
    run: u64,
    states: impl Iterator<Item = &'a str>,
    events: impl Iterator<Item = (&'a str, &'a str)>,
    dropped: u64,
    replay: Option<&str>,
) -> String {
    let states: Vec<&str> = states.collect();
    let events: Vec<String> =
        events.map(|(name, data)| format!("{{\"event\":\"{name}\",\"data\":{data}}}")).collect();
    let replay = replay.map(|r| format!(",\"replay\":{r}")).unwrap_or_default();
    format!(
        "{{\"run\":{run},\"window_s\":{WINDOW},\"states\":[{}],\"events\":[{}],\"events_dropped\":{dropped}{replay}}}",
        states.join(","),
        events.join(",")
    )
}

/// Keeps `history` from `handle` until `shutdown`; `state` is the latest snapshot's JSON.
pub async fn record(
    handle: Handle,
    history: History,
    state: impl Fn(&Handle) -> Arc<str>,
    shutdown: CancellationToken,
) {
    let mut notices = handle.notices(&shutdown, Listener::History);
    let mut tick = tokio::time::interval(POLL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            heard = notices.next() => match heard {
                Some(Heard::Notice(notice)) => {
                    let (name, data) = match &notice {
                        BusEvent::Run { event, .. } => (event.kind(), serde_json::to_string(event)),
                        BusEvent::Mission { mission } => ("mission", serde_json::to_string(mission)),
                        failsafe @ BusEvent::Failsafe { .. } => ("failsafe", serde_json::to_string(failsafe)),
                    };
                    let run = match &notice {
                        BusEvent::Run { run, .. } => *run,
                        _ => handle.snapshot().run,
                    };
                    history.event(run, name, data.unwrap_or_else(|_| "null".into()));
                }
                Some(Heard::Lagged(_)) => {}
                None => return,
            },
            _ = tick.tick() => history.observe(&handle, &state),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_are_spaced_windowed_and_a_new_run_starts_afresh() {
        let h = History::default();
        for k in 0..1000 {
            let t = k as f64 * 0.05;
            h.state(1, t, || format!("{{\"t\":{t}}}").into());
        }
        let v: serde_json::Value = serde_json::from_str(&h.json()).unwrap();
        let ts: Vec<f64> = v["states"].as_array().unwrap().iter().map(|s| s["t"].as_f64().unwrap()).collect();
        assert!(ts.len() <= MAX_STATES && ts.len() >= 140, "{}", ts.len());
        assert!(ts.last().unwrap() - ts[0] <= WINDOW + 1e-9);
        assert!(
            ts[..ts.len() - 1].windows(2).all(|w| w[1] - w[0] >= SPACING - 1e-9),
            "spaced, then the latest"
        );
        assert_eq!(*ts.last().unwrap(), 49.95, "the latest state is the last");
        for k in 0..MAX_EVENTS + 3 {
            h.event(1, "pick", format!("{{\"k\":{k}}}"));
        }
        let v: serde_json::Value = serde_json::from_str(&h.json()).unwrap();
        assert_eq!(
            (v["events"].as_array().unwrap().len(), v["events_dropped"].as_u64()),
            (MAX_EVENTS, Some(3))
        );
        assert_eq!(v["events"][0]["data"]["k"], 3, "the oldest dropped");
        // The latest state is the last, even within the spacing (the run's end).
        h.state(1, 49.96, || "{\"t\":49.96,\"end\":true}".into());
        let v: serde_json::Value = serde_json::from_str(&h.json()).unwrap();
        assert_eq!(v["states"].as_array().unwrap().last().unwrap()["end"], true);
        h.state(2, 0.0, || "{\"t\":0}".into());
        let v: serde_json::Value = serde_json::from_str(&h.json()).unwrap();
        assert_eq!((v["run"].as_u64(), v["states"].as_array().unwrap().len()), (Some(2), 1));
        assert!(v["events"].as_array().unwrap().is_empty(), "a new run starts afresh");
    }
}
