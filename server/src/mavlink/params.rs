//! The parameter protocol: real, settable parameters of the running simulation, the same on each of
//! the four vehicles (one rigid system). Setting one changes the sim exactly as the HTTP API would
//! (a mission re-plan, a new pace); a refused value is answered with the unchanged value and a
//! STATUSTEXT giving the rule. An unknown name is answered as PX4 answers it: a STATUSTEXT
//! `[pm] unknown param: NAME` (and no PARAM_VALUE).
//!
//! Every flavour has [`COMMON`]; `px4` adds [`PX4`]'s names (MAVSDK's `action` reads and sets
//! them, QGroundControl's PX4 plugin reads them at connect), `ardupilot` adds [`ARDUPILOT`]'s. Each
//! parameter carries its own description: the book's MAVLink reference
//! (`docs/reference/mavlink.md`) is generated from these tables, and a test fails when it drifts.
//!
//! INT32 parameters are encoded as each autopilot encodes them: bytewise for PX4, a C cast for
//! ArduPilot (what QGroundControl and MAVSDK expect of each).

use std::sync::LazyLock;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};

use mluas_protocol::FenceAction;

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::disturbance::{Intensity, WindConfig};
use mluas_protocol::state::State;
use mluas_protocol::{MissionRequest, ObjectLocation};

use super::flavour::Flavour;
use super::world::Home;
use super::{Asker, Vehicles};
use crate::realtime::Setting;

/// What the parameters read besides the sim's state: where the world is and the settings kept here.
pub struct Context<'a> {
    /// Where the sim is in the world.
    pub home: &'a Home,
    /// The settings that are the ground-station interface's own.
    pub settings: &'a Settings,
}

/// Settings that belong to the ground-station interface, not to the sim.
#[derive(Debug)]
pub struct Settings {
    /// Return's altitude above home, m, as f64 bits (0: the cruise altitude).
    return_altitude: AtomicU64,
    /// Whether failure injection is enabled (PX4's SYS_FAILURE_EN).
    failure_injection: AtomicBool,
    /// The fence action parameter's value, in the flavour's numbering ([`UNSET`]: its default).
    fence_action: AtomicU8,
}

/// A setting never set.
const UNSET: u8 = u8::MAX;

impl Default for Settings {
    fn default() -> Self {
        Self {
            return_altitude: AtomicU64::new(0),
            failure_injection: AtomicBool::new(false),
            fence_action: AtomicU8::new(UNSET),
        }
    }
}

/// What each value of PX4's `GF_ACTION` does (4, flight termination, is not simulated).
const GF_ACTION: [Option<FenceAction>; 6] = [
    Some(FenceAction::Report), // 0: none (the breach is still an event)
    Some(FenceAction::Report), // 1: warning
    Some(FenceAction::Hold),   // 2: Hold mode (PX4's default)
    Some(FenceAction::Return), // 3: Return mode
    None,                      // 4: terminate
    Some(FenceAction::Land),   // 5: Land mode
];
/// What each value of ArduPilot's `FENCE_ACTION` does (the SmartRTL choices are RTL here).
const FENCE_ACTION: [Option<FenceAction>; 6] = [
    Some(FenceAction::Report), // 0: report only
    Some(FenceAction::Return), // 1: RTL or land (ArduPilot's default)
    Some(FenceAction::Land),   // 2: always land
    Some(FenceAction::Return), // 3: SmartRTL or RTL or land
    Some(FenceAction::Hold),   // 4: brake or land
    Some(FenceAction::Return), // 5: SmartRTL or land
];

/// The fence action parameter of `flavour`: its table and its default.
fn fence_table(flavour: Flavour) -> (&'static [Option<FenceAction>; 6], u8) {
    match flavour {
        Flavour::Px4 => (&GF_ACTION, 2),
        Flavour::Ardupilot => (&FENCE_ACTION, 1),
    }
}

impl Settings {
    /// Return's altitude above home, m (`None`: the cruise altitude).
    pub fn return_altitude(&self) -> Option<f64> {
        Some(f64::from_bits(self.return_altitude.load(Ordering::Relaxed))).filter(|&a| a > 0.0)
    }

