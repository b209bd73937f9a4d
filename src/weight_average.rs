//! An exponential moving average of the trained weights (Polyak averaging; the mean teacher of
//! Tarvainen and Valpola, NeurIPS 2017, which CoTTA, CVPR 2022, publishes for continual test-time
//! adaptation). Each step moves the average by `1 - decay` toward the weights just trained, so
//! what the steps agree on accumulates and what one step's crop pulled one way and the next
//! another cancels out. The average is what the online learner judges and publishes.
//!
//! With a ceiling above the decay, the decay of a scene's n-th step is n / (n + 1), the running
//! mean of all its weights since the start (Polyak-Ruppert averaging), kept between the two: a
//! scene's first steps move its published weights as fast as the decay lets them, and a scene
//! trained long (a revisit) by less and less per step, so that a step's noise stops reaching
//! inference once the scene has converged.

use tch::Tensor;

use crate::error::{Error, Result};
use crate::model::Model;

pub struct WeightAverage {
    model: Model,
    decay: f64,
    /// The running mean's ceiling ([`WeightAverage::decay_at`]); at or below `decay`, none.
    max_decay: f64,
}

impl WeightAverage {
    /// An average that starts at `start`'s weights; `decay` and its ceiling `max_decay` (0:
    /// none) in [0, 1).
    pub fn new(start: &Model, decay: f64, max_decay: f64) -> Result<Self> {
        let mut average = Self { model: start.duplicate()?, decay: 0.0, max_decay: 0.0 };
        average.set_decay(decay, max_decay)?;
        Ok(average)
    }

    /// The decay, and the ceiling of the running mean's (0: none). A decay of 1 would never move
    /// the average, and one outside [0, 1) would not average; a refused pair changes nothing.
    pub fn set_decay(&mut self, decay: f64, max_decay: f64) -> Result<()> {
        for (what, d) in [("decay", decay), ("ceiling", max_decay)] {
            if !(0.0..1.0).contains(&d) {
                return Err(Error::Config(format!("weight average {what} {d} is not in [0, 1)")));
            }
        }
        (self.decay, self.max_decay) = (decay, max_decay);
        Ok(())
    }

    /// The decay of the `steps`-th step: the running mean's, steps / (steps + 1), kept between
    /// the decay and its ceiling; the decay alone without a ceiling above it.
    pub fn decay_at(&self, steps: u64) -> f64 {
        if self.max_decay <= self.decay {
            return self.decay;
        }
        let n = steps as f64;
        (n / (n + 1.0)).clamp(self.decay, self.max_decay)
    }

    /// The averaged weights.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The `steps`-th step of the average toward `trained`: average += (1 - decay) (trained -
    /// average), with [`WeightAverage::decay_at`] of `steps`, for every variable, the frozen ones
    /// included (they equal the average's or are being thawed).
    pub fn follow(&mut self, trained: &Model, steps: u64) -> Result<()> {
        let weight = 1.0 - self.decay_at(steps);
        if self.model.config() != trained.config() {
            return Err(Error::Config("cannot average weights of different configurations".into()));
        }
        let theirs = trained.vs.variables();
        tch::no_grad(|| -> Result<()> {
            for (name, mut mine) in self.model.vs.variables() {
                let t: &Tensor = theirs.get(&name).ok_or_else(|| Error::Config(format!("no variable {name}")))?;
                let _ = mine.f_lerp_(t, weight)?;
            }
            Ok(())
        })
    }

    /// Starts the average over at `weights` (after a rollback, or a scene's published weights).
    pub fn reset_to(&mut self, weights: &Model) -> Result<()> {
        self.model.copy_weights_from(weights)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::NetConfig;
    use tch::{Device, Kind};

    fn filled(value: f64) -> Model {
        let m = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        tch::no_grad(|| m.vs.variables().values().for_each(|t| drop(t.shallow_clone().fill_(value))));
        m
    }

    fn value_of(m: &Model) -> Vec<f64> {
        m.vs.variables().values().map(|t| t.mean(Kind::Double).double_value(&[])).collect()
    }

    #[test]
    fn each_step_moves_the_average_by_one_minus_the_decay_toward_the_trained_weights() {
        let mut average = WeightAverage::new(&filled(0.0), 0.75, 0.0).unwrap();
        let trained = filled(1.0);
        average.follow(&trained, 1).unwrap();
        assert!(value_of(average.model()).iter().all(|v| (v - 0.25).abs() < 1e-6));
        average.follow(&trained, 2).unwrap();
        // 0.25 + 0.25 * 0.75
        assert!(value_of(average.model()).iter().all(|v| (v - 0.4375).abs() < 1e-6));
        // Zero decay is no averaging: the trained weights themselves.
        average.set_decay(0.0, 0.0).unwrap();
        average.follow(&filled(-2.0), 3).unwrap();
        assert!(value_of(average.model()).iter().all(|v| (v + 2.0).abs() < 1e-6));
        average.reset_to(&trained).unwrap();
        assert!(value_of(average.model()).iter().all(|v| (v - 1.0).abs() < 1e-6));
    }

    #[test]
    fn steps_that_pull_each_way_cancel_out_in_the_average() {
        let mut average = WeightAverage::new(&filled(0.0), 0.9, 0.0).unwrap();
        for i in 0..40 {
            average.follow(&filled(if i % 2 == 0 { 1.0 } else { -1.0 }), i + 1).unwrap();
        }
        // The last iterate is -1; the average stays within a decay's swing of 0.
        assert!(value_of(average.model()).iter().all(|v| v.abs() < 0.1), "{:?}", value_of(average.model()));
    }

    #[test]
    fn under_a_ceiling_the_average_is_the_running_mean_of_all_the_weights_since_the_start() {
        let mut average = WeightAverage::new(&filled(0.0), 0.5, 0.9).unwrap();
        // The decay of the n-th step is n / (n + 1) between 0.5 and 0.9.
        let decays: Vec<f64> = [1, 2, 3, 9, 10, 1000].map(|n| average.decay_at(n)).to_vec();
        assert_eq!(decays, [0.5, 2.0 / 3.0, 0.75, 0.9, 0.9, 0.9]);
        // Steps to 1, 2, ..., 8 from 0 at 0: their running mean with the start, 4.
        for n in 1..=8 {
            average.follow(&filled(n as f64), n).unwrap();
        }
        assert!(value_of(average.model()).iter().all(|v| (v - 4.0).abs() < 1e-5), "{:?}", value_of(average.model()));
        // A ceiling at or below the decay is none.
        average.set_decay(0.8, 0.8).unwrap();
        assert_eq!(average.decay_at(1000), 0.8);
        average.set_decay(0.8, 0.0).unwrap();
        assert_eq!(average.decay_at(1000), 0.8);
    }

    #[test]
    fn a_decay_outside_zero_to_one_is_refused() {
        let m = filled(0.0);
        for bad in [1.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(WeightAverage::new(&m, bad, 0.0).is_err(), "{bad}");
            assert!(WeightAverage::new(&m, 0.5, bad).is_err(), "{bad}");
            let mut average = WeightAverage::new(&m, 0.5, 0.0).unwrap();
            assert!(average.set_decay(0.5, bad).is_err(), "{bad}");
            assert_eq!(average.decay_at(1000), 0.5, "a refused ceiling changes nothing");
        }
    }
}
