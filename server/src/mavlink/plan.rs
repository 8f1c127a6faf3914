//! What a mission plan means for the chain, both ways: the items that describe the active mission
//! ([`describe`]), and what an uploaded plan asks for ([`request_of`]). A plan is one of two
//! things, as the ground station drew it:
//!
//! - **A pick**: a `DO_GRIPPER` (211) grab (param 2 = 1) after a `NAV_WAYPOINT` makes that waypoint
//!   the object's place, and the plan the same mission as `POST /api/v1/mission` (the swoop);
//!   other waypoints are kept but not flown.
//! - **A path** (no grab): the chain's centre flies through every `NAV_WAYPOINT` in turn (each
//!   projected on its plane: x its distance along the heading, z its altitude above home), at rest
//!   at each, then holds at the last, or lands there (`NAV_LAND`), or returns and lands
//!   (`NAV_RETURN_TO_LAUNCH`, at `RTL_RETURN_ALT` or else the take-off altitude), as
//!   [`mluas_sim::route::Route::path`], at the plan's speed; no swoop, and the mission stays as it
//!   was. QGroundControl's own `example-mission.plan` is one.
//!
//! | item | what |
//! |---|---|
//! | `NAV_TAKEOFF` (22), z | cruise altitude A_z above home, m |
//! | `DO_CHANGE_SPEED` (178), param 2 | cruise speed v_h, m/s (also the path's speed); above the chain's 5 m/s it is clamped, and a STATUSTEXT says so, as PX4 clamps a mission speed |
//! | `NAV_WAYPOINT` (16), lat/lon/alt | a waypoint (x along the heading, altitude above home) |
//! | `DO_GRIPPER` (211), param 2 = 1 | pick the object at the waypoint before it |
//! | `NAV_LAND` (21), `NAV_RETURN_TO_LAUNCH` (20) | how a path ends |
//! | `USER_1` (31010), params 1–3 | object velocity: hook 1–3 (0: all three), v_x along the heading and v_z up, m/s |
//! | `USER_2` (31011), params 1–4 | object path waypoint: hook 1–3 (0: all three), t after the mission's start (s), d_x along the heading and d_z up (m); in order, 1 to 16 per hook |
//!
//! MAVLink has no command for an object's motion, so the two reserved user commands carry it
//! (frame `MISSION`): a plan is the whole of the motions, and an object no item moves is at rest.
//! Other items are kept (and downloaded back) but do nothing.

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::mission::{MAX_WAYPOINTS, Waypoint, Waypoints};
use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation, ObjectMotion};
use mluas_sim::mission::MAX_CRUISE_SPEED;

use super::world::{Home, Scaling, SimPoint};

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

/// The items that describe the active mission: take-off, speed, the object's waypoint and the grab, then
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

/// Take-off, speed, the object's waypoint and the grab there.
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
        // The pick: grab (param 2) with gripper 1 (param 1) at the waypoint before.
        Item::user(apm::MavCmd::MAV_CMD_DO_GRIPPER, [1.0, GRAB as f32, 0.0, 0.0]),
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

/// What an uploaded plan asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// A pick: the mission, the object at the waypoint the grab follows.
    Pick(MissionRequest),
    /// No pick: the chain's path, at its speed; its take-off altitude is Return's (unless
    /// `RTL_RETURN_ALT` says otherwise).
    Path {
        /// The speed and the take-off altitude.
        request: MissionRequest,
        /// The waypoints, (x, z) m.
        points: Vec<(f64, f64)>,
        /// After the last.
        end: End,
    },
}

/// How a path ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// Hold at the last waypoint.
    Hold,
    /// `NAV_LAND`: land there.
    Land,
    /// `NAV_RETURN_TO_LAUNCH`: return over the start and land.
    Return,
}

/// A plan, and what was changed to fly it (a speed clamped), for STATUSTEXT.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    /// The plan.
    pub plan: Plan,
    /// What was changed, by item.
    pub notices: Vec<String>,
}

/// MAVLink's GRIPPER_ACTION_GRAB.
const GRAB: f64 = 1.0;