    /// Whether INJECT_FAILURE is accepted.
    pub fn failure_injection(&self) -> bool {
        self.failure_injection.load(Ordering::Relaxed)
    }

    /// The fence action parameter's value under `flavour`.
    fn fence_action_value(&self, flavour: Flavour) -> u8 {
        match self.fence_action.load(Ordering::Relaxed) {
            UNSET => fence_table(flavour).1,
            v => v,
        }
    }

    /// What a fence breach does under `flavour`.
    pub fn fence_action(&self, flavour: Flavour) -> FenceAction {
        let (table, default) = fence_table(flavour);
        table[usize::from(self.fence_action_value(flavour))]
            .or(table[usize::from(default)])
            .unwrap_or_default()
    }
}

/// Sets the fence action parameter of `flavour` to `v`, if it is one of its values.
fn set_fence_action(c: &Context, flavour: Flavour, v: f64) -> Result<Change, String> {
    let (table, _) = fence_table(flavour);
    match super::number::whole::<usize>(v).filter(|&k| k < table.len()) {
        Some(k) if table[k].is_some() => {
            c.settings.fence_action.store(k as u8, Ordering::Relaxed);
            Ok(Change::Fence)
        }
        Some(_) => Err("4 (flight termination) is not simulated: 5 lands the chain".into()),
        None => Err(format!("must be a whole number in [0, 5] (got {v})")),
    }
}

/// One parameter.
pub struct Param {
    /// Its id on the wire (at most 16 characters).
    pub name: &'static str,
    /// Whether it is an INT32 (else a REAL32).
    integer: bool,
    /// What it is, with its unit: the book's reference is made from it (by a test, so only tests
    /// read it).
    #[cfg_attr(not(test), expect(dead_code))]
    doc: &'static str,
    get: fn(&State, &Context) -> f64,
    set: fn(&State, &Context, f64) -> Result<Change, String>,
}

/// What setting a parameter asks of the loop, or of the settings kept here.
enum Change {
    /// A change of the sim.
    Sim(Setting),
    /// A setting of this interface the sim's fence carries, already made: the fence sent again.
    Fence,
    /// A setting of this interface, already made.
    Kept,
}

fn mission(f: impl FnOnce(&mut MissionRequest)) -> Result<Change, String> {
    Ok(Change::Sim(Setting::mission(f)))
}

fn wind(s: &State, f: impl FnOnce(&mut WindConfig)) -> Result<Change, String> {
    let mut w = s.wind.config.clone();
    f(&mut w);
    Ok(Change::Sim(Setting::Wind(w)))
}

/// Sets Return's altitude to `v` m above home (0: the cruise altitude), if in [0, 120].
fn set_return_altitude(c: &Context, v: f64) -> Result<Change, String> {
    mluas_sim::rule::Range::closed(0.0, mluas_sim::mission::MAX_ALTITUDE, "m").check(v)?;
    c.settings.return_altitude.store(v.to_bits(), Ordering::Relaxed);
    Ok(Change::Fence)
}

/// ArduPilot's SIM_WIND_DIR, where the wind comes *from*, deg clockwise from north, of a wind
/// blowing towards `towards` deg from the sim's +x, which points `heading` deg from north.
fn wind_from(towards: f64, heading: f64) -> f64 {
    (towards + heading + 180.0).rem_euclid(360.0)
}

/// The Dryden intensities by SIM_WIND_TURB level.
const TURBULENCE: [Intensity; 4] =
    [Intensity::None, Intensity::Light, Intensity::Moderate, Intensity::Severe];

/// A read-only INT32 with value `v` (`v` must be a constant: it is an `fn` pointer's body).
macro_rules! fixed {
    ($name:literal, $v:literal, $doc:literal) => {
        Param {
            name: $name,
            integer: true,
            doc: $doc,
            get: |_, _| $v as f64,
            set: |_, _, _| Err(format!("read-only: this simulator's fixed value is {}", $v)),
        }
    };
}

