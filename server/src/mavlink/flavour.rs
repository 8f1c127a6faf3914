//! How the four vehicles declare themselves and their flight modes, so that every ground station
//! shows the same mode names and the same mode commands work. One setting (`mavlink.flavour`)
//! chooses together the autopilot type in the HEARTBEAT, the `custom_mode` encoding, the decoding
//! of DO_SET_MODE and SET_MODE, and the AVAILABLE_MODES / CURRENT_MODE answers (MAVLink standard
//! modes, which QGroundControl asks for on connect):
//!
//! | flavour | autopilot | Mission | Hold | Land | Return | Offboard | read by |
//! |---|---|---|---|---|---|---|---|
//! | `px4` (default) | PX4 (12) | AUTO.MISSION (main 4, sub 4) | AUTO.LOITER (4, 3) | AUTO.LAND (4, 6) | AUTO.RTL (4, 5) | OFFBOARD (main 6) | MAVSDK, QGroundControl's PX4 plugin, pymavlink and MAVProxy (`mode_string_v10`) |
//! | `ardupilot` | ARDUPILOTMEGA (3) | AUTO (3) | BRAKE (17); LOITER (5) and POSHOLD (16) are taken as Hold | LAND (9) | RTL (6), SMART_RTL (21) | GUIDED (4) | the same clients with their ArduCopter tables |
//!
//! PX4 packs its modes as `main << 16 | sub << 24` (`px4_custom_mode.h`); DO_SET_MODE carries them
//! as param 2 (main) and 3 (sub). ArduPilot's are plain numbers, DO_SET_MODE param 2.
//!
//! The chain's run maps to five modes: running (or in the lockstep failsafe) is Mission while the
//! swoop's reference is flown, Hold while a goto flies or holds (DO_REPOSITION, as PX4's Hold),
//! Return and Land while those manoeuvres fly, Offboard while setpoints are followed
//! ([`super::offboard`]); paused is Hold; ended is Land. A ground station may
//! ask for each: Mission resumes, Hold pauses, Land and Return fly those manoeuvres
//! ([`crate::realtime::Command::Manoeuvre`]; refused with the rule in the swoop) and resume.

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::Phase;
use mluas_protocol::state::{RunMode, State};

pub use crate::config::Flavour;

/// The chain's flight modes, as every flavour names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Flying the mission (the run under way).
    Mission,
    /// Holding: the run paused, the chain frozen where it is.
    Hold,
    /// Landing where the chain is, or the run has ended.
    Land,
    /// Flying back over the start, to land there.
    Return,
    /// Following a companion computer's setpoints (PX4's Offboard, ArduPilot's Guided).
    Offboard,
}

/// The modes offered in AVAILABLE_MODES, in index order (1-based on the wire): the standard mode
/// each is, and whether a ground station may select it.
pub const AVAILABLE: [(Mode, apm::MavStandardMode, bool); 5] = [
    (Mode::Mission, apm::MavStandardMode::MAV_STANDARD_MODE_MISSION, true),
    (Mode::Hold, apm::MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD, true),
    (Mode::Land, apm::MavStandardMode::MAV_STANDARD_MODE_LAND, true),
    (Mode::Return, apm::MavStandardMode::MAV_STANDARD_MODE_SAFE_RECOVERY, true),
    // No standard mode is offboard control (PX4 lists its Offboard so too).
    (Mode::Offboard, apm::MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD, true),
];

impl Mode {
    /// The mode of a run in state `s`.
    pub fn of(s: &State) -> Self {
        match (s.mode, s.phase) {
            (RunMode::Paused, _) | (RunMode::Running | RunMode::Failsafe, Phase::Reposition) => Self::Hold,
            (RunMode::Ended, _) | (RunMode::Running | RunMode::Failsafe, Phase::Land) => Self::Land,
            (RunMode::Running | RunMode::Failsafe, Phase::Return) => Self::Return,
            (RunMode::Running | RunMode::Failsafe, Phase::Offboard) => Self::Offboard,
            (RunMode::Running | RunMode::Failsafe, _) => Self::Mission,
        }
    }

