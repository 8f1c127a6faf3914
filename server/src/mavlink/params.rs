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
//! | `SIM_WIND_SPD` | mean wind speed, m/s (ArduPilot's name) |
//! | `SIM_WIND_DIR` | where the wind comes from, deg clockwise from north (ArduPilot's sense; only its component along the chain's heading acts) |
//! | `SIM_WIND_TURB` | Dryden turbulence level: 0 none, 1 light, 2 moderate, 3 severe (ArduPilot's is an amplitude in m/s) |

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::disturbance::{Intensity, WindConfig};
use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation};

use super::world::Home;
use super::{Asker, Vehicles};
use crate::realtime::{Command, Handle, Pace, RequestError};

/// One parameter.
pub struct Param {
    /// Its id on the wire (at most 16 characters).
    pub name: &'static str,
    get: fn(&State, &Home) -> f64,
    set: fn(&State, &Home, f64) -> Result<Change, String>,
}

/// What setting a parameter asks of the loop.
enum Change {
    Mission(Box<MissionRequest>),
    TimeScale(f64),
    Wind(WindConfig),
}

fn mission(f: impl FnOnce(&mut MissionRequest)) -> Result<Change, String> {
    let mut r = MissionRequest::default();
    f(&mut r);
    Ok(Change::Mission(Box::new(r)))
}

fn wind(s: &State, f: impl FnOnce(&mut WindConfig)) -> Result<Change, String> {
    let mut w = s.wind.config.clone();
    f(&mut w);
    Ok(Change::Wind(w))
}

/// ArduPilot's SIM_WIND_DIR, where the wind comes *from*, deg clockwise from north, of a wind
/// blowing towards `towards` deg from the sim's +x, which points `heading` deg from north.
fn wind_from(towards: f64, heading: f64) -> f64 {
    (towards + heading + 180.0).rem_euclid(360.0)
}

/// The Dryden intensities by SIM_WIND_TURB level.
const TURBULENCE: [Intensity; 4] =
    [Intensity::None, Intensity::Light, Intensity::Moderate, Intensity::Severe];

/// The parameters, in index order.
pub const PARAMS: [Param; 9] = [
    Param {
        name: "MIS_OBJ_X",
        get: |s, _| s.mission.object.x,
        set: |s, _, v| mission(|r| r.object = Some(ObjectLocation { x: v, z: s.mission.object.z })),
    },
    Param {
        name: "MIS_OBJ_Z",
        get: |s, _| s.mission.object.z,
        set: |s, _, v| mission(|r| r.object = Some(ObjectLocation { x: s.mission.object.x, z: v })),
    },
    Param {
        name: "MIS_SPEED",
        get: |s, _| s.mission.cruise_speed,
        set: |_, _, v| mission(|r| r.cruise_speed = Some(v)),
    },
    Param {
        name: "MIS_ALT",
        get: |s, _| s.mission.altitude,
        set: |_, _, v| mission(|r| r.altitude = Some(v)),
    },
    Param {
        name: "MIS_DIP_T",
        get: |s, _| s.mission.dip_duration,
        set: |_, _, v| mission(|r| r.dip_duration = Some(v)),
    },
    Param { name: "SIM_TIME_SCALE", get: |s, _| s.clock.time_scale, set: |_, _, v| Ok(Change::TimeScale(v)) },
    Param {
        name: "SIM_WIND_SPD",
        get: |s, _| s.wind.config.mean_speed,
        set: |s, _, v| wind(s, |w| w.mean_speed = v),
    },
    Param {
        name: "SIM_WIND_DIR",
        get: |s, home| wind_from(s.wind.config.direction, home.heading),
        set: |s, home, v| {
            // From v (true) is towards v + 180 (true), which is v + 180 − heading from the sim's +x.
            wind(s, |w| w.direction = (v + 180.0 - home.heading).rem_euclid(360.0))
        },
    },
    Param {
        name: "SIM_WIND_TURB",
        get: |s, _| TURBULENCE.iter().position(|&i| i == s.wind.config.turbulence).unwrap_or(0) as f64,
        set: |s, _, v| match super::number::whole::<usize>(v).filter(|&k| k < TURBULENCE.len()) {
            Some(k) => wind(s, |w| w.turbulence = TURBULENCE[k]),
            None => Err(format!(
                "must be a Dryden level 0 (none), 1 (light), 2 (moderate) or 3 (severe) (got {v})"
            )),
        },
    },
];