/// The parameters every flavour has, in index order.
const COMMON: [Param; 9] = [
    Param {
        name: "MIS_OBJ_X",
        integer: false,
        doc: "object location x_o, m along the heading",
        get: |s, _| s.mission.object.x,
        set: |s, _, v| mission(|r| r.object = Some(ObjectLocation { x: v, z: s.mission.object.z })),
    },
    Param {
        name: "MIS_OBJ_Z",
        integer: false,
        doc: "object location z_o, m above home",
        get: |s, _| s.mission.object.z,
        set: |s, _, v| mission(|r| r.object = Some(ObjectLocation { x: s.mission.object.x, z: v })),
    },
    Param {
        name: "MIS_SPEED",
        integer: false,
        doc: "cruise speed v_h, m/s",
        get: |s, _| s.mission.cruise_speed,
        set: |_, _, v| mission(|r| r.cruise_speed = Some(v)),
    },
    Param {
        name: "MIS_ALT",
        integer: false,
        doc: "cruise altitude A_z, m above home",
        get: |s, _| s.mission.altitude,
        set: |_, _, v| mission(|r| r.altitude = Some(v)),
    },
    Param {
        name: "MIS_DIP_T",
        integer: false,
        doc: "dip duration t_g, s",
        get: |s, _| s.mission.dip_duration,
        set: |_, _, v| mission(|r| r.dip_duration = Some(v)),
    },
    Param {
        name: "SIM_TIME_SCALE",
        integer: false,
        doc: "sim seconds per wall second (0: free-running, read-only as such)",
        get: |s, _| s.clock.time_scale,
        set: |_, _, v| Ok(Change::Sim(Setting::TimeScale(v))),
    },
    Param {
        name: "SIM_WIND_SPD",
        integer: false,
        doc: "mean wind speed, m/s (ArduPilot SITL's name)",
        get: |s, _| s.wind.config.mean_speed,
        set: |s, _, v| wind(s, |w| w.mean_speed = v),
    },
    Param {
        name: "SIM_WIND_DIR",
        integer: false,
        doc: "where the wind comes from, deg clockwise from north (ArduPilot's sense; only its component along the heading acts on the planar chain)",
        get: |s, c| wind_from(s.wind.config.direction, c.home.heading),
        set: |s, c, v| {
            // From v (true) is towards v + 180 (true), which is v + 180 − heading from the sim's +x.
            wind(s, |w| w.direction = (v + 180.0 - c.home.heading).rem_euclid(360.0))
        },
    },
    Param {
        name: "SIM_WIND_TURB",
        integer: false,
        doc: "Dryden turbulence level: 0 none, 1 light, 2 moderate, 3 severe (ArduPilot's is an amplitude in m/s)",
        get: |s, _| TURBULENCE.iter().position(|&i| i == s.wind.config.turbulence).unwrap_or(0) as f64,
        set: |s, _, v| match super::number::whole::<usize>(v).filter(|&k| k < TURBULENCE.len()) {
            Some(k) => wind(s, |w| w.turbulence = TURBULENCE[k]),
            None => Err(format!(
                "must be a Dryden level 0 (none), 1 (light), 2 (moderate) or 3 (severe) (got {v})"
            )),
        },
    },
];

/// Parameter `of` under another autopilot's `name`: the same value, read and set alike.
const fn alias(name: &'static str, of: &Param, doc: &'static str) -> Param {
    Param { name, integer: of.integer, doc, get: of.get, set: of.set }
}

