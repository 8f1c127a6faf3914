//! MAV_CMD_INJECT_FAILURE (420), as PX4's failure injection takes it and MAVSDK's `failure`
//! plugin sends it: param 1 the failure unit, param 2 the failure type, param 3 the instance (the
//! MAV, 1–4; 0 for all). Each maps onto a fault of the run ([`mluas_protocol::FaultKind`]) that
//! acts until a `FAILURE_TYPE_OK` of the same unit clears it; what does not map is UNSUPPORTED.
//! Unlike PX4 no `SYS_FAILURE_EN` is needed: a simulator is where failures are injected.
//!
//! | unit | OFF | STUCK | WRONG | SLOW | DELAYED | INTERMITTENT |
//! |---|---|---|---|---|---|---|
//! | `SYSTEM_MOTOR`, `SYSTEM_ESC` | thrust 0 | thrust stuck | thrust × 0.5 | lag τ = 0.5 s | — | — |
//! | `SENSOR_GPS` | position dropout | position dropout | position bias 2 m on x | — | — | — |
//! | `SYSTEM_MAVLINK_SIGNAL` | link down | — | — | — | latency 1 s | 50 % loss |

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::disturbance::{Fault, FaultKind, LinkDirection};

use super::number::whole;
use crate::realtime::{Command, FaultFilter, Handle, RequestError};

/// What an INJECT_FAILURE asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Injection {
    /// Add these faults (one per MAV addressed).
    Inject(Vec<FaultKind>),
    /// Clear what this filter picks.
    Clear(FaultFilter),
}

/// Why an INJECT_FAILURE cannot be done.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unmapped {
    /// A unit or type this simulator has no counterpart for.
    Unsupported,
    /// A parameter out of its range, with the rule.
    Denied(String),
}

/// The faults or the clearing of params `p` (unit, type, instance).
pub fn injection(p: &[f64; 7]) -> Result<Injection, Unmapped> {
    use apm::FailureType as T;
    use apm::FailureUnit as U;
    let unit =
        whole::<u32>(p[0]).ok_or(Unmapped::Denied("param 1 (failure unit) must be a whole number".into()))?;
    let kind =
        whole::<u32>(p[1]).ok_or(Unmapped::Denied("param 2 (failure type) must be a whole number".into()))?;
    let instance = whole::<u8>(p[2])
        .filter(|&i| i <= 4)
        .ok_or(Unmapped::Denied("param 3 (instance) must be 0 (all) or a MAV 1 to 4".into()))?;
    let mavs: Vec<u8> = if instance == 0 { (1..=4).collect() } else { vec![instance] };
    let (ok, off, stuck, wrong, slow, delayed, intermittent) = (
        T::FAILURE_TYPE_OK as u32,
        T::FAILURE_TYPE_OFF as u32,
        T::FAILURE_TYPE_STUCK as u32,
        T::FAILURE_TYPE_WRONG as u32,
        T::FAILURE_TYPE_SLOW as u32,
        T::FAILURE_TYPE_DELAYED as u32,
        T::FAILURE_TYPE_INTERMITTENT as u32,
    );
    let each = |f: fn(u8) -> FaultKind| Ok(Injection::Inject(mavs.iter().map(|&m| f(m)).collect()));
    let one = |k: FaultKind| Ok(Injection::Inject(vec![k]));
    let both = LinkDirection::Both;
    match unit {
        u if u == U::FAILURE_UNIT_SYSTEM_MOTOR as u32 || u == U::FAILURE_UNIT_SYSTEM_ESC as u32 => match kind
        {
            k if k == ok => Ok(Injection::Clear(FaultFilter::Mav((instance != 0).then_some(instance)))),
            k if k == off => each(|mav| FaultKind::Motor { mav, thrust_scale: 0.0 }),
            k if k == stuck => each(|mav| FaultKind::MotorStuck { mav }),
            k if k == wrong => each(|mav| FaultKind::Motor { mav, thrust_scale: 0.5 }),
            k if k == slow => each(|mav| FaultKind::MotorLag { mav, time_constant: 0.5 }),
            _ => Err(Unmapped::Unsupported),
        },
        u if u == U::FAILURE_UNIT_SENSOR_GPS as u32 => match kind {
            k if k == ok => Ok(Injection::Clear(FaultFilter::Position)),
            k if k == off || k == stuck => one(FaultKind::PositionDropout {}),
            k if k == wrong => one(FaultKind::PositionBias { x: 2.0, z: 0.0 }),
            _ => Err(Unmapped::Unsupported),
        },
        u if u == U::FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL as u32 => match kind {
            k if k == ok => Ok(Injection::Clear(FaultFilter::Link)),
            k if k == off => one(FaultKind::LinkDown {}),
            k if k == delayed => one(FaultKind::LinkLatency { direction: both, latency: 1.0 }),
            k if k == intermittent => one(FaultKind::LinkLoss { direction: both, rate: 0.5 }),
            _ => Err(Unmapped::Unsupported),
        },
        _ => Err(Unmapped::Unsupported),
    }
}

/// Carries out `injection` on the loop: the faults begin at the next step.
pub async fn apply(handle: &Handle, injection: Injection) -> Result<(), RequestError> {
    match injection {
        Injection::Inject(kinds) => {
            for kind in kinds {
                let fault = Fault { at: None, until: None, kind };
                handle.request(|r| Command::InjectFault(fault, r)).await?;
            }
        }
        Injection::Clear(filter) => {
            handle.request(|r| Command::ClearFaults(filter, r)).await?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(unit: f64, kind: f64, instance: f64) -> [f64; 7] {
        [unit, kind, instance, 0.0, 0.0, 0.0, 0.0]
    }

    #[test]
    fn units_and_types_map_onto_faults() {
        assert_eq!(
            injection(&params(101.0, 1.0, 4.0)),
            Ok(Injection::Inject(vec![FaultKind::Motor { mav: 4, thrust_scale: 0.0 }]))
        );
        let Ok(Injection::Inject(all)) = injection(&params(101.0, 2.0, 0.0)) else { panic!("all four") };
        assert_eq!(all.len(), 4);
        assert_eq!(injection(&params(101.0, 0.0, 2.0)), Ok(Injection::Clear(FaultFilter::Mav(Some(2)))));
        assert_eq!(
            injection(&params(4.0, 1.0, 0.0)),
            Ok(Injection::Inject(vec![FaultKind::PositionDropout {}]))
        );
        assert_eq!(injection(&params(105.0, 0.0, 0.0)), Ok(Injection::Clear(FaultFilter::Link)));
        assert_eq!(injection(&params(0.0, 1.0, 0.0)), Err(Unmapped::Unsupported), "no gyro in the sim");
        assert_eq!(injection(&params(101.0, 3.0, 1.0)), Err(Unmapped::Unsupported), "GARBAGE");
        assert!(matches!(injection(&params(101.0, 1.0, 5.0)), Err(Unmapped::Denied(_))));
        assert!(matches!(injection(&params(f64::NAN, 1.0, 1.0)), Err(Unmapped::Denied(_))));
    }
}