    /// The name ground stations show (MAVSDK's and QGroundControl's).
    pub fn name(self) -> &'static str {
        match self {
            Self::Mission => "Mission",
            Self::Hold => "Hold",
            Self::Land => "Land",
            Self::Return => "Return",
            Self::Offboard => "Offboard",
        }
    }
}

/// What a mode request asks the chain to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Intent {
    /// Resume the run (Mission).
    Resume,
    /// Pause it (Hold).
    Pause,
    /// Nothing to do: the run has ended and Land was asked for.
    AlreadyThere,
    /// Land where the chain is.
    Land,
    /// Return over the start and land.
    Return,
    /// Follow the offboard setpoints.
    Offboard,
    /// Refused, with the reason for the STATUSTEXT.
    Refuse(String),
}

const PX4_AUTO: u32 = 4;
const PX4_OFFBOARD: u32 = 6;
const PX4_SUB_LOITER: u32 = 3;
const PX4_SUB_MISSION: u32 = 4;
const PX4_SUB_RTL: u32 = 5;
const PX4_SUB_LAND: u32 = 6;

mod copter {
    pub const AUTO: u32 = 3;
    pub const GUIDED: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const RTL: u32 = 6;
    pub const LAND: u32 = 9;
    pub const POSHOLD: u32 = 16;
    pub const BRAKE: u32 = 17;
    pub const SMART_RTL: u32 = 21;
}

