//! Injected faults: their validation, their schedule (each begins at `at` and ends at `until` or
//! when cleared), and their combined effect on the actuators, the loads, the sensors and the data
//! link ([`Effects`]). Pure: the simulation asks for the effects at the start of each step and
//! applies them; the server's MAVLink link reads the link effects from the state.
//!
//! Several faults on the same thing combine: thrust and gain scales multiply, lags take the
//! longest, biases and latencies add, loss rates compound (1 − Π(1 − p)).

use mluas_protocol::disturbance::{Fault, FaultKind, FaultPhase, FaultRecord};

use crate::geometry::Point;
use crate::rule::Range;

pub use mluas_protocol::disturbance::LinkDirection;

/// Most faults a run keeps (pending, active and the latest cleared); a new fault replaces the
/// oldest cleared one, and is refused when all are pending or active.
pub const MAX_FAULTS: usize = 16;

/// A fault that breaks a rule: the field (`faults[0].mav`, `at`, ...) and the rule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {rule}")]
pub struct FaultError {
    /// The field.
    pub field: String,
    /// The rule it broke.
    pub rule: String,
}

fn bad(prefix: &str, field: &str, rule: String) -> FaultError {
    let field = if prefix.is_empty() { field.to_string() } else { format!("{prefix}.{field}") };
    FaultError { field, rule }
}

/// Checks `f`, naming its fields under `prefix` (`faults[2]`, or `""` for a live request).
pub fn validate(f: &Fault, prefix: &str) -> Result<(), FaultError> {
    let within = |field: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
        let range = if open_lo { Range::above(lo, hi, "") } else { Range::closed(lo, hi, "") };
        range.check(v).map(|_| ()).map_err(|rule| bad(prefix, field, rule))
    };
    let index = |field: &str, v: u8, n: u8| {
        if (1..=n).contains(&v) {
            Ok(())
        } else {
            Err(bad(prefix, field, format!("must be 1 to {n} (got {v})")))
        }
    };
    if let Some(at) = f.at {
        within("at", at, 0.0, 1e6, false)?;
    }
    if let Some(until) = f.until {
        within("until", until, 0.0, 1e6, false)?;
        if until <= f.at.unwrap_or(0.0) {
            return Err(bad(prefix, "until", format!("must be after `at` (got {until})")));
        }
    }
    match f.kind {
        FaultKind::Motor { mav, thrust_scale } => {
            index("mav", mav, 4)?;
            within("thrust_scale", thrust_scale, 0.0, 1.0, false)
        }
        FaultKind::MotorStuck { mav } => index("mav", mav, 4),
        FaultKind::MotorLag { mav, time_constant } => {
            index("mav", mav, 4)?;
            within("time_constant", time_constant, 0.0, 10.0, true)
        }
        FaultKind::Attitude { mav, gain_scale } => {
            index("mav", mav, 4)?;
            within("gain_scale", gain_scale, 0.0, 1.0, false)
        }
        FaultKind::ObjectMass { hook, mass_scale } => {
            index("hook", hook, 3)?;
            within("mass_scale", mass_scale, 0.0, 10.0, true)
        }
        FaultKind::Release { hook } => index("hook", hook, 3),
        FaultKind::PositionBias { x, z } => {
            within("x", x, -10.0, 10.0, false)?;
            within("z", z, -10.0, 10.0, false)
        }
        FaultKind::PositionDropout {} | FaultKind::LinkDown {} => Ok(()),
        FaultKind::LinkLoss { rate, .. } => within("rate", rate, 0.0, 1.0, false),
        FaultKind::LinkLatency { latency, .. } => within("latency", latency, 0.0, 5.0, false),
    }
}

/// What the data link suffers now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkEffects {
    /// No frame passes either way.
    pub down: bool,
    /// Fraction of frames lost, [downlink, uplink].
    pub loss: [f64; 2],
    /// Added latency, s, [downlink, uplink].
    pub latency: [f64; 2],
}

impl LinkEffects {
    /// Whether the link is perfect.
    pub fn is_clear(&self) -> bool {
        *self == Self::default()
    }
}

/// The combined effect of the active faults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effects {
    /// k_i: the share of its asked thrust MAV i delivers.
    pub thrust_scale: [f64; 4],
    /// Whether MAV i's thrust is stuck where it was.
    pub thrust_stuck: [bool; 4],
    /// τ_i: MAV i's added motor lag, s (0: none).
    pub motor_lag: [f64; 4],
    /// Scale on MAV i's attitude gains.
    pub attitude_gain: [f64; 4],
    /// Scale on hook j's object mass.
    pub mass_scale: [f64; 3],
    /// Bias on the measured (x, z), m.
    pub position_bias: Point,
    /// Whether the position measurement is held.
    pub position_dropout: bool,
    /// The data link.
    pub link: LinkEffects,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            thrust_scale: [1.0; 4],
            thrust_stuck: [false; 4],
            motor_lag: [0.0; 4],
            attitude_gain: [1.0; 4],
            mass_scale: [1.0; 3],
            position_bias: Point::zeros(),
            position_dropout: false,
            link: LinkEffects::default(),
        }
    }
}

