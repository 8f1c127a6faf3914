//! The mission protocol (upload, download, clear) for the three plan types: the mission
//! ([`super::plan`] says what its items mean), rally points (kept, not used: Return lands over the
//! start) and the geofence ([`super::fence`]). An uploaded mission is validated as a whole:
//! MISSION_ACK `ACCEPTED`, `INVALID` (a value breaks a rule; `INVALID_PARAM1` a motion's hook),
//! `UNSUPPORTED_FRAME` or `DENIED` (not now: during the swoop). A download without an upload
//! describes the active mission as a pick. A plan holds at most [`MAX_ITEMS`] items. Every answer
//! goes to the asker alone.

use ::mavlink::dialects::ardupilotmega as apm;

use super::plan::{End, Item, Plan, describe, request_of};
use super::{Asker, Vehicles};
use mluas_sim::route::PathEnd;

use crate::realtime::{Command, PathPlan, RequestError};

/// Most items an uploaded plan may have (the mission needs three); a longer one is refused with
/// MISSION_ACK `NO_SPACE`.
pub const MAX_ITEMS: usize = 64;

/// An upload in progress.
#[derive(Debug, Clone)]
pub struct Upload {
    mission_type: apm::MavMissionType,
    count: u16,
    items: Vec<Item>,
    vehicle: usize,
    from: (u8, u8),
}

/// The plan state of the chain (shared by the four vehicles).
#[derive(Debug, Clone, Default)]
pub struct Plans {
    upload: Option<Upload>,
    /// The last plan accepted (`Some(empty)` after a clear); `None`: describe the active mission.
    stored: Option<Vec<Item>>,
    /// The rally points uploaded (kept, not used).
    rally: Vec<Item>,
    /// The fence uploaded, and its areas.
    fence: (Vec<Item>, Vec<mluas_sim::fence::Zone>),
}

/// The plans, as the handlers share them.
#[derive(Debug, Default)]
pub struct Missions {
    plans: std::sync::Mutex<Plans>,
}

