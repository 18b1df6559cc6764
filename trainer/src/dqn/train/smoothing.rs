//! What a DQN run adds to Algorithm 1 against the oscillation of its networks: a decaying
//! learning rate and an average of the weights.
//!
//! With a constant learning rate the evaluated Mean T of a run keeps oscillating (about ±0.5
//! step on `isotropic-small`, several steps on `isotropic-large`), so "the best network so
//! far" is mostly the luckiest evaluation. Two remedies, both off by default (the paper's
//! runs have neither):
//!
//! - **learning-rate decay**: `α(it) = max(α0 · exp(-it / τ_α), α_floor)`, the form of `ε`'s
//!   schedule, set before each iteration's gradient steps;
//! - **weight averaging**: after each iteration the run keeps `w̄ ← w̄ + (w − w̄) / min(k, N)`
//!   (`k` iterations averaged so far): the plain mean of the networks for the first `N`
//!   iterations, an exponential average over about `N` iterations after. The evaluated,
//!   selected and written network is then `w̄`; the searches that collect experience and
//!   the Bellman targets still use the learning network `w`, as Polyak averaging does.
//!
//! A run's smoothing is fixed when it starts and kept in its checkpoint, as its
//! hyperparameters are.

use super::*;

/// A run's learning-rate schedule and weight averaging.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Smoothing {
    /// Time scale `τ_α` of the learning rate's decay, in iterations; `None`: constant.
    pub learning_rate_decay: Option<f64>,
    /// The lowest learning rate `α_floor` (used only with a decay).
    pub learning_rate_floor: f32,
    /// Average the weights over about this many iterations; `None`: no averaging.
    pub average_over: Option<u64>,
}

impl Smoothing {
    /// Refuses values a run cannot train with, given the initial learning rate.
    pub fn validate(&self, learning_rate: f32) -> Result<()> {
        if let Some(decay) = self.learning_rate_decay {
            ensure!(
                decay > 0.0 && decay.is_finite(),
                "the learning rate's decay must be a positive number of iterations"
            );
            ensure!(
                self.learning_rate_floor > 0.0 && self.learning_rate_floor <= learning_rate,
                "the learning rate's floor must be positive and at most the learning rate \
                 ({learning_rate})"
            );
        }
        if let Some(n) = self.average_over {
            ensure!(
                n >= 1,
                "the weights are averaged over at least one iteration"
            );
        }
        Ok(())
    }

    /// The learning rate of iteration `it` (0 first) for the initial rate `learning_rate`.
    pub fn learning_rate(&self, learning_rate: f32, it: u64) -> f32 {
        match self.learning_rate_decay {
            Some(decay) => {
                let decayed = f64::from(learning_rate) * (-(it as f64) / decay).exp();
                (decayed as f32).max(self.learning_rate_floor)
            }
            None => learning_rate,
        }
    }

    /// The weight of the `k`-th network (1 first) in the average: `1 / min(k, N)`.
    pub fn average_weight(&self, k: u64) -> Option<f32> {
        self.average_over.map(|n| 1.0 / k.clamp(1, n) as f32)
    }

    /// Adds the network after the `k`-th iteration (1 first) to the average `average`
    /// (`None` before the first), with the weight [`Self::average_weight`] gives it; a run
    /// that does not average keeps `None`.
    pub(super) fn add_to_average(&self, average: &mut Option<Mlp>, net: &Mlp, k: u64) {
        let Some(weight) = self.average_weight(k) else {
            return;
        };
        match average {
            Some(a) => a.move_towards(net, weight),
            None => *average = Some(net.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_learning_rate_decays_to_its_floor() {
        let s = Smoothing {
            learning_rate_decay: Some(1000.0),
            learning_rate_floor: 1e-4,
            average_over: None,
        };
        assert_eq!(s.learning_rate(1e-3, 0), 1e-3);
        let at_tau = s.learning_rate(1e-3, 1000);
        assert!(
            (at_tau - 1e-3 / std::f32::consts::E).abs() < 1e-9,
            "{at_tau}"
        );
        assert_eq!(s.learning_rate(1e-3, 10_000), 1e-4);
        assert_eq!(Smoothing::default().learning_rate(1e-3, 10_000), 1e-3);
        assert!(s.validate(1e-3).is_ok());
        assert!(s.validate(5e-5).is_err(), "a floor above the rate");
        let no_floor = Smoothing {
            learning_rate_floor: 0.0,
            ..s
        };
        assert!(no_floor.validate(1e-3).is_err());
    }

    /// The first `N` networks are averaged plainly, later ones exponentially.
    #[test]
    fn the_average_is_a_mean_then_an_exponential_average() {
        let smoothing = Smoothing {
            average_over: Some(3),
            ..Smoothing::default()
        };
        let nets: Vec<Mlp> = (0..5)
            .map(|i| {
                let mut net = Mlp::glorot(&[4, 3, 1], &mut stream(i, 0, Stream::Training)).unwrap();
                net.project_output();
                net
            })
            .collect();
        let mut average = None;
        for (k, net) in (1..).zip(&nets[..3]) {
            smoothing.add_to_average(&mut average, net, k);
        }
        let a = average.clone().unwrap();
        for (j, &w) in a.params().iter().enumerate() {
            let mean = nets[..3].iter().map(|n| n.params()[j]).sum::<f32>() / 3.0;
            assert!((w - mean).abs() < 1e-6, "parameter {j}: {w} against {mean}");
        }
        smoothing.add_to_average(&mut average, &nets[3], 4);
        let after = average.as_ref().unwrap();
        for (j, &w) in after.params().iter().enumerate() {
            let expected = a.params()[j] + (nets[3].params()[j] - a.params()[j]) / 3.0;
            assert!((w - expected).abs() < 1e-6);
        }
        let mut none = None;
        Smoothing::default().add_to_average(&mut none, &nets[0], 1);
        assert!(none.is_none(), "no averaging, no average");
    }
}