impl Effects {
    /// The thrust each motor delivers this step of `dt`: the allocation's `asked`, scaled by its
    /// thrust loss, held where it was (`last`) while stuck, through its added lag
    /// f ← f + (1 − e^(−dt/τ))(target − f). On the first step `last` is taken to be the target.
    #[inline]
    pub fn delivered_thrust(&self, last: &[f64; 4], asked: &[f64; 4], dt: f64, first: bool) -> [f64; 4] {
        core::array::from_fn(|i| {
            let target = asked[i] * self.thrust_scale[i];
            if first {
                return target;
            }
            if self.thrust_stuck[i] {
                return last[i];
            }
            let tau = self.motor_lag[i];
            if tau > 0.0 { last[i] + (1.0 - (-dt / tau).exp()) * (target - last[i]) } else { target }
        })
    }

    fn add(&mut self, kind: &FaultKind) {
        let m = |i: u8| usize::from(i - 1);
        match *kind {
            FaultKind::Motor { mav, thrust_scale } => self.thrust_scale[m(mav)] *= thrust_scale,
            FaultKind::MotorStuck { mav } => self.thrust_stuck[m(mav)] = true,
            FaultKind::MotorLag { mav, time_constant } => {
                self.motor_lag[m(mav)] = self.motor_lag[m(mav)].max(time_constant);
            }
            FaultKind::Attitude { mav, gain_scale } => self.attitude_gain[m(mav)] *= gain_scale,
            FaultKind::ObjectMass { hook, mass_scale } => self.mass_scale[m(hook)] *= mass_scale,
            FaultKind::Release { .. } => {}
            FaultKind::PositionBias { x, z } => self.position_bias += Point::new(x, z),
            FaultKind::PositionDropout {} => self.position_dropout = true,
            FaultKind::LinkLoss { direction, rate } => {
                for (k, on) in [direction.downlink(), direction.uplink()].into_iter().enumerate() {
                    if on {
                        self.link.loss[k] = 1.0 - (1.0 - self.link.loss[k]) * (1.0 - rate);
                    }
                }
            }
            FaultKind::LinkLatency { direction, latency } => {
                for (k, on) in [direction.downlink(), direction.uplink()].into_iter().enumerate() {
                    if on {
                        self.link.latency[k] += latency;
                    }
                }
            }
            FaultKind::LinkDown {} => self.link.down = true,
        }
    }
}

/// The combined effect of the active faults among `records` (a service reads the link's from the
/// published state this way).
pub fn effects_of(records: &[FaultRecord]) -> Effects {
    let mut e = Effects::default();
    for r in records.iter().filter(|r| r.phase == FaultPhase::Active) {
        e.add(&r.fault.kind);
    }
    e
}

/// The faults of a run and their schedule.
#[derive(Debug, Clone)]
pub struct Faults {
    records: Vec<FaultRecord>,
    next_id: u32,
    effects: Effects,
    releases: [bool; 3],
}

impl Faults {
    /// The faults of a config (validated, named `faults[i]`; an absent `at` is 0).
    pub fn new(list: &[Fault]) -> Result<Self, FaultError> {
        if list.len() > MAX_FAULTS {
            return Err(bad("", "faults", format!("at most {MAX_FAULTS} (got {})", list.len())));
        }
        let mut faults = Self {
            records: Vec::with_capacity(MAX_FAULTS),
            next_id: 1,
            effects: Effects::default(),
            releases: [false; 3],
        };
        for (i, f) in list.iter().enumerate() {
            validate(f, &format!("faults[{i}]"))?;
            faults.push(Fault { at: Some(f.at.unwrap_or(0.0)), ..*f });
        }
        Ok(faults)
    }

