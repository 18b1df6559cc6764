//! What a DQN run trains and how: the paper's values per case, overridable, checked once.

use super::*;

/// What is trained and how; everything a checkpoint must agree on to be resumed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hyperparameters {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Adam's learning rate.
    pub learning_rate: f32,
    /// Minibatch size.
    pub minibatch: usize,
    /// Gradient steps per iteration.
    pub gd_steps: usize,
    /// New transitions (beliefs) per iteration.
    pub transitions: usize,
    /// Replay memory capacity, in beliefs.
    pub memory: usize,
    /// Copy the network to the target network every this many iterations.
    pub target_sync: u64,
    /// `ε` at iteration 0.
    pub epsilon_init: f64,
    /// The lowest `ε`.
    pub epsilon_floor: f64,
    /// Time scale of `ε`'s decay, in iterations.
    pub epsilon_decay: f64,
    /// The group whose random element turns the environment before each step.
    pub symmetry: Symmetry,
    /// Seed of every random draw.
    pub seed: u64,
}

impl Hyperparameters {
    /// The paper's values for `case` (MODEL.md; Table 3 of the paper): 3 hidden
    /// layers of 512 on `isotropic-small`, 1024 on the others; `ε` decay 10,000, 20,000 or
    /// 40,000 iterations; learning rate 5e-4 on windy cases; memory 2,000 on `windy-rare`.
    /// Custom cases get `isotropic-small`'s values.
    pub fn paper(case: &GivenCase) -> Self {
        let (width, decay, learning_rate, memory) = match case.preset() {
            Some(Preset::IsotropicSmall) | None => (512, 10_000.0, 1e-3, 1000),
            Some(Preset::IsotropicLarge) => (1024, 20_000.0, 1e-3, 1000),
            Some(Preset::WindyDetections) => (1024, 20_000.0, 5e-4, 1000),
            Some(Preset::WindyRare) => (1024, 40_000.0, 5e-4, 2000),
        };
        Hyperparameters {
            hidden: vec![width; 3],
            learning_rate,
            minibatch: 64,
            gd_steps: 12,
            transitions: 192,
            memory,
            target_sync: 1,
            epsilon_init: 1.0,
            epsilon_floor: 0.1,
            epsilon_decay: decay,
            symmetry: default_symmetry(case.case()),
            seed: 0,
        }
    }

    /// Refuses values a run cannot train with.
    pub fn validate(&self) -> Result<()> {
        ensure!(
            !self.hidden.is_empty() && !self.hidden.contains(&0),
            "at least one hidden layer, all of positive width"
        );
        ensure!(
            self.learning_rate > 0.0 && self.learning_rate.is_finite(),
            "the learning rate must be positive"
        );
        ensure!(self.minibatch >= PARTS, "a minibatch of at least {PARTS}");
        ensure!(
            self.gd_steps >= 1,
            "at least one gradient step per iteration"
        );
        ensure!(
            self.transitions >= ENV_STREAMS,
            "at least {ENV_STREAMS} transitions per iteration"
        );
        ensure!(
            self.memory >= self.minibatch,
            "the replay memory ({}) must hold a minibatch ({})",
            self.memory,
            self.minibatch
        );
        ensure!(
            self.target_sync >= 1,
            "target sync every 1 or more iterations"
        );
        ensure!(
            (0.0..=1.0).contains(&self.epsilon_init) && (0.0..=1.0).contains(&self.epsilon_floor),
            "epsilon values must be in [0, 1]"
        );
        ensure!(
            self.epsilon_decay > 0.0,
            "the epsilon decay must be positive"
        );
        Ok(())
    }

    /// `ε` at iteration `it`.
    pub fn epsilon(&self, it: u64) -> f64 {
        (self.epsilon_init * (-(it as f64) / self.epsilon_decay).exp()).max(self.epsilon_floor)
    }
}
