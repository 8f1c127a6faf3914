//! A recording read back for replay: any MCAP file's channels and messages, in log-time order,
//! held in memory (at most [`MAX_BYTES`] of message data), and where a playhead is in it. A file a
//! killed server left unfinished (no summary, no end magic) is read up to its last whole chunk.
//!
//! The playhead is pure: the caller gives it the time, so it is tested without a clock.

use std::borrow::Cow;
use std::path::Path;

use mcap::read::Options;

/// The most message data (decompressed) a replay holds: about 55 minutes of a full-rate recording
/// (39 MB per simulated minute, logged every 0.01 s).
pub const MAX_BYTES: usize = 2 << 30;

/// One channel of the file, with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Track {
    /// Its topic.
    pub topic: String,
    /// Its messages' encoding (`json`, `protobuf`, …).
    pub encoding: String,
    /// Its schema: name, encoding and data (none for a schemaless channel).
    pub schema: Option<(String, String, Vec<u8>)>,
}

/// One message: when, on which track, what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Log time, ns.
    pub log_time: u64,
    /// Index into [`Tape::tracks`].
    pub track: usize,
    /// The bytes, as recorded.
    pub data: Box<[u8]>,
}

/// Why a file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum TapeError {
    /// It could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// Why (in the message, not a source: a chain would say it twice).
        error: std::io::Error,
    },
    /// It is not MCAP, or its first chunk is broken.
    #[error("{path}: not a readable MCAP file ({why})")]
    NotMcap {
        /// The file.
        path: String,
        /// Why.
        why: String,
    },
    /// It holds no message.
    #[error("{path}: no message to replay")]
    Empty {
        /// The file.
        path: String,
    },
    /// Its messages are more than a replay holds.
    #[error("{path}: more than {MAX_BYTES} bytes of messages, the most a replay holds")]
    TooLarge {
        /// The file.
        path: String,
    },
}

/// A recording's channels and messages, in log-time order (a stable sort: equal times keep the
/// file's order).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tape {
    /// The channels, in the order the file first uses them.
    pub tracks: Vec<Track>,
    /// The messages.
    pub messages: Vec<Message>,
    /// The file ends inside a record (a recording whose server was killed): what came before is
    /// here, the rest is not.
    pub torn: bool,
}

impl Tape {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Self, TapeError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| TapeError::Io { path: name.clone(), error })?;
        Self::parse(&bytes, &name)
    }

    /// Reads a file's bytes; `name` is what errors call it.
    pub fn parse(bytes: &[u8], name: &str) -> Result<Self, TapeError> {
        let not_mcap = |e: mcap::McapError| TapeError::NotMcap { path: name.into(), why: e.to_string() };
        let stream =
            mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into()).map_err(not_mcap)?;
        let (mut tracks, mut ids, mut messages) = (Vec::new(), Vec::<u16>::new(), Vec::new());
        let (mut held, mut torn) = (0usize, false);
        for m in stream {
            let m = match m {
                Ok(m) => m,
                Err(e) if messages.is_empty() && tracks.is_empty() => return Err(not_mcap(e)),
                Err(_) => {
                    torn = true; // an unfinished file: what came before is kept
                    break;
                }
            };
            let track = match ids.iter().position(|&id| id == m.channel.id) {
                Some(k) => k,
                None => {
                    ids.push(m.channel.id);
                    tracks.push(track_of(&m.channel));
                    tracks.len() - 1
                }
            };
            held = held.saturating_add(m.data.len());
            if held > MAX_BYTES {
                return Err(TapeError::TooLarge { path: name.into() });
            }
            let data = match m.data {
                Cow::Borrowed(b) => b.into(),
                Cow::Owned(v) => v.into_boxed_slice(),
            };
            messages.push(Message { log_time: m.log_time, track, data });
        }
        if messages.is_empty() {
            return Err(TapeError::Empty { path: name.into() });
        }
        messages.sort_by_key(|m| m.log_time);
        Ok(Self { tracks, messages, torn })
    }

    /// The first and last log times, ns.
    pub fn span(&self) -> (u64, u64) {
        let first = self.messages.first().map_or(0, |m| m.log_time);
        (first, self.messages.last().map_or(first, |m| m.log_time))
    }

    /// The index of the first message at or after `t`.
    pub fn index_at(&self, t: u64) -> usize {
        self.messages.partition_point(|m| m.log_time < t)
    }

    /// What a viewer that joins (or seeks) just before message `at` needs to show that moment:
    /// each track's last message before it, and, on the scene tracks (`foxglove.SceneUpdate`,
    /// whose entities last until replaced), the messages logged at the same time as the last of
    /// `anchor`'s (the swoop drawn on `/scene` with the last `/mission`). Indices, in log-time
    /// order.
    pub fn latched(&self, at: usize, anchor: &str) -> Vec<usize> {
        let before = &self.messages[..at.min(self.messages.len())];
        let mut last: Vec<Option<usize>> = vec![None; self.tracks.len()];
        for (k, m) in before.iter().enumerate().rev() {
            if last[m.track].is_none() {
                last[m.track] = Some(k);
                if last.iter().all(Option::is_some) {
                    break;
                }
            }
        }
        let mut out: Vec<usize> = last.into_iter().flatten().collect();
        let anchored = self.tracks.iter().position(|t| t.topic == anchor);
        if let Some(k) = anchored.and_then(|a| last_on(before, a)) {
            let t = before[k].log_time;
            let from = before.partition_point(|m| m.log_time < t);
            let scene = |i: &usize| self.tracks[before[*i].track].is_scene();
            out.extend((from..before.len()).take_while(|&i| before[i].log_time == t).filter(scene));
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

impl Track {
    /// Whether it carries Foxglove scene updates.
    pub fn is_scene(&self) -> bool {
        self.schema.as_ref().is_some_and(|(name, _, _)| name == "foxglove.SceneUpdate")
    }
}

fn last_on(messages: &[Message], track: usize) -> Option<usize> {
    messages.iter().rposition(|m| m.track == track)
}

fn track_of(c: &mcap::Channel<'_>) -> Track {
    Track {
        topic: c.topic.clone(),
        encoding: c.message_encoding.clone(),
        schema: c.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec())),
    }
}