/// PX4's names (after [`COMMON`]): `MIS_TAKEOFF_ALT` is `MIS_ALT`, `MPC_XY_CRUISE` is `MIS_SPEED`.
const PX4: [Param; 14] = [
    alias(
        "MIS_TAKEOFF_ALT",
        &COMMON[3],
        "the cruise altitude A_z, m above home (`MIS_ALT`; MAVSDK's `get/set_takeoff_altitude`)",
    ),
    alias("MPC_XY_CRUISE", &COMMON[2], "the cruise speed v_h, m/s (`MIS_SPEED`)"),
    Param {
        name: "RTL_RETURN_ALT",
        integer: false,
        doc: "Return's altitude, m above home (0: the cruise altitude)",
        get: |_, c| c.settings.return_altitude().unwrap_or(0.0),
        set: |_, c, v| set_return_altitude(c, v),
    },
    Param {
        name: "SYS_FAILURE_EN",
        integer: true,
        doc: "whether `INJECT_FAILURE` is accepted: 0 (PX4's default) or 1",
        get: |_, c| f64::from(u8::from(c.settings.failure_injection())),
        set: |_, c, v| match super::number::whole::<u8>(v).filter(|&k| k <= 1) {
            Some(k) => {
                c.settings.failure_injection.store(k == 1, Ordering::Relaxed);
                Ok(Change::Kept)
            }
            None => Err(format!("must be 0 (failure injection disabled) or 1 (enabled) (got {v})")),
        },
    },
    Param {
        name: "GF_ACTION",
        integer: true,
        doc: "what a geofence breach does: 0 none and 1 warning (the breach event only), 2 Hold (PX4's default), 3 Return, 5 Land; 4 (flight termination) is refused",
        get: |_, c| f64::from(c.settings.fence_action_value(Flavour::Px4)),
        set: |_, c, v| set_fence_action(c, Flavour::Px4, v),
    },
    fixed!("SYS_AUTOSTART", 4001, "read-only: a generic quadrotor (QGroundControl's airframe check)"),
    fixed!("CAL_GYRO0_ID", 1, "read-only: the gyro calibrated"),
    fixed!("CAL_ACC0_ID", 1, "read-only: the accelerometer calibrated"),
    fixed!("CAL_MAG0_ID", 1, "read-only: the magnetometer calibrated"),
    fixed!("COM_RC_IN_MODE", 4, "read-only: no RC, MAVLink only (4)"),
    fixed!("RC_MAP_ROLL", 1, "read-only: roll on channel 1"),
    fixed!("RC_MAP_PITCH", 2, "read-only: pitch on channel 2"),
    fixed!("RC_MAP_YAW", 4, "read-only: yaw on channel 4"),
    fixed!("RC_MAP_THROTTLE", 3, "read-only: throttle on channel 3"),
];

/// ArduPilot's names (after [`COMMON`]).
const ARDUPILOT: [Param; 8] = [
    Param {
        name: "WPNAV_SPEED",
        integer: false,
        doc: "the cruise speed v_h, cm/s",
        get: |s, _| 100.0 * s.mission.cruise_speed,
        set: |_, _, v| mission(|r| r.cruise_speed = Some(v / 100.0)),
    },
    Param {
        name: "RTL_ALT",
        integer: false,
        doc: "Return's altitude, cm above home (0: the cruise altitude)",
        get: |_, c| 100.0 * c.settings.return_altitude().unwrap_or(0.0),
        set: |_, c, v| set_return_altitude(c, v / 100.0),
    },
    Param {
        name: "FENCE_ACTION",
        integer: true,
        doc: "what a geofence breach does: 0 report only, 1 RTL (ArduPilot's default), 2 land, 3 and 5 (SmartRTL) RTL, 4 brake (Hold)",
        get: |_, c| f64::from(c.settings.fence_action_value(Flavour::Ardupilot)),
        set: |_, c, v| set_fence_action(c, Flavour::Ardupilot, v),
    },
    fixed!("FRAME_CLASS", 1, "read-only: a quad"),
    fixed!("RCMAP_ROLL", 1, "read-only: roll on channel 1"),
    fixed!("RCMAP_PITCH", 2, "read-only: pitch on channel 2"),
    fixed!("RCMAP_THROTTLE", 3, "read-only: throttle on channel 3"),
    fixed!("RCMAP_YAW", 4, "read-only: yaw on channel 4"),
];

static TABLES: LazyLock<[Vec<&'static Param>; 2]> = LazyLock::new(|| {
    [COMMON.iter().chain(PX4.iter()).collect(), COMMON.iter().chain(ARDUPILOT.iter()).collect()]
});

