//! The parameter protocol: real, settable parameters of the running simulation, the same on each of
//! the four vehicles (one rigid system). Setting one changes the sim exactly as the HTTP API would
//! (a mission re-plan, a new pace); a refused value is answered with the unchanged value and a
//! STATUSTEXT giving the rule.
//!
//! | name | what |
//! |---|---|
//! | `MIS_OBJ_X`, `MIS_OBJ_Z` | object location x_o, z_o, m |
//! | `MIS_SPEED` | cruise speed v_h, m/s |
//! | `MIS_ALT` | cruise altitude A_z, m |
//! | `MIS_DIP_T` | dip duration t_g, s |
//! | `SIM_TIME_SCALE` | sim seconds per wall second (0: free-running, read-only as such) |

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation};

use super::{Asker, Vehicles};
use crate::realtime::{Command, Handle, Pace, RequestError};

/// One parameter.
pub struct Param {
    /// Its id on the wire (at most 16 characters).
    pub name: &'static str,
    get: fn(&State) -> f64,
    set: fn(&State, f64) -> Change,
}

/// What setting a parameter asks of the loop.
enum Change {
    Mission(MissionRequest),
    TimeScale(f64),
}

fn mission(f: impl FnOnce(&mut MissionRequest)) -> Change {
    let mut r = MissionRequest::default();
    f(&mut r);
    Change::Mission(r)
}

/// The parameters, in index order.
pub const PARAMS: [Param; 6] = [
    Param {
        name: "MIS_OBJ_X",
        get: |s| s.mission.object.x,
        set: |s, v| mission(|r| r.object = Some(ObjectLocation { x: v, z: s.mission.object.z })),
    },
    Param {
        name: "MIS_OBJ_Z",
        get: |s| s.mission.object.z,
        set: |s, v| mission(|r| r.object = Some(ObjectLocation { x: s.mission.object.x, z: v })),
    },
    Param {
        name: "MIS_SPEED",
        get: |s| s.mission.cruise_speed,
        set: |_, v| mission(|r| r.cruise_speed = Some(v)),
    },
    Param { name: "MIS_ALT", get: |s| s.mission.altitude, set: |_, v| mission(|r| r.altitude = Some(v)) },
    Param {
        name: "MIS_DIP_T",
        get: |s| s.mission.dip_duration,
        set: |_, v| mission(|r| r.dip_duration = Some(v)),
    },
    Param { name: "SIM_TIME_SCALE", get: |s| s.clock.time_scale, set: |_, v| Change::TimeScale(v) },
];

/// The index of parameter `name`.
pub fn find(name: &str) -> Option<usize> {
    PARAMS.iter().position(|p| p.name == name)
}

/// The value of parameter `i` in state `s`.
pub fn value(i: usize, s: &State) -> f64 {
    (PARAMS[i].get)(s)
}

/// Sets parameter `i` to `v`: `Err` carries the rule it broke.
async fn set_value(handle: &Handle, i: usize, v: f64) -> Result<(), String> {
    let name = PARAMS[i].name;
    if !v.is_finite() {
        return Err(format!("{name}: must be finite"));
    }
    let s = handle.snapshot().to_state();
    let r = match (PARAMS[i].set)(&s, v) {
        Change::Mission(req) => handle.request(|r| Command::Mission(req, r)).await.map(|_| ()),
        Change::TimeScale(x) => {
            let pace = Pace::scaled(x).map_err(|r| r.renamed(name).to_string())?;
            handle.request(|r| Command::SetPace(pace, r)).await.map(|_| ())
        }
    };
    r.map_err(|e| match e {
        RequestError::Refused(refusal) => format!("{name}: {refusal}"),
        other => other.to_string(),
    })
}

fn param_name(id: &::mavlink::types::CharArray<16>) -> Option<usize> {
    find(id.to_str().ok()?.trim_end_matches('\0'))
}

fn param_value(k: usize, s: &State) -> apm::MavMessage {
    apm::MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: value(k, s) as f32,
        param_count: PARAMS.len() as u16,
        param_index: k as u16,
        param_id: PARAMS[k].name.into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// PARAM_REQUEST_LIST: every parameter, from each vehicle addressed, to the asker.
pub fn list(v: &Vehicles, asker: &Asker, r: &apm::PARAM_REQUEST_LIST_DATA) {
    let st = v.handle.snapshot().to_state();
    for i in v.link.targets(r.target_system) {
        for k in 0..PARAMS.len() {
            v.reply(asker, i, &param_value(k, &st));
        }
    }
}

/// PARAM_REQUEST_READ: one parameter, by index or by name, to the asker.
pub fn read(v: &Vehicles, asker: &Asker, r: &apm::PARAM_REQUEST_READ_DATA) {
    let k = if r.param_index >= 0 { Some(r.param_index as usize) } else { param_name(&r.param_id) };
    if let Some(k) = k.filter(|&k| k < PARAMS.len()) {
        let st = v.handle.snapshot().to_state();
        for i in v.link.targets(r.target_system) {
            v.reply(asker, i, &param_value(k, &st));
        }
    }
}

/// Answers a PARAM_SET that may not be with the parameter's value, unchanged, from vehicle `i`.
pub fn echo(v: &Vehicles, asker: &Asker, i: usize, r: &apm::PARAM_SET_DATA) {
    if let Some(k) = param_name(&r.param_id) {
        v.reply(asker, i, &param_value(k, &v.handle.snapshot().to_state()));
    }
}

/// PARAM_SET: sets the parameter, then announces the value now in force to every ground station
/// (the new one; or, refused, the old one, with a STATUSTEXT giving the rule to the asker).
pub async fn set(v: &Vehicles, asker: &Asker, r: &apm::PARAM_SET_DATA) {
    let vehicles = v.link.targets(r.target_system);
    let Some(k) = param_name(&r.param_id) else { return };
    if vehicles.is_empty() {
        return;
    }
    let refusal = set_value(&v.handle, k, f64::from(r.param_value)).await.err();
    let st = v.handle.snapshot().to_state();
    for i in vehicles {
        v.announce(asker, i, &param_value(k, &st));
        if let Some(rule) = &refusal {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, rule);
        }
    }
}