impl Missions {
    fn plans(&self) -> std::sync::MutexGuard<'_, Plans> {
        self.plans.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The deprecated MISSION_REQUEST as its INT form (it is answered the same way); any other
/// message as it is.
#[allow(deprecated)]
pub fn as_int(msg: apm::MavMessage) -> apm::MavMessage {
    match msg {
        apm::MavMessage::MISSION_REQUEST(r) => {
            apm::MavMessage::MISSION_REQUEST_INT(apm::MISSION_REQUEST_INT_DATA {
                seq: r.seq,
                target_system: r.target_system,
                target_component: r.target_component,
                mission_type: r.mission_type,
            })
        }
        other => other,
    }
}

fn item_message(it: &Item, seq: u16, to: (u8, u8), mission_type: apm::MavMissionType) -> apm::MavMessage {
    apm::MavMessage::MISSION_ITEM_INT(apm::MISSION_ITEM_INT_DATA {
        param1: it.params[0],
        param2: it.params[1],
        param3: it.params[2],
        param4: it.params[3],
        x: it.x,
        y: it.y,
        z: it.z,
        seq,
        command: it.command,
        target_system: to.0,
        target_component: to.1,
        frame: it.frame,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type,
    })
}

/// MISSION_ACK DENIED from vehicle `i` to the asker (an upload or clear that may not be).
pub fn deny(v: &Vehicles, asker: &Asker, i: usize, from: (u8, u8)) {
    let mt = apm::MavMissionType::MAV_MISSION_TYPE_MISSION;
    v.reply(asker, i, &ack(from, apm::MavMissionResult::MAV_MISSION_DENIED, mt));
}

fn ack(to: (u8, u8), result: apm::MavMissionResult, mission_type: apm::MavMissionType) -> apm::MavMessage {
    apm::MavMessage::MISSION_ACK(apm::MISSION_ACK_DATA {
        target_system: to.0,
        target_component: to.1,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

fn count_message(count: u16, to: (u8, u8), mission_type: apm::MavMissionType) -> apm::MavMessage {
    apm::MavMessage::MISSION_COUNT(apm::MISSION_COUNT_DATA {
        count,
        target_system: to.0,
        target_component: to.1,
        mission_type,
        opaque_id: 0,
    })
}

fn request_item(seq: u16, to: (u8, u8), mission_type: apm::MavMissionType) -> apm::MavMessage {
    apm::MavMessage::MISSION_REQUEST_INT(apm::MISSION_REQUEST_INT_DATA {
        seq,
        target_system: to.0,
        target_component: to.1,
        mission_type,
    })
}

/// The plans a vehicle keeps, by mission type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Mission,
    Fence,
    Rally,
}

impl Kind {
    fn of(t: apm::MavMissionType) -> Self {
        match t {
            apm::MavMissionType::MAV_MISSION_TYPE_FENCE => Self::Fence,
            apm::MavMissionType::MAV_MISSION_TYPE_RALLY => Self::Rally,
            // MISSION, and ALL (a clear of every plan, as the mission's).
            _ => Self::Mission,
        }
    }
}

/// Clears the plan of `kind` (a cleared fence is no fence from the next step on).
async fn clear(v: &Vehicles, kind: Kind) -> apm::MavMissionResult {
    {
        let mut plans = v.missions.plans();
        match kind {
            Kind::Mission => plans.stored = Some(Vec::new()),
            Kind::Rally => plans.rally.clear(),
            Kind::Fence => plans.fence = Default::default(),
        }
    }
    if kind == Kind::Fence {
        fence_result(apply_fence(v).await)
    } else {
        apm::MavMissionResult::MAV_MISSION_ACCEPTED
    }
}

/// Sends the sim the fence uploaded, with the breach action and Return's altitude the
/// parameters say.
pub async fn apply_fence(v: &Vehicles) -> Result<(), RequestError> {
    let zones = v.missions.plans().fence.1.clone();
    let fence = mluas_sim::fence::FenceConfig {
        action: v.settings.fence_action(v.telemetry.flavour),
        return_altitude: v.settings.return_altitude(),
        zones,
    };
    v.handle.request(|r| Command::Fence(Box::new(fence), r)).await.map(|_| ())
}

fn fence_result(r: Result<(), RequestError>) -> apm::MavMissionResult {
    match r {
        Ok(()) => apm::MavMissionResult::MAV_MISSION_ACCEPTED,
        Err(RequestError::Refused(r)) if r.is_invalid() => apm::MavMissionResult::MAV_MISSION_INVALID,
        Err(_) => apm::MavMissionResult::MAV_MISSION_DENIED,
    }
}

/// Handles a mission-protocol message from `from` to vehicle `i`; true if it was one.
pub async fn handle(v: &Vehicles, asker: &Asker, i: usize, from: (u8, u8), msg: &apm::MavMessage) -> bool {
    use apm::MavMessage as M;
    use apm::MavMissionResult as R;
    let mission_type = match msg {
        M::MISSION_COUNT(m) => m.mission_type,
        M::MISSION_REQUEST_LIST(m) => m.mission_type,
        M::MISSION_CLEAR_ALL(m) => m.mission_type,
        M::MISSION_REQUEST_INT(m) => m.mission_type,
        M::MISSION_ITEM_INT(m) => m.mission_type,
        _ => return false,
    };
    let kind = Kind::of(mission_type);
    let mt = mission_type;
    match msg {
        M::MISSION_COUNT(m) if m.count == 0 => {
            let result = clear(v, kind).await;
            v.reply(asker, i, &ack(from, result, mt));
        }
        M::MISSION_COUNT(m) if usize::from(m.count) > MAX_ITEMS => {
            v.reply(asker, i, &ack(from, R::MAV_MISSION_NO_SPACE, mt));
        }
        M::MISSION_COUNT(m) => {
            let up = Upload { mission_type: mt, count: m.count, items: Vec::new(), vehicle: i, from };
            v.missions.plans().upload = Some(up);
            v.reply(asker, i, &request_item(0, from, mt));
        }
        M::MISSION_ITEM_INT(m) => item_received(v, asker, i, from, m).await,
        M::MISSION_REQUEST_LIST(_) => {
            let n = current_items(v, kind).len() as u16;
            v.reply(asker, i, &count_message(n, from, mt));
        }
        M::MISSION_REQUEST_INT(m) => match current_items(v, kind).get(usize::from(m.seq)) {
            Some(it) => v.reply(asker, i, &item_message(it, m.seq, from, mt)),
            None => v.reply(asker, i, &ack(from, R::MAV_MISSION_INVALID_SEQUENCE, mt)),
        },
        M::MISSION_CLEAR_ALL(_) => {
            let result = clear(v, kind).await;
            v.reply(asker, i, &ack(from, result, mt));
        }
        _ => {}
    }
    true
}

/// Item `m` of an upload from `from` to vehicle `i`: the next one asked for, or, with the last,
/// the plan taken (or refused with its rule) and acknowledged.
async fn item_received(
    v: &Vehicles,
    asker: &Asker,
    i: usize,
    from: (u8, u8),
    m: &apm::MISSION_ITEM_INT_DATA,
) {
    use apm::MavMissionResult as R;
    let (next, done, up_type) = {
        let mut plans = v.missions.plans();
        let Some(up) = plans
            .upload
            .as_mut()
            .filter(|u| u.vehicle == i && u.from == from && u.mission_type == m.mission_type)
        else {
            return;
        };
        let up_type = up.mission_type;
        if usize::from(m.seq) == up.items.len() {
            up.items.push(Item {
                command: m.command,
                frame: m.frame,
                params: [m.param1, m.param2, m.param3, m.param4],
                x: m.x,
                y: m.y,
                z: m.z,
            });
        }
        let n = up.items.len() as u16;
        if n < up.count { (Some(n), None, up_type) } else { (None, plans.upload.take(), up_type) }
    };
    if let Some(seq) = next {
        v.reply(asker, i, &request_item(seq, from, up_type));
    }
    let Some(up) = done else { return };
    match Kind::of(up.mission_type) {
        Kind::Rally => {
            v.missions.plans().rally = up.items;
            v.reply(asker, i, &ack(from, R::MAV_MISSION_ACCEPTED, up.mission_type));
            return;
        }
        Kind::Fence => {
            let result = match super::fence::zones_of(&v.home, &up.items) {
                Err(e) => {
                    v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, &e.text);
                    e.result
                }
                Ok(zones) => {
                    let before = std::mem::replace(&mut v.missions.plans().fence, (up.items, zones));
                    let result = fence_result(apply_fence(v).await);
                    if result != R::MAV_MISSION_ACCEPTED {
                        v.missions.plans().fence = before;
                    }
                    result
                }
            };
            v.reply(asker, i, &ack(from, result, up.mission_type));
            return;
        }
        Kind::Mission => {}
    }
    let result = match request_of(&v.home, &up.items) {
        Err(e) => {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, &e.text);
            e.result
        }
        Ok(planned) => {
            for text in &planned.notices {
                v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_WARNING, text);
            }
            match fly(v, planned.plan).await {
                Ok(()) => {
                    v.missions.plans().stored = Some(up.items);
                    R::MAV_MISSION_ACCEPTED
                }
                Err(RequestError::Refused(r)) if r.is_invalid() => {
                    let text = format!("mission {}", r.message());
                    v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, &text);
                    R::MAV_MISSION_INVALID
                }
                Err(_) => R::MAV_MISSION_DENIED,
            }
        }
    };
    v.reply(asker, i, &ack(from, result, apm::MavMissionType::MAV_MISSION_TYPE_MISSION));
}

