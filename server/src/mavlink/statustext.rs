//! STATUSTEXT: the run's events and the interface's refusals as text for the ground station, in
//! MAVLink 2 chunks past 50 characters (one nonzero `id`, `chunk_seq` from 0, as QGroundControl and
//! MAVProxy put them back together), and the plan's MISSION_ITEM_REACHED.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::streams::BusEvent;
use mluas_protocol::{Event, MissReason, Phase};
use tokio_util::sync::CancellationToken;

use super::{Asker, Vehicles};
use crate::realtime::{Heard, Listener};

/// STATUSTEXT's text field, bytes.
const TEXT_LEN: usize = 50;

/// The ids of chunked texts handed out so far.
#[derive(Debug, Default)]
pub struct Texts {
    ids: AtomicU32,
}

/// `text` cut at character boundaries into pieces of at most [`TEXT_LEN`] bytes; when it needs
/// more than one, the last piece is shorter than [`TEXT_LEN`] (an empty one if need be), which is
/// how a receiver knows the text is complete.
fn text_chunks(text: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = text;
    while rest.len() > TEXT_LEN {
        let cut = (0..=TEXT_LEN).rev().find(|&k| rest.is_char_boundary(k)).unwrap_or(0);
        let (head, tail) = rest.split_at(cut);
        out.push(head);
        rest = tail;
    }
    let last_full = rest.len() == TEXT_LEN && !out.is_empty();
    out.push(rest);
    if last_full {
        out.push("");
    }
    out
}

impl Texts {
    /// `text` as STATUSTEXT: one message if it fits in 50 bytes, otherwise chunks.
    pub fn status_text(&self, severity: apm::MavSeverity, text: &str) -> Vec<apm::MavMessage> {
        let chunks = text_chunks(text);
        let id = if chunks.len() == 1 {
            0
        } else {
            // Any nonzero id not used recently: the counter, skipping 0 when it wraps.
            let n = self.ids.fetch_add(1, Ordering::Relaxed);
            (n % u32::from(u16::MAX)) as u16 + 1
        };
        chunks
            .into_iter()
            .enumerate()
            .map(|(k, chunk)| {
                apm::MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
                    severity,
                    text: chunk.into(),
                    id,
                    chunk_seq: k as u8,
                })
            })
            .collect()
    }
}

impl Vehicles {
    /// Sends `text` from vehicle `i` to the asker as STATUSTEXT (a refusal's rule).
    pub fn reply_text(&self, asker: &Asker, i: usize, severity: apm::MavSeverity, text: &str) {
        for msg in self.texts.status_text(severity, text) {
            self.reply(asker, i, &msg);
        }
    }
}

/// The STATUSTEXT for an event of the run.
fn event_text(e: &Event) -> String {
    match e {
        Event::PhaseChange { t, to, .. } => format!("phase {} at t={t:.2}", to.name()),
        Event::Pick { t, hook, .. } => format!("pick hook {hook} at t={t:.2}"),
        Event::Miss { t, hook, closest_distance, reason, .. } => {
            let why = match reason {
                MissReason::OutOfReach => "out of reach",
                MissReason::TooFast => "too fast",
            };
            format!("miss hook {hook} at t={t:.2} ({closest_distance:.2} m, {why})")
        }
        Event::SetDown { t, hook, at } => format!("set down hook {hook} at x {:.2} (t={t:.2})", at[0]),
        Event::FenceBreach { t, mav, x, action } => {
            format!("geofence breached by MAV {mav} at x {x:.2}: {action:?} (t={t:.2})").to_lowercase()
        }
        Event::FaultInjected { t, id, fault } => format!("fault {id} {} at t={t:.2}", fault.kind),
        Event::FaultCleared { t, id, fault } => {
            format!("fault {id} cleared ({}) at t={t:.2}", fault.kind.name())
        }
        Event::WindChanged { t, wind } => format!(
            "wind {:.1} m/s to {:.0} deg, {:?} at t={t:.2}",
            wind.mean_speed, wind.direction, wind.turbulence
        )
        .to_lowercase(),
        Event::InterceptReplanned { t, grasp_time, intercept } => {
            format!("intercept x {:.1} z {:.1} at t={grasp_time:.1} (t={t:.2})", intercept[0], intercept[1])
        }
        Event::InterceptAborted { t, reason } => format!("intercept aborted at t={t:.2}: {reason}"),
        Event::Exit { status } => format!("run {}", status.name()),
    }
}

/// The severity and text of a notice.
fn notice_text(notice: &BusEvent) -> (apm::MavSeverity, String) {
    use apm::MavSeverity as S;
    match notice {
        BusEvent::Run { event, .. } => {
            let sev = match event {
                Event::Exit { status } if !status.is_success() => S::MAV_SEVERITY_CRITICAL,
                Event::Miss { .. } | Event::InterceptAborted { .. } | Event::FenceBreach { .. } => {
                    S::MAV_SEVERITY_WARNING
                }
                _ => S::MAV_SEVERITY_INFO,
            };
            (sev, event_text(event))
        }
        BusEvent::Mission { mission } => (
            S::MAV_SEVERITY_INFO,
            format!(
                "mission: object x {:.1} z {:.1} v {:.2}",
                mission.mission.object.x, mission.mission.object.z, mission.mission.cruise_speed
            ),
        ),
        BusEvent::Failsafe { active: true, .. } => {
            (S::MAV_SEVERITY_CRITICAL, "failsafe: external controller silent".into())
        }
        BusEvent::Failsafe { active: false, .. } => (S::MAV_SEVERITY_NOTICE, "failsafe cleared".into()),
    }
}

/// Every notice of the loop as STATUSTEXT from each vehicle; reaching the swoop completes the
/// plan's item 1 and its end item 2 (see [`super::mission`]), sent as MISSION_ITEM_REACHED.
pub async fn stream(v: Arc<Vehicles>, shutdown: CancellationToken) {
    let mut notices = v.handle.notices(&shutdown, Listener::Mavlink);
    while let Some(heard) = notices.next().await {
        let Heard::Notice(notice) = heard else { continue };
        let (severity, text) = notice_text(&notice);
        let msgs = v.texts.status_text(severity, &text);
        let reached = match &notice {
            BusEvent::Run { event: Event::PhaseChange { to: Phase::Swoop, .. }, .. } => Some(1),
            BusEvent::Run { event: Event::PhaseChange { to: Phase::Stabilise, .. }, .. } => Some(2),
            _ => None,
        };
        for i in 0..4 {
            for msg in &msgs {
                v.link.send(i, msg);
            }
            if let Some(seq) = reached {
                v.link
                    .send(i, &apm::MavMessage::MISSION_ITEM_REACHED(apm::MISSION_ITEM_REACHED_DATA { seq }));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_texts_are_cut_into_chunks_at_character_boundaries() {
        assert_eq!(text_chunks("short"), ["short"]);
        assert_eq!(text_chunks(&"a".repeat(50)), ["a".repeat(50)], "50 bytes fit in one");
        let long = format!("{}é{}", "a".repeat(49), "b".repeat(60));
        let chunks = text_chunks(&long);
        assert_eq!(chunks.concat(), long);
        assert_eq!(chunks[0].len(), 49, "the two-byte é does not fit in the first 50 bytes");
        assert!(chunks.iter().all(|c| c.len() <= TEXT_LEN));
        assert!(chunks.last().unwrap().len() < TEXT_LEN);
        let exact = "c".repeat(100);
        assert_eq!(text_chunks(&exact), [&exact[..50], &exact[50..], ""], "an empty chunk ends it");
    }
}