/// Whether a replay plays, is paused, or has played its last message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Playing at the playhead's speed.
    Playing,
    /// Paused.
    Paused,
    /// Past the last message (it stays there until a seek or a play from the start).
    Ended,
}

/// Where a replay is: a log time that advances at `speed` × the wall time while playing. Times are
/// ns; `now` is the caller's monotonic clock, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Playhead {
    /// The first and last log times.
    span: (u64, u64),
    /// Log time at `since`.
    at: u64,
    /// Wall time `at` was read at.
    since: u64,
    /// × real time, > 0.
    speed: f64,
    status: Status,
}

impl Playhead {
    /// At the start of `span`, at `speed` (> 0, finite), paused or playing, at wall time `now`.
    pub fn new(span: (u64, u64), speed: f64, playing: bool, now: u64) -> Self {
        let status = if playing { Status::Playing } else { Status::Paused };
        Self { span, at: span.0, since: now, speed: checked_speed(speed, 1.0), status }
    }

    /// The log time at wall time `now`: advanced while playing, held at the end.
    pub fn time(&self, now: u64) -> u64 {
        match self.status {
            Status::Playing => {
                let wall = now.saturating_sub(self.since) as f64;
                let t = self.at as f64 + wall * self.speed;
                if t >= self.span.1 as f64 { self.span.1 } else { t as u64 }
            }
            Status::Paused | Status::Ended => self.at,
        }
    }

    /// Its status at wall time `now` (playing turns to ended at the last message).
    pub fn status(&self, now: u64) -> Status {
        if self.status == Status::Playing && self.time(now) >= self.span.1 {
            Status::Ended
        } else {
            self.status
        }
    }

    /// × real time.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Plays from where it is at `now`, at `speed` (a speed that is not finite and > 0 keeps the
    /// one in force). Ended, it plays again from the start.
    pub fn play(&mut self, speed: f64, now: u64) {
        self.hold(now);
        if self.status == Status::Ended {
            self.at = self.span.0;
        }
        self.speed = checked_speed(speed, self.speed);
        self.status = Status::Playing;
    }

    /// Plays or stays paused at `speed` from `now` on (a speed that is not finite and > 0 keeps
    /// the one in force).
    pub fn set_speed(&mut self, speed: f64, now: u64) {
        self.hold(now);
        self.speed = checked_speed(speed, self.speed);
    }