/// The plan an upload asks for; its positions are read in their frames ([`Home::from_frame`]).
/// An item in a frame the sim cannot place, a waypoint without a full position, a grab with no
/// waypoint before it, or a motion item that names no hook or mixes a velocity with a path is
/// refused (the error says which item). The values themselves are the mission's (or the path's)
/// to check, with their field.
pub fn request_of(home: &Home, items: &[Item]) -> Result<Planned, PlanError> {
    let mut r = MissionRequest::default();
    let mut motions = [ObjectMotion::Rest; 3];
    let (mut points, mut pick, mut end, mut notices) = (Vec::new(), None, End::Hold, Vec::new());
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
            apm::MavCmd::MAV_CMD_DO_CHANGE_SPEED if p2 > MAX_CRUISE_SPEED => {
                notices.push(format!(
                    "mission item {seq}: speed {p2} m/s clamped to {MAX_CRUISE_SPEED} m/s, the chain's limit"
                ));
                r.cruise_speed = Some(MAX_CRUISE_SPEED);
            }
            apm::MavCmd::MAV_CMD_DO_CHANGE_SPEED => r.cruise_speed = Some(p2),
            apm::MavCmd::MAV_CMD_NAV_WAYPOINT => match point()? {
                SimPoint { x: Some(x), z: Some(z) } => points.push((x, z)),
                _ => {
                    return refuse(
                        "a waypoint needs a latitude, a longitude and an altitude".into(),
                        apm::MavMissionResult::MAV_MISSION_INVALID,
                    );
                }
            },
            apm::MavCmd::MAV_CMD_DO_GRIPPER if p2 == GRAB => match points.last() {
                Some(&(x, z)) => pick = Some(ObjectLocation { x, z }),
                None => {
                    return refuse(
                        "a grab (DO_GRIPPER) picks the object at the waypoint before it: there is none"
                            .into(),
                        apm::MavMissionResult::MAV_MISSION_INVALID,
                    );
                }
            },
            apm::MavCmd::MAV_CMD_NAV_LAND => end = End::Land,
            apm::MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => end = End::Return,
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
    let plan = match pick {
        Some(object) => {
            r.object = Some(object);
            r.object_motions = Some(motions);
            Plan::Pick(r)
        }
        None => Plan::Path { request: r, points, end },
    };
    Ok(Planned { plan, notices })
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_described_mission_uploads_back_to_the_same_mission() {
        let home = Home { heading: 30.0, ..Home::default() };
        let mut s = initial_state();
        s.mission.object = ObjectLocation { x: 14.0, z: 0.4 };
        let Plan::Pick(r) = request_of(&home, &describe(&home, &s)).unwrap().plan else { panic!("a pick") };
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
        let pick = |items: &[Item]| match request_of(&home, items).unwrap().plan {
            Plan::Pick(r) => r,
            other => panic!("{other:?}"),
        };
        assert_eq!(items.len(), 4 + 1 + 2, "{items:?}");
        assert_eq!(pick(&items).object_motions, Some(s.mission.object_motions));
        // Alike: one item for all three.
        s.mission.object_motions = [velocity; 3];
        let items = describe(&home, &s);
        assert_eq!((items.len(), items[4].params[0]), (5, 0.0));
        assert_eq!(pick(&items).object_motions, Some([velocity; 3]));
        // A plan with no motion items: every object at rest.
        let still = pick(&items[..4]);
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

    #[test]
    fn a_plan_without_a_grab_is_a_path_its_speed_clamped_and_said() {
        let home = Home::default();
        let s = initial_state();
        let mut items = describe(&home, &s);
        items.pop(); // no grab
        items[1].params[1] = 10.0;
        items.push(Item {
            command: apm::MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            ..Item::user(apm::MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 4])
        });
        let planned = request_of(&home, &items).unwrap();
        let Plan::Path { request, points, end } = planned.plan else { panic!("a path") };
        assert_eq!((request.cruise_speed, end, points.len()), (Some(MAX_CRUISE_SPEED), End::Return, 1));
        assert!((points[0].0 - s.mission.object.x).abs() < 0.02, "{points:?}");
        assert_eq!(planned.notices, ["mission item 1: speed 10 m/s clamped to 5 m/s, the chain's limit"]);
        let grab_first = [Item::user(apm::MavCmd::MAV_CMD_DO_GRIPPER, [1.0, 1.0, 0.0, 0.0])];
        assert!(request_of(&home, &grab_first).unwrap_err().text.contains("no"), "a grab needs a waypoint");
    }

    fn initial_state() -> State {
        let sim = mluas_sim::simulation::Simulation::new(
            Default::default(),
            mluas_sim::scenario::RunLength::fixed(10.0).unwrap(),
        )
        .unwrap();
        let mission = mluas_sim::wire::active_mission(&sim, 1, mluas_protocol::mission::MissionStart::NewRun);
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
