//! What the controller observes of the plant at a control tick: the chain's reduced state with the
//! scenario's Gaussian noise (none by default, seeded), then the faults' position bias or dropout
//! (a dropout holds the last position measurement), and the reference at that time.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::control::{ControlInput, Observation};
use crate::faults::Effects;
use crate::geometry::{IX, IZ};
use crate::plant::Plant;
use crate::scenario::Noise;
use crate::trajectory::Reference;

/// The controller's sensors: noise generators and what a dropout holds.
pub(crate) struct Sensors {
    active: bool,
    /// Position, angle and rate noise.
    noise: [Normal<f64>; 3],
    rng: ChaCha8Rng,
    /// The last position measurement (x, z, ẋ, ż) before a dropout, held through it.
    held: Option<[f64; 4]>,
}

impl Sensors {
    /// Sensors with the noise of `noise` (validated: finite, non-negative deviations).
    pub(crate) fn new(noise: &Noise) -> Self {
        let normal = |s: f64| Normal::new(0.0, s).expect("validated standard deviation");
        Self {
            active: noise.is_active(),
            noise: [normal(noise.position_std), normal(noise.angle_std), normal(noise.rate_std)],
            rng: ChaCha8Rng::seed_from_u64(noise.seed),
            held: None,
        }
    }

    /// The input of a control tick of `period` now: the observation (noise sampled once, then
    /// any position bias or dropout of `faults`) and the reference now.
    #[inline]
    pub(crate) fn input(
        &mut self,
        plant: &Plant,
        reference: Reference,
        period: f64,
        faults: &Effects,
    ) -> ControlInput {
        let s = plant.state();
        let mut obs = Observation { q: s.q.fixed_rows::<5>(0).into(), qd: s.qd.fixed_rows::<5>(0).into() };
        if self.active {
            for i in 0..5 {
                obs.q[i] += self.noise[usize::from(i >= 2)].sample(&mut self.rng);
                obs.qd[i] += self.noise[2].sample(&mut self.rng);
            }
        }
        obs.q[IX] += faults.position_bias.x;
        obs.q[IZ] += faults.position_bias.y;
        if faults.position_dropout {
            let held = *self.held.get_or_insert([obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]]);
            [obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]] = held;
        } else {
            self.held = Some([obs.q[IX], obs.q[IZ], obs.qd[IX], obs.qd[IZ]]);
        }
        ControlInput { t: plant.time(), period, obs, reference }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::{Mission, Timing, plan};
    use crate::params::PlantParams;
    use crate::plant::PlantState;
    use crate::trajectory::{Start, Trajectory};

    fn rig() -> (Plant, Trajectory) {
        let p = PlantParams::default();
        let tr = plan(&Mission::default(), &p, &Timing::default(), Start::default()).unwrap();
        let mut s = PlantState::default();
        s.q[IX] = 1.0;
        s.q[IZ] = 2.0;
        s.qd[IX] = 0.5;
        (Plant::new(p, s, 1e-3), tr)
    }

    #[test]
    fn without_noise_the_observation_is_the_state_and_the_reference_is_the_plans() {
        let (plant, tr) = rig();
        let mut s = Sensors::new(&Noise::default());
        let input = s.input(&plant, tr.at(0.0), 0.01, &Effects::default());
        assert_eq!((input.obs.q[IX], input.obs.q[IZ], input.obs.qd[IX]), (1.0, 2.0, 0.5));
        assert_eq!(input.reference, tr.at(0.0));
        assert_eq!(input.period, 0.01);
    }

    #[test]
    fn noise_is_seeded_and_a_dropout_holds_the_last_position_through_a_bias() {
        let (plant, tr) = rig();
        let noise = Noise { position_std: 0.1, angle_std: 0.01, rate_std: 0.1, seed: 7 };
        let (mut a, mut b) = (Sensors::new(&noise), Sensors::new(&noise));
        let clear = Effects::default();
        let first = a.input(&plant, tr.at(0.0), 0.01, &clear);
        assert_eq!(first, b.input(&plant, tr.at(0.0), 0.01, &clear), "same seed, same noise");
        assert_ne!(first.obs.q[IX], 1.0, "noise is added");
        let mut out = Effects { position_dropout: true, ..Effects::default() };
        out.position_bias.x = 3.0;
        let held = a.input(&plant, tr.at(0.0), 0.01, &out);
        assert_eq!(held.obs.q[IX], first.obs.q[IX], "the dropout holds the last measurement");
        assert_ne!(held.obs.q[IZ + 1], first.obs.q[IZ + 1], "the angles are still measured");
    }
}
