//! The mission protocol (upload, download, clear) mapped onto the sim's mission, so that a ground
//! station's plan is the same mission as `POST /api/v1/mission`:
//!
//! | item | mission field |
//! |---|---|
//! | `NAV_TAKEOFF` (22), z | cruise altitude A_z above home, m |
//! | `DO_CHANGE_SPEED` (178), param 2 | cruise speed v_h, m/s |
//! | `NAV_WAYPOINT` (16), lat/lon/alt | the object: x_o = the point's distance along the heading, z_o = its altitude above home (the last waypoint wins) |
//! | `USER_1` (31010), params 1–3 | object velocity: hook 1–3 (0: all three), v_x along the heading and v_z up, m/s |
//! | `USER_2` (31011), params 1–4 | object path waypoint: hook 1–3 (0: all three), t after the mission's start (s), d_x along the heading and d_z up (m); in order, 1 to 16 per hook |
//!
//! MAVLink has no command for an object's motion, so the two reserved user commands carry it
//! (frame `MISSION`): a plan is the whole of the motions, and an object no item moves is at rest.
//! Other items are kept (and downloaded back) but do not change the mission. An uploaded plan is
//! validated as a whole: MISSION_ACK `ACCEPTED`, `INVALID` (a value breaks a rule; `INVALID_PARAM1`
//! a motion's hook), `UNSUPPORTED_FRAME` or `DENIED` (not now: during the swoop). A download without
//! an upload describes the active mission in those items. Only `mission_type` MISSION is handled; fence and rally download as empty plans, and their
//! uploads get `UNSUPPORTED`. A plan holds
//! at most [`MAX_ITEMS`] items. Every answer goes to the asker alone.

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::mission::{MAX_WAYPOINTS, Waypoint, Waypoints};
use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation, ObjectMotion};

use super::world::{Home, Scaling, SimPoint};
use super::{Asker, Vehicles};
use crate::realtime::{Command, RequestError};

/// Most items an uploaded plan may have (the mission needs three); a longer one is refused with
/// MISSION_ACK `NO_SPACE`.
pub const MAX_ITEMS: usize = 64;

/// One mission item, as it travels in MISSION_ITEM_INT.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    /// The MAV_CMD.
    pub command: apm::MavCmd,
    /// The frame of x, y, z.
    pub frame: apm::MavFrame,
    /// Params 1–4.
    pub params: [f32; 4],
    /// Latitude ·1e7 (or x).
    pub x: i32,
    /// Longitude ·1e7 (or y).
    pub y: i32,
    /// Altitude (or z).
    pub z: f32,
}

impl Item {
    /// An item of `command` with `params` and no position (frame `MISSION`): an object's motion.
    fn user(command: apm::MavCmd, params: [f32; 4]) -> Self {
        Self { command, frame: apm::MavFrame::MAV_FRAME_MISSION, params, x: 0, y: 0, z: 0.0 }
    }
}

/// An upload in progress.
#[derive(Debug, Clone)]
pub struct Upload {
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

/// The items that describe the active mission: take-off, speed and the object's waypoint, then
/// the objects' motions (none while all are at rest; one set for all three when they move alike).
pub fn describe(home: &Home, s: &State) -> Vec<Item> {
    let m = &s.mission;
    let mut items = place(home, s);
    let motions = &m.object_motions;
    let alike = motions.iter().all(|x| x == &motions[0]);
    for (j, motion) in motions.iter().enumerate().take(if alike { 1 } else { 3 }) {
        let hook = if alike { 0.0 } else { (j + 1) as f32 };
        let item = Item::user;
        match motion {
            ObjectMotion::Rest => {}
            ObjectMotion::Velocity { vx, vz } => {
                items.push(item(apm::MavCmd::MAV_CMD_USER_1, [hook, *vx as f32, *vz as f32, 0.0]));
            }
            ObjectMotion::Path { waypoints } => items.extend(
                waypoints
                    .as_slice()
                    .iter()
                    .map(|w| item(apm::MavCmd::MAV_CMD_USER_2, [hook, w.t as f32, w.dx as f32, w.dz as f32])),
            ),
        }
    }
    items
}

/// Take-off, speed and the object's waypoint.
fn place(home: &Home, s: &State) -> Vec<Item> {
    let m = &s.mission;
    let (lat, lon) = home.lat_lon(m.object.x);
    let rel = apm::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT;
    vec![
        Item {
            // Where the chain takes off: the origin (a map shows it at home, not at 0°, 0°).
            command: apm::MavCmd::MAV_CMD_NAV_TAKEOFF,
            frame: rel,
            params: [0.0; 4],
            x: (home.lat * 1e7) as i32,
            y: (home.lon * 1e7) as i32,
            z: m.altitude as f32,
        },
        Item {
            command: apm::MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            frame: apm::MavFrame::MAV_FRAME_MISSION,
            params: [1.0, m.cruise_speed as f32, -1.0, 0.0],
            x: 0,
            y: 0,
            z: 0.0,
        },
        Item {
            command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: rel,
            params: [0.0; 4],
            x: (lat * 1e7) as i32,
            y: (lon * 1e7) as i32,
            z: m.object.z as f32,
        },
    ]
}

/// Why an uploaded plan cannot be a mission request: the text for STATUSTEXT and the
/// MISSION_ACK result.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanError {
    /// What is wrong, naming the item.
    pub text: String,
    /// The MISSION_ACK result.
    pub result: apm::MavMissionResult,
}