/// The parameters of `flavour`, in index order.
pub fn table(flavour: Flavour) -> &'static [&'static Param] {
    &TABLES[match flavour {
        Flavour::Px4 => 0,
        Flavour::Ardupilot => 1,
    }]
}

/// Return's altitude of the chain's centre, m above the ground (`None`: the cruise altitude).
pub fn return_altitude(v: &Vehicles) -> Option<f64> {
    v.settings.return_altitude()
}

/// The index of parameter `name` in `flavour`'s table.
pub fn find(flavour: Flavour, name: &str) -> Option<usize> {
    table(flavour).iter().position(|p| p.name == name)
}

/// The value of parameter `k` in state `s`.
fn value(flavour: Flavour, k: usize, s: &State, c: &Context) -> f64 {
    (table(flavour)[k].get)(s, c)
}

/// The value a PARAM_SET carries, as the flavour encodes an INT32 (bytewise for PX4, a C cast
/// for ArduPilot) or a REAL32.
fn decoded(flavour: Flavour, param: &Param, r: &apm::PARAM_SET_DATA) -> f64 {
    let int_sent = r.param_type == apm::MavParamType::MAV_PARAM_TYPE_INT32;
    match (flavour, param.integer && int_sent) {
        (Flavour::Px4, true) => f64::from(i32::from_le_bytes(r.param_value.to_le_bytes())),
        _ => f64::from(r.param_value),
    }
}

/// Sets parameter `k` to `v`: `Err` carries the rule it broke.
async fn set_value(v: &Vehicles, k: usize, value: f64) -> Result<(), String> {
    let (flavour, handle) = (v.telemetry.flavour, &v.handle);
    let param = table(flavour)[k];
    let name = param.name;
    if !value.is_finite() {
        return Err(format!("{name}: must be finite"));
    }
    let s = handle.snapshot().to_state();
    let change = (param.set)(&s, &v.context(), value).map_err(|rule| format!("{name}: {rule}"))?;
    match change {
        Change::Sim(setting) => handle.apply(name, setting).await,
        Change::Fence => super::mission::apply_fence(v).await.map_err(|e| e.of_parameter(name)),
        Change::Kept => Ok(()),
    }
}

fn id_text(id: &::mavlink::types::CharArray<16>) -> String {
    id.to_str().unwrap_or("").trim_end_matches('\0').to_string()
}

fn param_value(flavour: Flavour, k: usize, s: &State, c: &Context) -> apm::MavMessage {
    let params = table(flavour);
    let (param, v) = (params[k], value(flavour, k, s, c));
    let (param_value, param_type) = match (param.integer, flavour) {
        (true, Flavour::Px4) => {
            (f32::from_le_bytes((v as i32).to_le_bytes()), apm::MavParamType::MAV_PARAM_TYPE_INT32)
        }
        (true, Flavour::Ardupilot) => (v as f32, apm::MavParamType::MAV_PARAM_TYPE_INT32),
        (false, _) => (v as f32, apm::MavParamType::MAV_PARAM_TYPE_REAL32),
    };
    apm::MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value,
        param_count: params.len() as u16,
        param_index: k as u16,
        param_id: param.name.into(),
        param_type,
    })
}

impl Vehicles {
    /// What the parameters read besides the state.
    fn context(&self) -> Context<'_> {
        Context { home: &self.home, settings: &self.settings }
    }

    fn param_value(&self, k: usize, s: &State) -> apm::MavMessage {
        param_value(self.telemetry.flavour, k, s, &self.context())
    }

    /// The index of the parameter named `id`, or PX4's answer to an unknown name, from each
    /// vehicle `targets` names.
    fn known(&self, asker: &Asker, targets: u8, id: &::mavlink::types::CharArray<16>) -> Option<usize> {
        let name = id_text(id);
        let k = find(self.telemetry.flavour, &name);
        if k.is_none() {
            for i in self.link.targets(targets) {
                let text = format!("[pm] unknown param: {name}");
                self.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_INFO, &text);
            }
        }
        k
    }
}