/// Flies `plan`: a pick's mission; or a path's speed and altitude, then its waypoints and end.
async fn fly(v: &Vehicles, plan: Plan) -> Result<(), RequestError> {
    match plan {
        Plan::Pick(req) => v.handle.request(|r| Command::Mission(Box::new(req), r)).await.map(|_| ()),
        // The path's own speed and altitude: the mission (and its swoop) stays as it is.
        Plan::Path { request, points, end } => {
            let end = match end {
                End::Hold => PathEnd::Hold,
                End::Land => PathEnd::Land,
                End::Return => {
                    let altitude = super::params::return_altitude(v)
                        .or(request.altitude)
                        .unwrap_or_else(|| v.handle.snapshot().mission.mission.altitude);
                    PathEnd::Return { home_x: 0.0, altitude }
                }
            };
            let path = Box::new(PathPlan { points, end, speed: request.cruise_speed });
            v.handle.request(|r| Command::Path(path, r)).await.map(|_| ())
        }
    }
}

fn current_items(v: &Vehicles, kind: Kind) -> Vec<Item> {
    match kind {
        Kind::Rally => return v.missions.plans().rally.clone(),
        Kind::Fence => return v.missions.plans().fence.0.clone(),
        Kind::Mission => {}
    }
    if let Some(items) = v.missions.plans().stored.clone() {
        return items;
    }
    describe(&v.home, &v.handle.snapshot().to_state())
}