/// The mission request an uploaded plan asks for; its positions are read in their frames
/// ([`Home::from_frame`]). An item in a frame the sim cannot place, a waypoint without a full
/// position, or a motion item that names no hook or mixes a velocity with a path is refused (the
/// error says which item). The values themselves are the mission's to check, with their field.
pub fn request_of(home: &Home, items: &[Item]) -> Result<MissionRequest, PlanError> {
    let mut r = MissionRequest::default();
    let mut motions = [ObjectMotion::Rest; 3];
    for (seq, it) in items.iter().enumerate() {
        let refuse =
            |text: String, result| Err(PlanError { text: format!("mission item {seq}: {text}"), result });
        let point = || {
            home.from_frame(it.frame as u8, f64::from(it.x), f64::from(it.y), f64::from(it.z), Scaling::Int)
                .map_err(|e| PlanError {
                    text: format!("mission item {seq}: {e}"),
                    result: apm::MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
                })
        };
        let [p1, p2, p3, p4] = it.params.map(f64::from);
        match it.command {
            apm::MavCmd::MAV_CMD_NAV_TAKEOFF => r.altitude = point()?.z.or(r.altitude),
            apm::MavCmd::MAV_CMD_DO_CHANGE_SPEED => r.cruise_speed = Some(p2),
            apm::MavCmd::MAV_CMD_NAV_WAYPOINT => match point()? {
                SimPoint { x: Some(x), z: Some(z) } => r.object = Some(ObjectLocation { x, z }),
                _ => {
                    return refuse(
                        "a waypoint needs a latitude, a longitude and an altitude".into(),
                        apm::MavMissionResult::MAV_MISSION_INVALID,
                    );
                }
            },
            apm::MavCmd::MAV_CMD_USER_1 | apm::MavCmd::MAV_CMD_USER_2 => {
                if !(p1.fract() == 0.0 && (0.0..=3.0).contains(&p1)) {
                    return refuse(
                        format!("param 1 is the hook, 1 to 3 or 0 for all three (got {p1})"),
                        apm::MavMissionResult::MAV_MISSION_INVALID_PARAM1,
                    );
                }
                let hooks = if p1 == 0.0 { 0..3 } else { (p1 as usize - 1)..(p1 as usize) };
                for j in hooks {
                    let w = Waypoint { t: p2, dx: p3, dz: p4 };
                    match (&mut motions[j], it.command) {
                        (m @ ObjectMotion::Rest, apm::MavCmd::MAV_CMD_USER_1) => {
                            *m = ObjectMotion::Velocity { vx: p2, vz: p3 };
                        }
                        (m @ ObjectMotion::Rest, _) => {
                            *m =
                                ObjectMotion::Path { waypoints: Waypoints::try_from(&[w][..]).expect("one") };
                        }
                        (ObjectMotion::Path { waypoints }, apm::MavCmd::MAV_CMD_USER_2) => {
                            if !waypoints.push(w) {
                                return refuse(
                                    format!("hook {}'s path has more than {MAX_WAYPOINTS} waypoints", j + 1),
                                    apm::MavMissionResult::MAV_MISSION_INVALID,
                                );
                            }
                        }
                        _ => {
                            return refuse(
                                format!(
                                    "hook {}'s object has a motion already: one velocity, or one path",
                                    j + 1
                                ),
                                apm::MavMissionResult::MAV_MISSION_INVALID,
                            );
                        }
                    }
                }
            }
            _ => {}
        }
    }
    r.object_motions = Some(motions);
    Ok(r)
}