    fn push(&mut self, fault: Fault) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.records.push(FaultRecord { id, fault, phase: FaultPhase::Pending });
        id
    }

    /// Every fault kept, in the order they were added.
    pub fn records(&self) -> &[FaultRecord] {
        &self.records
    }

    /// What the active faults do.
    pub fn effects(&self) -> &Effects {
        &self.effects
    }

    /// How many faults are acting.
    pub fn active(&self) -> usize {
        self.records.iter().filter(|r| r.phase == FaultPhase::Active).count()
    }

    /// Adds `fault` at sim time `now` (an absent `at` is now; an `at` before now is refused); it
    /// begins at the first step at or after its `at`. Its number, or the rule it broke.
    pub fn add(&mut self, fault: Fault, now: f64) -> Result<u32, FaultError> {
        validate(&fault, "")?;
        // A time already past acts now, as PX4's and ArduPilot's failure injection do.
        let at = fault.at.map_or(now, |at| at.max(now));
        if fault.until.is_some_and(|u| u <= at) {
            return Err(bad("", "until", format!("must be after the fault begins at {at:.3} s")));
        }
        if self.records.len() == MAX_FAULTS {
            let Some(k) = self.records.iter().position(|r| r.phase == FaultPhase::Cleared) else {
                return Err(bad(
                    "",
                    "faults",
                    format!("at most {MAX_FAULTS} faults pending or active: clear one first"),
                ));
            };
            self.records.remove(k);
        }
        Ok(self.push(Fault { at: Some(at), ..fault }))
    }

    /// Clears the faults `which` picks at sim time `now`: an active one ends at the next step (with
    /// its event), a pending one never begins. How many were pending or active.
    pub fn clear(&mut self, now: f64, which: impl Fn(&FaultRecord) -> bool) -> usize {
        let mut n = 0;
        for r in self.records.iter_mut().filter(|r| r.phase != FaultPhase::Cleared && which(r)) {
            n += 1;
            match r.phase {
                FaultPhase::Pending => r.phase = FaultPhase::Cleared,
                _ => r.fault.until = Some(r.fault.until.map_or(now, |u| u.min(now))),
            }
        }
        n
    }

    /// Hooks whose release began since the last call.
    pub fn take_releases(&mut self) -> [bool; 3] {
        std::mem::take(&mut self.releases)
    }

    /// Begins and ends the faults due at the step starting at `t` (a fault is due from half a step
    /// `dt` before its time, so that `at = 55.0` acts from the step at 55 s however it rounds),
    /// reporting each change as an event. Whether anything changed.
    pub fn update(&mut self, t: f64, dt: f64, on_event: &mut dyn FnMut(mluas_protocol::Event)) -> bool {
        let due = |time: f64| t >= time - 0.5 * dt;
        let mut changed = false;
        for r in &mut self.records {
            let (at, until) = (r.fault.at.unwrap_or(0.0), r.fault.until);
            if r.phase == FaultPhase::Pending && due(at) {
                r.phase = FaultPhase::Active;
                changed = true;
                on_event(mluas_protocol::Event::FaultInjected { t, id: r.id, fault: r.fault });
                if let FaultKind::Release { hook } = r.fault.kind {
                    self.releases[usize::from(hook - 1)] = true;
                    r.phase = FaultPhase::Cleared;
                    continue;
                }
            }
            if r.phase == FaultPhase::Active && until.is_some_and(due) {
                r.phase = FaultPhase::Cleared;
                changed = true;
                on_event(mluas_protocol::Event::FaultCleared { t, id: r.id, fault: r.fault });
            }
        }
        if changed {
            self.effects = effects_of(&self.records);
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motor(mav: u8, k: f64, at: f64, until: Option<f64>) -> Fault {
        Fault { at: Some(at), until, kind: FaultKind::Motor { mav, thrust_scale: k } }
    }

    #[test]
    fn motors_deliver_their_share_hold_when_stuck_and_lag() {
        let mut e = Effects::default();
        e.thrust_scale[0] = 0.5;
        e.thrust_stuck[1] = true;
        e.motor_lag[2] = 0.1;
        let (last, asked) = ([1.0; 4], [3.0; 4]);
        assert_eq!(
            e.delivered_thrust(&last, &asked, 1e-3, true),
            [1.5, 3.0, 3.0, 3.0],
            "the first step: targets"
        );
        let f = e.delivered_thrust(&last, &asked, 1e-3, false);
        assert_eq!((f[0], f[1], f[3]), (1.5, 1.0, 3.0));
        let lagged = 1.0 + (1.0 - (-0.01f64).exp()) * 2.0;
        assert!((f[2] - lagged).abs() < 1e-15, "one step of the lag: {}", f[2]);
    }

    #[test]
    fn faults_begin_and_end_on_time_and_combine() {
        let mut f = Faults::new(&[motor(4, 0.5, 1.0, Some(2.0)), motor(4, 0.5, 1.5, None)]).unwrap();
        let mut events = Vec::new();
        let dt = 1e-3;
        for n in 0..3000u32 {
            f.update(f64::from(n) * dt, dt, &mut |e| events.push((n, e.kind())));
            let expected = match n {
                999 => 1.0,
                1000 | 2500 => 0.5,
                1600 => 0.25,
                _ => continue,
            };
            assert_eq!(f.effects().thrust_scale[3], expected, "step {n}");
        }
        assert_eq!(events, [(1000, "fault_injected"), (1500, "fault_injected"), (2000, "fault_cleared")]);
        assert_eq!(f.clear(3.0, |r| r.id == 2), 1);
        f.update(3.0, dt, &mut |e| events.push((3000, e.kind())));
        assert_eq!(events.last(), Some(&(3000, "fault_cleared")));
        assert_eq!(*f.effects(), Effects::default());
    }

    #[test]
    fn bad_faults_are_named_and_the_list_is_bounded() {
        let e = Faults::new(&[motor(1, 0.5, 0.0, None), motor(5, 0.5, 0.0, None)]).unwrap_err();
        assert_eq!(e.to_string(), "faults[1].mav: must be 1 to 4 (got 5)");
        let e = Faults::new(&[motor(1, 1.5, 0.0, None)]).unwrap_err();
        assert_eq!(e.field, "faults[0].thrust_scale");
        let e = Faults::new(&[motor(1, 0.5, 3.0, Some(2.0))]).unwrap_err();
        assert_eq!(e.field, "faults[0].until");
        let mut late = Faults::new(&[]).unwrap();
        let id = late.add(motor(1, 0.5, 1.0, None), 2.0).unwrap();
        assert_eq!(late.records()[0].fault.at, Some(2.0), "a time already past acts now (fault {id})");
        assert_eq!(late.add(motor(1, 0.5, 1.0, Some(1.5)), 2.0).unwrap_err().field, "until");
        let mut f = Faults::new(&[]).unwrap();
        let nan = Fault {
            at: None,
            until: None,
            kind: FaultKind::LinkLoss { direction: LinkDirection::Both, rate: f64::NAN },
        };
        assert_eq!(f.add(nan, 0.0).unwrap_err().field, "rate");
        for _ in 0..MAX_FAULTS {
            f.add(motor(1, 0.9, 5.0, None), 0.0).unwrap();
        }
        assert!(f.add(motor(1, 0.9, 5.0, None), 0.0).unwrap_err().rule.contains("clear one first"));
        f.clear(0.0, |r| r.id == 3);
        assert_eq!(f.add(motor(1, 0.9, 5.0, None), 0.0).unwrap(), 17, "replaces the cleared one");
        assert_eq!(f.records().len(), MAX_FAULTS);
    }

    #[test]
    fn a_release_is_one_off_and_link_faults_compound() {
        let list = [
            Fault { at: Some(0.0), until: None, kind: FaultKind::Release { hook: 2 } },
            Fault {
                at: Some(0.0),
                until: None,
                kind: FaultKind::LinkLoss { direction: LinkDirection::Both, rate: 0.5 },
            },
            Fault {
                at: Some(0.0),
                until: None,
                kind: FaultKind::LinkLoss { direction: LinkDirection::Downlink, rate: 0.5 },
            },
        ];
        let mut f = Faults::new(&list).unwrap();
        f.update(0.0, 1e-3, &mut |_| {});
        assert_eq!(f.take_releases(), [false, true, false]);
        assert_eq!(f.take_releases(), [false; 3]);
        assert_eq!(f.records()[0].phase, FaultPhase::Cleared);
        assert_eq!(f.effects().link.loss, [0.75, 0.5]);
        assert_eq!(f.active(), 2);
    }

    #[test]
    fn the_wire_form_is_flat_and_strict() {
        let f: Fault =
            serde_json::from_str(r#"{"at": 55, "until": 70, "kind": "motor", "mav": 4, "thrust_scale": 0}"#)
                .unwrap();
        assert_eq!(f, motor(4, 0.0, 55.0, Some(70.0)));
        let f: Fault = serde_json::from_str(r#"{"kind": "position_dropout", "until": 3}"#).unwrap();
        assert_eq!(f.kind, FaultKind::PositionDropout {});
        assert!(serde_json::from_str::<Fault>(r#"{"kind": "motor", "mav": 4, "thrust_scal": 0}"#).is_err());
        assert!(serde_json::from_str::<Fault>(r#"{"kind": "position_dropout", "x": 1}"#).is_err());
        // Not a variant's index, as serde would take for an internally tagged enum.
        let e = serde_json::from_str::<Fault>(r#"{"kind": 0, "mav": 1, "thrust_scale": 0}"#).unwrap_err();
        assert!(e.to_string().starts_with("kind: must be the name"), "{e}");
        let f: Fault = toml::from_str("kind = \"motor\"\nmav = 2\nthrust_scale = 0.5\nat = 3\n").unwrap();
        assert_eq!(f, motor(2, 0.5, 3.0, None), "TOML's integers and floats alike");
    }
}