/// PARAM_REQUEST_LIST: every parameter, from each vehicle addressed, to the asker.
pub fn list(v: &Vehicles, asker: &Asker, r: &apm::PARAM_REQUEST_LIST_DATA) {
    let st = v.handle.snapshot().to_state();
    for i in v.link.targets(r.target_system) {
        for k in 0..table(v.telemetry.flavour).len() {
            v.reply(asker, i, &v.param_value(k, &st));
        }
    }
}

/// PARAM_REQUEST_READ: one parameter, by index or by name, to the asker.
pub fn read(v: &Vehicles, asker: &Asker, r: &apm::PARAM_REQUEST_READ_DATA) {
    let k = if r.param_index >= 0 {
        Some(r.param_index as usize)
    } else {
        v.known(asker, r.target_system, &r.param_id)
    };
    if let Some(k) = k.filter(|&k| k < table(v.telemetry.flavour).len()) {
        let st = v.handle.snapshot().to_state();
        for i in v.link.targets(r.target_system) {
            v.reply(asker, i, &v.param_value(k, &st));
        }
    }
}

/// Answers a PARAM_SET that may not be with the parameter's value, unchanged, from vehicle `i`.
pub fn echo(v: &Vehicles, asker: &Asker, i: usize, r: &apm::PARAM_SET_DATA) {
    if let Some(k) = find(v.telemetry.flavour, &id_text(&r.param_id)) {
        v.reply(asker, i, &v.param_value(k, &v.handle.snapshot().to_state()));
    }
}