fn item_message(it: &Item, seq: u16, to: (u8, u8)) -> apm::MavMessage {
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
        mission_type: apm::MavMissionType::MAV_MISSION_TYPE_MISSION,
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

fn request_item(seq: u16, to: (u8, u8)) -> apm::MavMessage {
    apm::MavMessage::MISSION_REQUEST_INT(apm::MISSION_REQUEST_INT_DATA {
        seq,
        target_system: to.0,
        target_component: to.1,
        mission_type: apm::MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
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
    if mission_type != apm::MavMissionType::MAV_MISSION_TYPE_MISSION {
        // Fence and rally: there are none, and an empty plan is an answer (QGroundControl asks for
        // both on connect); uploads of them are UNSUPPORTED.
        let reply = match msg {
            M::MISSION_REQUEST_LIST(_) => count_message(0, from, mission_type),
            _ => ack(from, R::MAV_MISSION_UNSUPPORTED, mission_type),
        };
        v.reply(asker, i, &reply);
        return true;
    }
    let mt = apm::MavMissionType::MAV_MISSION_TYPE_MISSION;
    match msg {
        M::MISSION_COUNT(m) if m.count == 0 => {
            v.missions.plans().stored = Some(Vec::new());
            v.reply(asker, i, &ack(from, R::MAV_MISSION_ACCEPTED, mt));
        }
        M::MISSION_COUNT(m) if usize::from(m.count) > MAX_ITEMS => {
            v.reply(asker, i, &ack(from, R::MAV_MISSION_NO_SPACE, mt));
        }
        M::MISSION_COUNT(m) => {
            v.missions.plans().upload = Some(Upload { count: m.count, items: Vec::new(), vehicle: i, from });
            v.reply(asker, i, &request_item(0, from));
        }
        M::MISSION_ITEM_INT(m) => item_received(v, asker, i, from, m).await,
        M::MISSION_REQUEST_LIST(_) => {
            let n = current_items(v).len() as u16;
            let count = count_message(n, from, mt);
            v.reply(asker, i, &count);
        }
        M::MISSION_REQUEST_INT(m) => {
            let items = current_items(v);
            match items.get(usize::from(m.seq)) {
                Some(it) => v.reply(asker, i, &item_message(it, m.seq, from)),
                None => v.reply(asker, i, &ack(from, R::MAV_MISSION_INVALID_SEQUENCE, mt)),
            }
        }
        M::MISSION_CLEAR_ALL(_) => {
            v.missions.plans().stored = Some(Vec::new());
            v.reply(asker, i, &ack(from, R::MAV_MISSION_ACCEPTED, mt));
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
    let (next, done) = {
        let mut plans = v.missions.plans();
        let Some(up) = plans.upload.as_mut().filter(|u| u.vehicle == i && u.from == from) else {
            return;
        };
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
        if n < up.count { (Some(n), None) } else { (None, plans.upload.take()) }
    };
    if let Some(seq) = next {
        v.reply(asker, i, &request_item(seq, from));
    }
    let Some(up) = done else { return };
    let result = match request_of(&v.home, &up.items) {
        Err(e) => {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, &e.text);
            e.result
        }
        Ok(req) => match v.handle.request(|r| Command::Mission(Box::new(req), r)).await {
            Ok(_) => {
                v.missions.plans().stored = Some(up.items);
                R::MAV_MISSION_ACCEPTED
            }
            Err(RequestError::Refused(r)) if r.is_invalid() => {
                let text = format!("mission {}", r.message());
                v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, &text);
                R::MAV_MISSION_INVALID
            }
            Err(_) => R::MAV_MISSION_DENIED,
        },
    };
    v.reply(asker, i, &ack(from, result, apm::MavMissionType::MAV_MISSION_TYPE_MISSION));
}

fn current_items(v: &Vehicles) -> Vec<Item> {
    if let Some(items) = v.missions.plans().stored.clone() {
        return items;
    }
    describe(&v.home, &v.handle.snapshot().to_state())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_described_mission_uploads_back_to_the_same_mission() {
        let home = Home { heading: 30.0, ..Home::default() };
        let mut s = initial_state();
        s.mission.object = ObjectLocation { x: 14.0, z: 0.4 };
        let r = request_of(&home, &describe(&home, &s)).unwrap();
        assert_eq!(r.altitude, Some(s.mission.altitude));
        assert!((r.cruise_speed.unwrap() - s.mission.cruise_speed).abs() < 1e-6);
        let o = r.object.unwrap();
        assert!((o.x - 14.0).abs() < 0.02 && (o.z - 0.4).abs() < 1e-6, "{o:?}");
    }

    #[test]
    fn motions_travel_as_user_items_and_a_bad_one_names_its_item() {
        let home = Home { heading: 30.0, ..Home::default() };
        let mut s = initial_state();
        let path = ObjectMotion::Path {
            waypoints: Waypoints::try_from(
                &[Waypoint { t: 10.0, dx: 1.0, dz: 0.0 }, Waypoint { t: 20.0, dx: 1.5, dz: 0.25 }][..],
            )
            .unwrap(),
        };
        let velocity = ObjectMotion::Velocity { vx: -0.25, vz: 0.0 };
        s.mission.object_motions = [velocity, path, ObjectMotion::Rest];
        let items = describe(&home, &s);
        assert_eq!(items.len(), 3 + 1 + 2, "{items:?}");
        assert_eq!(request_of(&home, &items).unwrap().object_motions, Some(s.mission.object_motions));
        // Alike: one item for all three.
        s.mission.object_motions = [velocity; 3];
        let items = describe(&home, &s);
        assert_eq!((items.len(), items[3].params[0]), (4, 0.0));
        assert_eq!(request_of(&home, &items).unwrap().object_motions, Some([velocity; 3]));
        // A plan with no motion items: every object at rest.
        let still = request_of(&home, &items[..3]).unwrap();
        assert_eq!(still.object_motions, Some([ObjectMotion::Rest; 3]));
        // A hook that is not one; a velocity and a path for the same object; a 17th waypoint.
        let user = Item::user;
        let bad = |items: &[Item]| request_of(&home, items).unwrap_err();
        let e = bad(&[user(apm::MavCmd::MAV_CMD_USER_1, [4.0, 0.1, 0.0, 0.0])]);
        assert_eq!(e.result, apm::MavMissionResult::MAV_MISSION_INVALID_PARAM1);
        assert!(e.text.starts_with("mission item 0: param 1 is the hook"), "{e:?}");
        let e = bad(&[
            user(apm::MavCmd::MAV_CMD_USER_1, [2.0, 0.1, 0.0, 0.0]),
            user(apm::MavCmd::MAV_CMD_USER_2, [0.0, 5.0, 0.1, 0.0]),
        ]);
        assert!(e.text.starts_with("mission item 1: hook 2's object has a motion already"), "{e:?}");
        let many: Vec<Item> = (1..=17)
            .map(|k| user(apm::MavCmd::MAV_CMD_USER_2, [3.0, k as f32, 0.1 * k as f32, 0.0]))
            .collect();
        assert!(
            bad(&many).text.starts_with("mission item 16: hook 3's path has more than 16"),
            "{:?}",
            bad(&many)
        );
    }

    fn initial_state() -> State {
        let sim = mluas_sim::simulation::Simulation::new(
            Default::default(),
            mluas_sim::scenario::RunLength::fixed(10.0).unwrap(),
        )
        .unwrap();
        let mission = crate::snapshot::active_mission(&sim, 1, mluas_protocol::mission::MissionStart::NewRun);
        let clock = crate::realtime::Pace::Scaled(1.0).clock();
        let state = crate::snapshot::LoopState {
            run: 1,
            mode: mluas_protocol::state::RunMode::Paused,
            clock,
            mission,
            stats: Default::default(),
            paced_by_controller: false,
        };
        crate::snapshot::Snapshot::capture(&sim, state).to_state()
    }
}