    /// Pauses where it is at `now`.
    pub fn pause(&mut self, now: u64) {
        self.hold(now);
        if self.status != Status::Ended {
            self.status = Status::Paused;
        }
    }

    /// Moves to `t` (clamped to the span) at `now`, keeping playing or paused; returns where.
    pub fn seek(&mut self, t: u64, now: u64) -> u64 {
        self.hold(now);
        self.at = t.clamp(self.span.0, self.span.1);
        if self.status == Status::Ended {
            self.status = Status::Paused;
        }
        self.at
    }

    /// Reads the time at `now` into `at`, so a change starts from there.
    fn hold(&mut self, now: u64) {
        let (t, s) = (self.time(now), self.status(now));
        self.at = t;
        self.since = now;
        self.status = s;
    }
}

fn checked_speed(speed: f64, kept: f64) -> f64 {
    if speed.is_finite() && speed > 0.0 { speed.min(MAX_SPEED) } else { kept }
}

/// The fastest a replay plays, × real time.
pub const MAX_SPEED: f64 = 1000.0;

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn the_playhead_plays_pauses_seeks_and_ends() {
        let mut p = Playhead::new((10 * S, 20 * S), 2.0, true, 0);
        assert_eq!(p.time(S), 12 * S, "2 s of log time in 1 s at 2x");
        p.pause(S);
        assert_eq!((p.time(5 * S), p.status(5 * S)), (12 * S, Status::Paused));
        p.play(0.5, 5 * S);
        assert_eq!(p.time(7 * S), 13 * S, "from where it was paused, at the new speed");
        p.play(f64::NAN, 7 * S);
        assert_eq!(p.speed(), 0.5, "a speed that is not a speed keeps the one in force");
        assert_eq!(p.seek(S, 7 * S), 10 * S, "clamped to the start");
        assert_eq!(p.time(9 * S), 11 * S, "still playing after a seek");
        assert_eq!((p.time(100 * S), p.status(100 * S)), (20 * S, Status::Ended));
        p.play(1.0, 100 * S);
        assert_eq!(p.time(101 * S), 11 * S, "ended, a play starts again from the start");
        p.pause(101 * S);
        p.set_speed(4.0, 101 * S);
        assert_eq!((p.status(102 * S), p.speed()), (Status::Paused, 4.0), "a new speed keeps it paused");
        p.play(f64::NAN, 102 * S);
        assert_eq!(p.time(103 * S), 15 * S, "and plays at it");
        p.seek(99 * S, 103 * S);
        assert_eq!(p.status(200 * S), Status::Ended, "a seek past the end is at the end");
    }

    fn tape(times_tracks: &[(u64, usize)], topics: &[&str]) -> Tape {
        Tape {
            tracks: topics
                .iter()
                .map(|t| Track {
                    topic: (*t).into(),
                    encoding: "protobuf".into(),
                    schema: (*t == "/scene")
                        .then(|| ("foxglove.SceneUpdate".into(), "protobuf".into(), Vec::new())),
                })
                .collect(),
            messages: times_tracks
                .iter()
                .map(|&(log_time, track)| Message { log_time, track, data: Box::new([]) })
                .collect(),
            torn: false,
        }
    }

    #[test]
    fn latched_is_each_tracks_last_and_what_came_with_the_last_anchor() {
        // /mission at 0 with a /scene (the swoop) and a /state; then /scene and /state each second.
        let t = tape(
            &[(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 1), (2, 2)],
            &["/mission", "/scene", "/state"],
        );
        assert_eq!(t.latched(7, "/mission"), vec![0, 1, 5, 6], "the swoop again, not the first /state");
        assert_eq!(t.latched(3, "/mission"), vec![0, 1, 2]);
        assert_eq!(t.latched(0, "/mission"), Vec::<usize>::new());
        assert_eq!(t.index_at(1), 3);
        assert_eq!(t.span(), (0, 2));
    }

    #[test]
    fn junk_and_empty_files_are_refused_by_name() {
        let e = Tape::parse(b"not an mcap file at all", "x.mcap").unwrap_err().to_string();
        assert!(e.starts_with("x.mcap: not a readable MCAP file"), "{e}");
    }
}
