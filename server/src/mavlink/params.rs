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

use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation};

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
    Pace(Pace),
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
    Param { name: "SIM_TIME_SCALE", get: |s| s.clock.time_scale, set: |_, v| Change::Pace(Pace::Scaled(v)) },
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
pub async fn set(handle: &Handle, i: usize, v: f64) -> Result<(), String> {
    if !v.is_finite() {
        return Err(format!("{}: must be finite", PARAMS[i].name));
    }
    let s = handle.snapshot().to_state();
    let r = match (PARAMS[i].set)(&s, v) {
        Change::Mission(req) => handle.request(|r| Command::Mission(req, r)).await.map(|_| ()),
        Change::Pace(Pace::Scaled(x)) => {
            let (lo, hi) = crate::realtime::TIME_SCALE_RANGE;
            if !(lo..=hi).contains(&x) {
                return Err(format!("{}: must be in [{lo}, {hi}]", PARAMS[i].name));
            }
            handle.request(|r| Command::SetPace(Pace::Scaled(x), r)).await.map(|_| ())
        }
        Change::Pace(p) => handle.request(|r| Command::SetPace(p, r)).await.map(|_| ()),
    };
    r.map_err(|e| match e {
        RequestError::Refused(refusal) => format!("{}: {refusal}", PARAMS[i].name),
        other => other.to_string(),
    })
}
