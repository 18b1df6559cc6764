//! `plume bench train`: how fast Algorithm 1 runs on this machine, per network size.
//!
//! Each size is timed over whole iterations with `ε` held at the paper's floor of 0.1 (the
//! regime most of a run is spent in: nine moves in ten ask the network), after two warm-up
//! iterations that fill the replay memory past a minibatch. Figures are only comparable within
//! one run of the command, so each comes with its ratio to a baseline measured in the same
//! process: a plain single-threaded `gemm` product of the shape that dominates training (the
//! target network's first layer on a minibatch's successors).

use std::time::Instant;

use crate::error::Result;
use plume_host::case::GivenCase;

use super::lookahead::Lookahead;
use super::mlp::parameter_count;
use super::train::{Clock, Hyperparameters, Trainer};
use crate::linalg::{MatRef, matmul};

/// What one network size achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSpeed {
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Parameters.
    pub parameters: usize,
    /// Iterations timed.
    pub iterations: u64,
    /// Seconds per iteration.
    pub s_per_iteration: f64,
    /// Gradient steps per second of the learning phase.
    pub gd_steps_per_s: f64,
    /// Transitions per second of the experience phase.
    pub transitions_per_s: f64,
    /// Floating-point operations per second of the products, over whole iterations.
    pub gflops: f64,
}

/// Flops of one iteration's products, as computed: the target network on every successor of
/// a minibatch, forward and backward on the minibatch, and the network on the successors of the
/// `1 - ε` moves it decides. The first layer counts only its window of `window` inputs, and
/// its backward pass is one product (no gradient flows into the input); other layers take
/// three products per row (forward, weight gradient, input gradient).
fn iteration_flops(
    h: &Hyperparameters,
    widths: &[usize],
    window: usize,
    slots: usize,
    epsilon: f64,
) -> f64 {
    let first = 2.0 * (window * widths[1]) as f64;
    let rest: f64 = widths[1..]
        .windows(2)
        .map(|w| 2.0 * (w[0] * w[1]) as f64)
        .sum();
    let forward = first + rest;
    let train = 2.0 * first + 3.0 * rest;
    let (steps, batch) = (h.gd_steps as f64, h.minibatch as f64);
    let learning = steps * (forward * batch * slots as f64 + train * batch);
    let experience = (1.0 - epsilon) * h.transitions as f64 * slots as f64 * forward;
    learning + experience
}

/// Times `iterations` iterations of a network of `hidden` on `case` (paper hyperparameters
/// otherwise).
pub fn measure(
    case: &GivenCase,
    look: &Lookahead<'_>,
    hidden: &[usize],
    iterations: u64,
) -> Result<TrainSpeed> {
    let mut h = Hyperparameters::paper(case);
    h.hidden = hidden.to_vec();
    h.epsilon_init = h.epsilon_floor;
    let mut trainer = Trainer::new(case, h.clone())?;
    let clock = Clock::start();
    for _ in 0..2 {
        trainer.iterate(look, &clock)?;
    }
    let (mut experience_s, mut learning_s) = (0.0, 0.0);
    let start = Instant::now();
    for _ in 0..iterations {
        let r = trainer.iterate(look, &clock)?;
        experience_s += r.experience_s;
        learning_s += r.learning_s;
    }
    let total = start.elapsed().as_secs_f64();
    let mut widths = vec![case.case().grid().offsets()];
    widths.extend_from_slice(hidden);
    widths.push(1);
    let parameters = parameter_count(&widths);
    let flops = iteration_flops(
        &h,
        &widths,
        look.window_len(),
        look.slots(),
        h.epsilon_floor,
    );
    let n = iterations as f64;
    Ok(TrainSpeed {
        hidden: hidden.to_vec(),
        parameters,
        iterations,
        s_per_iteration: total / n,
        gd_steps_per_s: n * h.gd_steps as f64 / learning_s,
        transitions_per_s: n * h.transitions as f64 / experience_s,
        gflops: flops * n / total / 1e9,
    })
}

/// GFLOP/s of a plain single-threaded product `(rows × inputs) · (inputs × outputs)`, best of
/// `repeats`.
pub fn gemm_baseline(rows: usize, inputs: usize, outputs: usize, repeats: usize) -> f64 {
    let a: Vec<f32> = (0..rows * inputs).map(|i| (i % 7) as f32 * 0.01).collect();
    let b: Vec<f32> = (0..inputs * outputs)
        .map(|i| (i % 5) as f32 * 0.01)
        .collect();
    let mut out = vec![0.0f32; rows * outputs];
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        matmul(
            MatRef::row_major(&a, rows, inputs),
            MatRef::row_major(&b, inputs, outputs),
            &mut out,
            false,
        );
        best = best.min(start.elapsed().as_secs_f64());
    }
    std::hint::black_box(&out);
    2.0 * (rows * inputs * outputs) as f64 / best / 1e9
}