fn px4(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

impl Flavour {
    /// The HEARTBEAT's autopilot type.
    pub fn autopilot(self) -> apm::MavAutopilot {
        match self {
            Self::Px4 => apm::MavAutopilot::MAV_AUTOPILOT_PX4,
            Self::Ardupilot => apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        }
    }

    /// The `custom_mode` of `mode`.
    pub fn custom_mode(self, mode: Mode) -> u32 {
        match (self, mode) {
            (Self::Px4, Mode::Mission) => px4(PX4_AUTO, PX4_SUB_MISSION),
            (Self::Px4, Mode::Hold) => px4(PX4_AUTO, PX4_SUB_LOITER),
            (Self::Px4, Mode::Land) => px4(PX4_AUTO, PX4_SUB_LAND),
            (Self::Px4, Mode::Return) => px4(PX4_AUTO, PX4_SUB_RTL),
            (Self::Px4, Mode::Offboard) => px4(PX4_OFFBOARD, 0),
            (Self::Ardupilot, Mode::Mission) => copter::AUTO,
            (Self::Ardupilot, Mode::Hold) => copter::BRAKE,
            (Self::Ardupilot, Mode::Land) => copter::LAND,
            (Self::Ardupilot, Mode::Return) => copter::RTL,
            (Self::Ardupilot, Mode::Offboard) => copter::GUIDED,
        }
    }

    /// The mode a `custom_mode` names, if it is one of the chain's.
    pub fn decode(self, custom: u32) -> Option<Mode> {
        match self {
            Self::Px4 => match ((custom >> 16) & 0xff, custom >> 24) {
                (PX4_AUTO, PX4_SUB_MISSION) => Some(Mode::Mission),
                (PX4_AUTO, PX4_SUB_LOITER) => Some(Mode::Hold),
                (PX4_AUTO, PX4_SUB_LAND) => Some(Mode::Land),
                (PX4_AUTO, PX4_SUB_RTL) => Some(Mode::Return),
                (PX4_OFFBOARD, _) => Some(Mode::Offboard),
                _ => None,
            },
            Self::Ardupilot => match custom {
                copter::AUTO => Some(Mode::Mission),
                copter::BRAKE | copter::LOITER | copter::POSHOLD => Some(Mode::Hold),
                copter::LAND => Some(Mode::Land),
                copter::RTL | copter::SMART_RTL => Some(Mode::Return),
                copter::GUIDED => Some(Mode::Offboard),
                _ => None,
            },
        }
    }

    /// The `custom_mode` a DO_SET_MODE asks for (param 2, and for PX4 param 3 the sub-mode);
    /// `None` if the parameters are not whole numbers in range.
    pub fn commanded(self, p2: f64, p3: f64) -> Option<u32> {
        let whole = |v: f64| super::number::whole::<u8>(v);
        match self {
            Self::Px4 => Some(px4(u32::from(whole(p2)?), u32::from(whole(p3).unwrap_or(0)))),
            Self::Ardupilot => super::number::whole::<u32>(p2),
        }
    }

    /// What asking for `custom` means for a run in state `s`.
    pub fn intent(self, custom: u32, s: &State) -> Intent {
        match self.decode(custom) {
            Some(Mode::Mission) => Intent::Resume,
            Some(Mode::Hold) => Intent::Pause,
            Some(Mode::Land) if s.mode == RunMode::Ended => Intent::AlreadyThere,
            Some(Mode::Land) => Intent::Land,
            Some(Mode::Return) => Intent::Return,
            Some(Mode::Offboard) => Intent::Offboard,
            None => Intent::Refuse(format!(
                "mode {custom:#x} refused: the chain's modes are Mission, Hold, Land, Return and Offboard"
            )),
        }
    }

    /// AVAILABLE_MODES for index `k` (1-based), if there is one.
    pub fn available_mode(self, k: usize) -> Option<apm::MavMessage> {
        let &(mode, standard, selectable) = AVAILABLE.get(k.checked_sub(1)?)?;
        let properties = if selectable {
            apm::MavModeProperty::empty()
        } else {
            apm::MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
        };
        Some(apm::MavMessage::AVAILABLE_MODES(apm::AVAILABLE_MODES_DATA {
            custom_mode: self.custom_mode(mode),
            properties,
            number_modes: AVAILABLE.len() as u8,
            mode_index: k as u8,
            standard_mode: standard,
            mode_name: mode.name().into(),
        }))
    }

    /// CURRENT_MODE of a run in state `s`.
    pub fn current_mode(self, s: &State) -> apm::MavMessage {
        let mode = Mode::of(s);
        let standard = AVAILABLE.iter().find(|(m, _, _)| *m == mode).map(|&(_, st, _)| st);
        let custom = self.custom_mode(mode);
        apm::MavMessage::CURRENT_MODE(apm::CURRENT_MODE_DATA {
            custom_mode: custom,
            intended_custom_mode: custom,
            standard_mode: standard.unwrap_or(apm::MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_flavour_decodes_what_it_encodes() {
        for f in [Flavour::Px4, Flavour::Ardupilot] {
            for m in [Mode::Mission, Mode::Hold, Mode::Land, Mode::Return, Mode::Offboard] {
                assert_eq!(f.decode(f.custom_mode(m)), Some(m), "{f:?} {m:?}");
            }
        }
        // MAVSDK's hold(): DO_SET_MODE(129, 4, 3), PX4's AUTO.LOITER.
        assert_eq!(Flavour::Px4.commanded(4.0, 3.0).and_then(|c| Flavour::Px4.decode(c)), Some(Mode::Hold));
        // ArduCopter LOITER asks for Hold too; PX4's POSCTL (main 3) is none of the chain's.
        assert_eq!(
            Flavour::Ardupilot.commanded(5.0, f64::NAN).and_then(|c| Flavour::Ardupilot.decode(c)),
            Some(Mode::Hold)
        );
        assert_eq!(Flavour::Px4.commanded(3.0, 0.0).and_then(|c| Flavour::Px4.decode(c)), None);
        assert_eq!(Flavour::Px4.commanded(f64::NAN, 0.0), None);
        assert_eq!(Flavour::Px4.commanded(300.0, 0.0), None);
        assert_eq!(Flavour::Px4.custom_mode(Mode::Mission), 0x0404_0000);
    }

    #[test]
    fn available_modes_are_numbered_from_one() {
        let f = Flavour::Px4;
        assert!(f.available_mode(0).is_none() && f.available_mode(AVAILABLE.len() + 1).is_none());
        let Some(apm::MavMessage::AVAILABLE_MODES(m)) = f.available_mode(2) else { panic!() };
        assert_eq!((m.mode_index, m.number_modes, m.custom_mode), (2, 5, f.custom_mode(Mode::Hold)));
    }
}