/// PARAM_SET: sets the parameter, then announces the value now in force to every ground station
/// (the new one; or, refused, the old one, with a STATUSTEXT giving the rule to the asker).
pub async fn set(v: &Vehicles, asker: &Asker, r: &apm::PARAM_SET_DATA) {
    let vehicles = v.link.targets(r.target_system);
    if vehicles.is_empty() {
        return;
    }
    let Some(k) = v.known(asker, r.target_system, &r.param_id) else { return };
    let value = decoded(v.telemetry.flavour, table(v.telemetry.flavour)[k], r);
    let refusal = set_value(v, k, value).await.err();
    let st = v.handle.snapshot().to_state();
    for i in vehicles {
        v.announce(asker, i, &v.param_value(k, &st));
        if let Some(rule) = &refusal {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_ERROR, rule);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference table of `flavour`'s parameters, in Markdown: each one's name, type, value in
    /// the paper's scenario with the settings' defaults, and what it is.
    fn reference(flavour: Flavour) -> String {
        let (s, home, settings) =
            (crate::mavlink::tests::paper_state(), Home::default(), Settings::default());
        let c = Context { home: &home, settings: &settings };
        let mut md = String::from("| name | type | default | what |\n|---|---|---|---|\n");
        for (k, p) in table(flavour).iter().enumerate() {
            let kind = if p.integer { "INT32" } else { "REAL32" };
            // The value as it goes on the wire (REAL32 or a whole INT32).
            let v = f64::from(value(flavour, k, &s, &c) as f32);
            md += &format!("| `{}` | {kind} | {v} | {} |\n", p.name, p.doc);
        }
        md
    }

    /// The book's MAVLink reference lists every parameter of each flavour as the tables here
    /// describe them (`UPDATE_DOCS=1` writes the page's tables again).
    #[test]
    fn the_reference_page_lists_every_parameter() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/reference/mavlink.md");
        let mut page = std::fs::read_to_string(&path).expect("the MAVLink reference");
        for (flavour, name) in [(Flavour::Px4, "px4"), (Flavour::Ardupilot, "ardupilot")] {
            let (begin, end) =
                (format!("<!-- parameters {name}: begin -->\n"), format!("<!-- parameters {name}: end -->"));
            let at = page.find(&begin).map(|i| i + begin.len()).expect("the table's begin marker");
            let to = at + page[at..].find(&end).expect("the table's end marker");
            let want = reference(flavour);
            if std::env::var_os("UPDATE_DOCS").is_some() {
                page.replace_range(at..to, &want);
            } else {
                assert_eq!(
                    page[at..to],
                    want,
                    "docs/reference/mavlink.md: {name}'s parameters (UPDATE_DOCS=1)"
                );
            }
        }
        if std::env::var_os("UPDATE_DOCS").is_some() {
            std::fs::write(&path, page).expect("the page written");
        }
    }

    #[test]
    fn every_parameter_is_found_by_name_and_reads_a_finite_value() {
        let (s, home, settings) =
            (crate::mavlink::tests::paper_state(), Home::default(), Settings::default());
        let c = Context { home: &home, settings: &settings };
        for f in [Flavour::Px4, Flavour::Ardupilot] {
            for (i, p) in table(f).iter().enumerate() {
                assert_eq!(find(f, p.name), Some(i));
                assert!(p.name.len() <= 16, "{}: a MAVLink id is 16 characters at most", p.name);
                assert!(value(f, i, &s, &c).is_finite(), "{}", p.name);
            }
            assert_eq!(find(f, "NO_SUCH_PARAM"), None);
        }
        assert_eq!(find(Flavour::Ardupilot, "MPC_XY_CRUISE"), None, "PX4's names under PX4 only");
        let k = find(Flavour::Px4, "MPC_XY_CRUISE").expect("PX4's cruise speed");
        assert_eq!(value(Flavour::Px4, k, &s, &c), s.mission.cruise_speed);
        let k = find(Flavour::Px4, "MIS_TAKEOFF_ALT").expect("PX4's takeoff altitude");
        assert_eq!(value(Flavour::Px4, k, &s, &c), s.mission.altitude, "the cruise altitude, MIS_ALT");
        let k = find(Flavour::Ardupilot, "WPNAV_SPEED").unwrap();
        assert_eq!(value(Flavour::Ardupilot, k, &s, &c), 100.0 * s.mission.cruise_speed, "cm/s");
        let k = find(Flavour::Px4, "MIS_SPEED").unwrap();
        let apm::MavMessage::PARAM_VALUE(v) = param_value(Flavour::Px4, k, &s, &c) else {
            panic!("PARAM_VALUE")
        };
        assert_eq!((usize::from(v.param_index), usize::from(v.param_count)), (k, table(Flavour::Px4).len()));
    }

    #[test]
    fn integers_are_bytewise_for_px4_and_cast_for_ardupilot() {
        let (s, home, settings) =
            (crate::mavlink::tests::paper_state(), Home::default(), Settings::default());
        let c = Context { home: &home, settings: &settings };
        let k = find(Flavour::Px4, "SYS_AUTOSTART").unwrap();
        let apm::MavMessage::PARAM_VALUE(v) = param_value(Flavour::Px4, k, &s, &c) else { panic!() };
        assert_eq!(v.param_type, apm::MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(i32::from_le_bytes(v.param_value.to_le_bytes()), 4001);
        let k = find(Flavour::Ardupilot, "FRAME_CLASS").unwrap();
        let apm::MavMessage::PARAM_VALUE(v) = param_value(Flavour::Ardupilot, k, &s, &c) else { panic!() };
        assert_eq!(v.param_value, 1.0);
        let set = apm::PARAM_SET_DATA {
            param_value: f32::from_le_bytes(1i32.to_le_bytes()),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_INT32,
            ..Default::default()
        };
        let failure = table(Flavour::Px4)[find(Flavour::Px4, "SYS_FAILURE_EN").unwrap()];
        assert_eq!(decoded(Flavour::Px4, failure, &set), 1.0);
        assert!((failure.set)(&s, &c, 1.0).is_ok() && settings.failure_injection());
        assert!((failure.set)(&s, &c, 2.0).is_err());
    }

    #[test]
    fn a_wind_towards_the_heading_comes_from_behind() {
        assert_eq!(wind_from(0.0, 0.0), 180.0, "blowing north along a northbound chain: from the south");
        assert_eq!(wind_from(180.0, 90.0), 90.0);
    }
}