/// The index of parameter `name`.
pub fn find(name: &str) -> Option<usize> {
    PARAMS.iter().position(|p| p.name == name)
}

/// The value of parameter `i` in state `s`, the world placed at `home`.
pub fn value(i: usize, s: &State, home: &Home) -> f64 {
    (PARAMS[i].get)(s, home)
}

/// Sets parameter `i` to `v`: `Err` carries the rule it broke.
async fn set_value(handle: &Handle, home: &Home, i: usize, v: f64) -> Result<(), String> {
    let name = PARAMS[i].name;
    if !v.is_finite() {
        return Err(format!("{name}: must be finite"));
    }
    let s = handle.snapshot().to_state();
    let change = (PARAMS[i].set)(&s, home, v).map_err(|rule| format!("{name}: {rule}"))?;
    let r = match change {
        Change::Mission(req) => handle.request(|r| Command::Mission(req, r)).await.map(|_| ()),
        Change::Wind(w) => handle.request(|r| Command::SetWind(w, r)).await.map(|_| ()),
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

fn param_value(k: usize, s: &State, home: &Home) -> apm::MavMessage {
    apm::MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: value(k, s, home) as f32,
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
            v.reply(asker, i, &param_value(k, &st, &v.home));
        }
    }
}

/// PARAM_REQUEST_READ: one parameter, by index or by name, to the asker.
pub fn read(v: &Vehicles, asker: &Asker, r: &apm::PARAM_REQUEST_READ_DATA) {
    let k = if r.param_index >= 0 { Some(r.param_index as usize) } else { param_name(&r.param_id) };
    if let Some(k) = k.filter(|&k| k < PARAMS.len()) {
        let st = v.handle.snapshot().to_state();
        for i in v.link.targets(r.target_system) {
            v.reply(asker, i, &param_value(k, &st, &v.home));
        }
    }
}

/// Answers a PARAM_SET that may not be with the parameter's value, unchanged, from vehicle `i`.
pub fn echo(v: &Vehicles, asker: &Asker, i: usize, r: &apm::PARAM_SET_DATA) {
    if let Some(k) = param_name(&r.param_id) {
        v.reply(asker, i, &param_value(k, &v.handle.snapshot().to_state(), &v.home));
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
    let refusal = set_value(&v.handle, &v.home, k, f64::from(r.param_value)).await.err();
    let st = v.handle.snapshot().to_state();
    for i in vehicles {
        v.announce(asker, i, &param_value(k, &st, &v.home));
        if let Some(rule) = &refusal {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, rule);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_is_found_by_name_and_reads_a_finite_value() {
        let (s, home) = (crate::mavlink::tests::paper_state(), Home::default());
        for (i, p) in PARAMS.iter().enumerate() {
            assert_eq!(find(p.name), Some(i));
            assert!(p.name.len() <= 16, "{}: a MAVLink id is 16 characters at most", p.name);
            assert!(value(i, &s, &home).is_finite(), "{}", p.name);
        }
        assert_eq!(find("NO_SUCH_PARAM"), None);
        let k = find("MIS_SPEED").expect("the cruise speed is a parameter");
        assert_eq!(value(k, &s, &home), s.mission.cruise_speed);
        let apm::MavMessage::PARAM_VALUE(v) = param_value(k, &s, &home) else { panic!("PARAM_VALUE") };
        assert_eq!((usize::from(v.param_index), usize::from(v.param_count)), (k, PARAMS.len()));
    }

    #[test]
    fn a_wind_towards_the_heading_comes_from_behind() {
        assert_eq!(wind_from(0.0, 0.0), 180.0, "blowing north along a northbound chain: from the south");
        assert_eq!(wind_from(180.0, 90.0), 90.0);
    }
}
