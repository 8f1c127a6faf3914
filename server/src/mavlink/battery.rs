//! A simple battery per MAV, documented in the README: a 4S LiPo of 5 Ah, drawing
//! [`AMPS_PER_NEWTON`] per newton of thrust; its voltage falls linearly from 16.8 V full to 14.0 V
//! empty. Charge is integrated over sim time, from full at the start of each run. The same reading
//! feeds SYS_STATUS and BATTERY_STATUS.

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::state::{MavState, State};

use super::number::clamp_i16;

/// One MAV's battery.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Battery {
    run: u64,
    last_time: f64,
    /// Charge drawn so far, A·s.
    pub consumed: f64,
}

/// Battery current per newton of thrust, A/N.
pub const AMPS_PER_NEWTON: f64 = 1.5;
/// Cells in series (4S).
pub const CELLS: usize = 4;
/// Battery capacity, A·s (5 Ah).
pub const CAPACITY: f64 = 5.0 * 3600.0;

/// One reading of a [`Battery`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryReading {
    /// State of charge, 0–1.
    pub remaining: f64,
    /// Voltage of each of the [`CELLS`] cells, mV.
    pub cell_mv: f64,
    /// Current drawn, A.
    pub amps: f64,
    /// Charge drawn since the run started, A·s.
    pub consumed: f64,
}

impl Battery {
    /// Integrates the draw of `m` up to `s.sim_time` (a new run starts full) and reads the battery.
    pub fn update(&mut self, s: &State, m: &MavState) -> BatteryReading {
        if self.run != s.run || s.sim_time < self.last_time {
            *self = Battery { run: s.run, ..Default::default() };
        }
        let amps = AMPS_PER_NEWTON * m.thrust;
        self.consumed += amps * (s.sim_time - self.last_time);
        self.last_time = s.sim_time;
        let remaining = (1.0 - self.consumed / CAPACITY).clamp(0.0, 1.0);
        BatteryReading { remaining, cell_mv: 3500.0 + 700.0 * remaining, amps, consumed: self.consumed }
    }
}

/// BATTERY_STATUS of battery reading `r`.
pub fn battery_status(r: &BatteryReading) -> apm::MavMessage {
    let mut voltages = [u16::MAX; 10];
    voltages[..CELLS].fill(r.cell_mv as u16);
    apm::MavMessage::BATTERY_STATUS(apm::BATTERY_STATUS_DATA {
        current_consumed: (r.consumed / 3.6) as i32,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery: clamp_i16(r.amps * 100.0),
        id: 0,
        battery_function: apm::MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: apm::MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: r.percent(),
        ..Default::default()
    })
}

impl BatteryReading {
    /// State of charge, %.
    pub fn percent(&self) -> i8 {
        (self.remaining * 100.0).round() as i8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charge_is_drawn_by_thrust_over_sim_time_and_a_new_run_starts_full() {
        let mut s = crate::mavlink::tests::paper_state();
        let mut m = s.mavs[0];
        m.thrust = 10.0;
        let mut b = Battery::default();
        s.sim_time = 0.0;
        let full = b.update(&s, &m);
        assert_eq!((full.remaining, full.percent()), (1.0, 100));
        s.sim_time = 100.0;
        let r = b.update(&s, &m);
        assert!((r.consumed - 1500.0).abs() < 1e-9, "15 A for 100 s: {}", r.consumed);
        assert!((r.remaining - (1.0 - 1500.0 / CAPACITY)).abs() < 1e-12);
        assert!(r.cell_mv < full.cell_mv);
        let apm::MavMessage::BATTERY_STATUS(msg) = battery_status(&r) else { panic!("BATTERY_STATUS") };
        assert_eq!((msg.current_battery, msg.voltages[CELLS]), (1500, u16::MAX), "cA; unused cells");
        s.run += 1;
        s.sim_time = 1.0;
        assert_eq!(b.update(&s, &m).consumed, 15.0, "a new run: full again, then drawn for 1 s");
    }
}
