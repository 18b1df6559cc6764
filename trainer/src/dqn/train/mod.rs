//! Model-based DQN (the paper's Algorithm 1), resumable bit for bit.
//!
//! Each iteration:
//! 1. **Experience.** Two fixed streams of searches each add half of `transitions` beliefs to a
//!    replay memory of `memory` beliefs (oldest out first). A search follows the current
//!    network's lookahead with probability `1 - ε`, `ε = max(ε0 · exp(-it / decay), ε_floor)`,
//!    and a uniform random move otherwise. Before every step the whole environment is turned by
//!    a random element of the case's symmetry group. Searches are simulated on the belief MDP:
//!    the source is found with probability `b(a')`, otherwise `h` hits are drawn from `P(h)`
//!    and the belief is updated by the runtime.
//! 2. **Learning.** `gd_steps` Adam steps on the mean squared error between `V(b)` and
//!    `y(b) = min_m 1 + Σ_h P(m, h) V⁻(b'_{m,h})` ([`super::lookahead`]) over minibatches drawn
//!    from the memory without replacement; `V⁻` is the target network, synced every
//!    `target_sync` iterations.
//!
//! Every random draw comes from a stream seeded by `(seed, iteration, purpose)`, and work is
//! split into parts that do not depend on the number of threads (two experience streams, two
//! halves of each minibatch, whose gradients are added in a fixed order), so a run is
//! reproducible for a seed whatever the threads, and a run resumed from a checkpoint continues
//! exactly as if it had never stopped, given the same binary on the same kind of CPU (`gemm`
//! picks its kernels by CPU features at run time).
//!
//! The experience streams decide with the raw network; the policy files written for
//! evaluation average `V` over the case's symmetry group, as the paper evaluates its networks.
//!
//! Beyond the paper, a run may decay its learning rate and average its weights
//! ([`Smoothing`]); it then evaluates, selects and writes the averaged network.

use std::path::Path;
use std::time::Instant;

use crate::error::{Context, Result, bail, ensure};
use indicatif::{ProgressBar, ProgressStyle};
use plume_host::case::GivenCase;
use plume_runtime::case::{Case, Preset};
use plume_runtime::grid::{Action, Symmetry};
use plume_runtime::prior::{InitialHits, initial_belief};
use rand_core::RngCore;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod checkpoint;
mod hyperparameters;
mod report;
mod smoothing;

pub use checkpoint::CHECKPOINT_FILE;
pub use hyperparameters::Hyperparameters;
pub use report::{plot_curve, write_log};
pub use smoothing::Smoothing;

use super::lookahead::{Lookahead, Scratch, State, best_move};
use super::mlp::{Activations, Adam, Inputs, Mlp, parameter_count};
use crate::eval::selection::{Evaluation, FileEvaluator};
use crate::io::policy_file::{default_symmetry, write_network};
use plume_host::rng::{Stream, pick, stream, uniform};
use plume_runtime::belief::Belief;
use plume_runtime::file::{CaseSpec, WeightType};
use plume_runtime::model::MAX_HIT_VALUES;

/// Independent streams of searches that generate experience.
const ENV_STREAMS: usize = 2;
/// Parts each minibatch is split into (one per core of the machines this is made for).
const PARTS: usize = 2;

/// One iteration's line of the log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Iterations done (1 after the first).
    pub iteration: u64,
    /// Mean minibatch loss over the iteration's gradient steps.
    pub loss: f64,
    /// `ε` of the iteration's experience.
    pub epsilon: f64,
    /// Searches completed so far by the experience streams.
    pub episodes: u64,
    /// Seconds of training so far (over every session of a resumed run).
    pub elapsed_s: f64,
    /// Seconds this iteration spent generating experience.
    pub experience_s: f64,
    /// Seconds this iteration spent on gradient steps.
    pub learning_s: f64,
    /// The network's evaluation after this iteration, if it was evaluated.
    pub evaluation: Option<Evaluation>,
}

/// A search in progress in one experience stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Search {
    /// The current belief; `None` once the search has ended.
    state: Option<State>,
    /// Steps taken.
    steps: u32,
}

/// The best network evaluated so far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Iterations done when it was evaluated.
    pub iteration: u64,
    /// The network.
    pub net: Mlp,
    /// Its evaluation.
    pub evaluation: Evaluation,
}

/// A training run's whole state: what a checkpoint holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trainer {
    case_name: String,
    /// The case itself, so that a checkpoint is refused for a case defined differently.
    case: CaseSpec,
    hyper: Hyperparameters,
    /// Episodes and seed of the evaluations so far: every evaluation of a run is on the same
    /// searches, or "the best so far" would compare different things.
    evaluated_on: Option<(u64, u64)>,
    iteration: u64,
    net: Mlp,
    target: Mlp,
    adam: Adam,
    memory: Vec<State>,
    /// Where the next belief goes once the memory is full.
    memory_next: usize,
    searches: Vec<Search>,
    episodes: u64,
    best: Option<Best>,
    records: Vec<Record>,
    elapsed_s: f64,
    /// Learning-rate decay and weight averaging: after the fields above in a checkpoint, so
    /// that one written before they existed still loads ([`checkpoint`]).
    #[serde(skip)]
    smoothing: Smoothing,
    /// The average of the networks after each iteration so far, when the run averages them
    /// (as many as `iteration`: a run's smoothing is set before its first).
    #[serde(skip)]
    average: Option<Mlp>,
}

impl Trainer {
    /// A new run: Glorot-initialised network (target equal to it), empty memory.
    pub fn new(given: &GivenCase, hyper: Hyperparameters) -> Result<Self> {
        hyper.validate()?;
        let case = given.case();
        if hyper.symmetry == Symmetry::D4 && case.grid().nx() != case.grid().ny() {
            bail!("the square's symmetries do not map a non-square grid onto itself");
        }
        let mut widths = vec![case.grid().offsets()];
        widths.extend_from_slice(&hyper.hidden);
        widths.push(1);
        let net = Mlp::glorot(&widths, &mut stream(hyper.seed, 0, Stream::Training))?;
        Ok(Trainer {
            case_name: given.name().to_owned(),
            case: CaseSpec::of(case),
            evaluated_on: None,
            iteration: 0,
            target: net.clone(),
            adam: Adam::new(net.parameters(), hyper.learning_rate),
            net,
            memory: Vec::new(),
            memory_next: 0,
            searches: vec![
                Search {
                    state: None,
                    steps: 0
                };
                ENV_STREAMS
            ],
            episodes: 0,
            best: None,
            records: Vec::new(),
            elapsed_s: 0.0,
            hyper,
            smoothing: Smoothing::default(),
            average: None,
        })
    }

    /// The run with a learning-rate schedule and weight averaging (set before it starts).
    pub fn smoothed(mut self, smoothing: Smoothing) -> Result<Self> {
        ensure!(
            self.iteration == 0,
            "a run's smoothing is set before its first iteration"
        );
        smoothing.validate(self.hyper.learning_rate)?;
        self.smoothing = smoothing;
        Ok(self)
    }

    /// A new run that starts from `net` (for instance a network fitted to a heuristic's
    /// searches by `train api`) instead of a random one; `hyper.hidden` must be its widths.
    pub fn starting_from(case: &GivenCase, hyper: Hyperparameters, net: Mlp) -> Result<Self> {
        let mut trainer = Self::new(case, hyper)?;
        ensure!(
            net.widths() == trainer.net.widths(),
            "the initial network's widths {:?} are not those of the run {:?}",
            net.widths(),
            trainer.net.widths()
        );
        trainer.target = net.clone();
        trainer.net = net;
        Ok(trainer)
    }

    /// The case's name.
    pub fn case_name(&self) -> &str {
        &self.case_name
    }

    /// The hyperparameters.
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }

    /// Iterations done.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// Its learning-rate schedule and weight averaging.
    pub fn smoothing(&self) -> &Smoothing {
        &self.smoothing
    }

    /// The current (learning) network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// The network the run evaluates and writes: the average of the networks when the run
    /// averages them (once it has one), else the learning network.
    pub fn evaluated_net(&self) -> &Mlp {
        self.average.as_ref().unwrap_or(&self.net)
    }

    /// The best evaluated network so far.
    pub fn best(&self) -> Option<&Best> {
        self.best.as_ref()
    }

    /// Every iteration's record.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// One iteration of Algorithm 1; returns its record (also appended to the log).
    pub fn iterate(&mut self, look: &Lookahead<'_>, clock: &Clock) -> Result<Record> {
        let it = self.iteration;
        let phase = Instant::now();
        let epsilon = self.hyper.epsilon(it);
        let case = *look.case();
        let (seed, group, transitions) =
            (self.hyper.seed, self.hyper.symmetry, self.hyper.transitions);
        let net = &self.net;
        let generated: Vec<Result<(Vec<State>, u64)>> = self
            .searches
            .par_iter_mut()
            .enumerate()
            .map(|(s, search)| {
                let count = transitions / ENV_STREAMS + usize::from(s < transitions % ENV_STREAMS);
                let mut rng = stream(
                    seed,
                    it * ENV_STREAMS as u64 + s as u64,
                    Stream::Exploration,
                );
                experience(search, net, look, &case, group, epsilon, count, &mut rng)
            })
            .collect();
        for part in generated {
            let (states, ended) = part?;
            self.episodes += ended;
            for state in states {
                if self.memory.len() < self.hyper.memory {
                    self.memory.push(state);
                } else {
                    self.memory[self.memory_next] = state;
                    self.memory_next = (self.memory_next + 1) % self.hyper.memory;
                }
            }
        }

        let experience_s = phase.elapsed().as_secs_f64();
        let phase = Instant::now();
        let mut rng = stream(seed, it + 1, Stream::Training);
        let mut loss = 0.0;
        self.adam.learning_rate = self.smoothing.learning_rate(self.hyper.learning_rate, it);
        for _ in 0..self.hyper.gd_steps {
            let batch = sample_indices(self.memory.len(), self.hyper.minibatch, &mut rng);
            let part_len = batch.len().div_ceil(PARTS);
            let (net, target, memory) = (&self.net, &self.target, &self.memory);
            let parts: Vec<Result<(Vec<f32>, f64)>> = batch
                .par_chunks(part_len)
                .map(|indices| {
                    let weight = indices.len() as f32 / batch.len() as f32;
                    part_gradient(net, target, look, memory, indices, weight)
                })
                .collect();
            let mut grad = vec![0.0f32; self.net.parameters()];
            for part in parts {
                let (g, part_loss) = part?;
                for (a, b) in grad.iter_mut().zip(&g) {
                    *a += b;
                }
                loss += part_loss;
            }
            self.adam.step(&mut self.net, &grad);
        }
        ensure!(
            loss.is_finite() && self.net.params().iter().all(|w| w.is_finite()),
            "training diverged at iteration {} (loss {loss}); try a lower --learning-rate",
            it + 1
        );
        self.smoothing
            .add_to_average(&mut self.average, &self.net, it + 1);
        self.iteration += 1;
        if self.iteration.is_multiple_of(self.hyper.target_sync) {
            self.target.clone_from(&self.net);
        }
        let record = Record {
            iteration: self.iteration,
            loss: loss / self.hyper.gd_steps as f64,
            epsilon,
            episodes: self.episodes,
            elapsed_s: self.elapsed_s + clock.seconds(),
            experience_s,
            learning_s: phase.elapsed().as_secs_f64(),
            evaluation: None,
        };
        self.records.push(record);
        Ok(record)
    }

    /// The policy file of `net` for `case`, averaged over the case's default group at
    /// decision time (as the paper evaluates its networks).
    pub fn policy_file(net: &Mlp, case: &Case, weights: WeightType) -> Result<Vec<u8>> {
        write_network(case, &net.to_network(default_symmetry(case)), weights)
    }

    /// Evaluates [`Self::evaluated_net`] with `evaluator`, records it on the last iteration's
    /// line and keeps it if it is the best; returns the evaluation and whether it is the best.
    pub fn evaluate(&mut self, evaluator: &FileEvaluator) -> Result<(Evaluation, bool)> {
        let on = (evaluator.episodes, evaluator.seed);
        if let Some((episodes, seed)) = self.evaluated_on
            && (episodes, seed) != on
        {
            bail!(
                "this run was evaluated on {episodes} episodes with seed {seed}; \
                 evaluate it the same way (--eval-episodes {episodes} --eval-seed {seed})"
            );
        }
        self.evaluated_on = Some(on);
        let net = self.evaluated_net();
        let bytes = Self::policy_file(net, evaluator.case.case(), WeightType::F32)?;
        let e = evaluator.evaluate(&bytes, &format!("dqn iteration {}", self.iteration))?;
        if let Some(last) = self.records.last_mut() {
            last.evaluation = Some(e);
        }
        let improved = self
            .best
            .as_ref()
            .is_none_or(|b| e.better_than(&b.evaluation));
        if improved {
            self.best = Some(Best {
                iteration: self.iteration,
                net: self.evaluated_net().clone(),
                evaluation: e,
            });
        }
        Ok((e, improved))
    }

    /// Adds this session's training time to the run's total (before a checkpoint or the end).
    pub fn close_session(&mut self, clock: &mut Clock) {
        self.elapsed_s += clock.seconds();
        *clock = Clock::start();
    }
}

/// Wall-clock time of a training session.
#[derive(Clone, Copy, Debug)]
pub struct Clock(Instant);

impl Clock {
    /// Starts now.
    pub fn start() -> Self {
        Clock(Instant::now())
    }

    /// Seconds since the start.
    pub fn seconds(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// `count` distinct indices below `len` (all of them if fewer), by a partial Fisher-Yates.
pub(crate) fn sample_indices(len: usize, count: usize, rng: &mut impl RngCore) -> Vec<usize> {
    let mut all: Vec<usize> = (0..len).collect();
    let count = count.min(len);
    for i in 0..count {
        let j = i + (rng.next_u64() % (len - i) as u64) as usize;
        all.swap(i, j);
    }
    all.truncate(count);
    all
}

/// Steps one stream's search `count` times; returns the beliefs it stood on (after the
/// symmetry of each step) and how many searches ended.
#[allow(clippy::too_many_arguments)]
fn experience(
    search: &mut Search,
    net: &Mlp,
    look: &Lookahead<'_>,
    case: &Case,
    group: Symmetry,
    epsilon: f64,
    count: usize,
    rng: &mut impl RngCore,
) -> Result<(Vec<State>, u64)> {
    let grid = case.grid();
    let lik = look.likelihood();
    let initial = InitialHits::of(case);
    let (slots, n) = (look.slots(), look.window_len());
    let mut x = vec![0.0f32; slots * n];
    let mut starts = vec![0usize; slots];
    let mut p = vec![0.0f64; slots];
    let mut acts = Activations::default();
    let mut scratch = Scratch::default();
    let mut visited = Vec::with_capacity(count);
    let mut ended = 0;
    for _ in 0..count {
        let state = match search.state.take() {
            Some(state) => state,
            None => {
                let h0 = initial.sample(uniform(rng));
                let mut storage = vec![0.0f64; grid.cells()];
                let b0 = initial_belief(case, lik, h0, &mut storage)
                    .map_err(|e| crate::error::invalid!("initial belief: {e}"))?;
                search.steps = 0;
                State {
                    agent: b0.agent(),
                    probs: storage,
                }
            }
        };
        let k = (rng.next_u64() % group.copies() as u64) as usize;
        let state = state.transformed(grid, group, k);
        let m = if uniform(rng) < epsilon {
            (rng.next_u64() % 4) as usize
        } else {
            look.write_successors(&state, &mut x, &mut starts, &mut p, &mut scratch)?;
            let inputs = Inputs {
                values: &x,
                width: n,
                starts: &starts,
            };
            let v = net.forward(inputs, &mut acts);
            best_move(&look.q_values(&p, v))
        };
        let (agent, cell) = (state.agent, grid.step_or_stay(state.agent, Action::ALL[m]));
        let mut probs = state.probs.clone();
        visited.push(state);
        let mut belief = Belief::from_storage_checked(grid, agent, &mut probs)
            .map_err(|e| crate::error::invalid!("experience: {e}"))?;
        let joint = belief
            .joint_probabilities(lik, cell)
            .map_err(|e| crate::error::invalid!("experience: {e}"))?;
        let outcomes =
            std::iter::once(belief.p_end(cell)).chain(joint[..case.hit_values()].iter().copied());
        let outcome = pick(outcomes, uniform(rng));
        search.steps += 1;
        if outcome == 0 || search.steps >= case.t_max() {
            ended += 1;
            continue;
        }
        belief
            .observe(lik, cell, outcome - 1)
            .map_err(|e| crate::error::invalid!("experience: {e}"))?;
        search.state = Some(State { probs, agent: cell });
    }
    Ok((visited, ended))
}

/// The gradient (scaled by `weight`) and summed squared error of one part of a minibatch.
pub(crate) fn part_gradient(
    net: &Mlp,
    target: &Mlp,
    look: &Lookahead<'_>,
    memory: &[State],
    indices: &[usize],
    weight: f32,
) -> Result<(Vec<f32>, f64)> {
    let (slots, n) = (look.slots(), look.window_len());
    let rows = indices.len() * slots;
    PART_BUFFERS.with_borrow_mut(|buffers| -> Result<_> {
        let PartBuffers {
            x,
            starts,
            p,
            order,
            acts,
            scratch,
        } = buffers;
        // Every window is written whole (zeros included), so the buffer is only grown.
        x.resize(rows * n, 0.0);
        starts.resize(rows, 0);
        p.resize(rows, 0.0);
        // Successor rows in order of window start (stable), so that each group of rows the
        // first layer multiplies is read where it lies, not copied: `order[j]` is the row of
        // successor `j` (sample `j / slots`, slot `j % slots`).
        let mut keyed: Vec<(usize, usize)> = Vec::with_capacity(rows);
        for (k, &i) in indices.iter().enumerate() {
            let starts = look.successor_window_starts(&memory[i]);
            keyed.extend(
                starts
                    .enumerate()
                    .map(|(slot, start)| (start, k * slots + slot)),
            );
        }
        keyed.sort_by_key(|&(start, _)| start);
        order.resize(rows, 0);
        for (row, &(_, j)) in keyed.iter().enumerate() {
            order[j] = row;
        }
        for (k, &i) in indices.iter().enumerate() {
            look.write_successors_to(
                &memory[i],
                &order[k * slots..(k + 1) * slots],
                &mut x[..rows * n],
                &mut starts[..rows],
                &mut p[k * slots..(k + 1) * slots],
                scratch,
            )?;
        }
        let successors = Inputs {
            values: &x[..rows * n],
            width: n,
            starts: &starts[..rows],
        };
        let v = target.forward(successors, acts);
        let targets: Vec<f32> = (0..indices.len())
            .map(|k| {
                let mut own_v = [0.0f32; 4 * MAX_HIT_VALUES];
                for (o, &row) in own_v.iter_mut().zip(&order[k * slots..(k + 1) * slots]) {
                    *o = v[row];
                }
                let q = look.q_values(&p[k * slots..(k + 1) * slots], &own_v[..slots]);
                q.iter().copied().fold(f64::INFINITY, f64::min) as f32
            })
            .collect();
        let own = &mut x[..indices.len() * n];
        let own_starts: Vec<usize> = indices
            .iter()
            .enumerate()
            .map(|(k, &i)| look.write_input(&memory[i], &mut own[k * n..(k + 1) * n]))
            .collect();
        let inputs = Inputs {
            values: own,
            width: n,
            starts: &own_starts,
        };
        let mut grad = vec![0.0f32; net.parameters()];
        let squared = net.mse_gradient(inputs, &targets, weight, acts, &mut grad);
        // The part's mean, weighted by its share: the parts add up to the minibatch's mean.
        Ok((grad, squared * f64::from(weight)))
    })
}

/// What [`part_gradient`] builds a part's batch in, kept per worker thread between gradient
/// steps: a part's successor windows are megabytes (6.7 MB for 32 beliefs on the windy grids),
/// which allocating and zeroing every step cost a few per cent of a windy iteration.
#[derive(Default)]
struct PartBuffers {
    x: Vec<f32>,
    starts: Vec<usize>,
    p: Vec<f64>,
    order: Vec<usize>,
    acts: Activations,
    scratch: Scratch,
}

thread_local! {
    static PART_BUFFERS: std::cell::RefCell<PartBuffers> = std::cell::RefCell::default();
}

/// A training run's settings besides the hyperparameters.
#[derive(Clone, Debug)]
pub struct Schedule {
    /// Train until this many iterations are done.
    pub iterations: u64,
    /// Evaluate (and checkpoint) every this many iterations, and after the last.
    pub eval_every: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// Wall-clock budget of this session: the run evaluates (and checkpoints) and stops early
    /// enough for that evaluation and one more (the caller's final one of the `i8` copy) to
    /// end within it, judged by the last iteration's and the last evaluation's durations (so
    /// before the session's first evaluation, none is reserved).
    pub budget: Option<std::time::Duration>,
}

/// Trains `trainer` to `schedule.iterations`, evaluating with `evaluator`; `on_eval` sees the
/// trainer after every evaluation and whether its network is the best so far (to write the
/// best policy and a checkpoint as the run goes).
pub fn train(
    trainer: &mut Trainer,
    look: &Lookahead<'_>,
    evaluator: &FileEvaluator,
    schedule: &Schedule,
    mut on_eval: impl FnMut(&Trainer, bool) -> Result<()>,
) -> Result<()> {
    let mut clock = Clock::start();
    let bar = if schedule.progress {
        let bar = ProgressBar::new(schedule.iterations);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] it {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_position(trainer.iteration());
        bar
    } else {
        ProgressBar::hidden()
    };
    let mut last_eval = String::from("-");
    let session = Instant::now();
    // What the last evaluation took: the budget keeps room for one more.
    let mut eval_s = 0.0f64;
    while trainer.iteration() < schedule.iterations {
        let step = Instant::now();
        let record = trainer.iterate(look, &clock)?;
        let step_s = step.elapsed().as_secs_f64();
        let out_of_time = schedule.budget.is_some_and(|budget| {
            session.elapsed().as_secs_f64() + step_s + 2.0 * eval_s >= budget.as_secs_f64()
        });
        let done = trainer.iteration() == schedule.iterations || out_of_time;
        if trainer
            .iteration()
            .is_multiple_of(schedule.eval_every.max(1))
            || done
        {
            let started = Instant::now();
            let (e, improved) = trainer.evaluate(evaluator)?;
            eval_s = started.elapsed().as_secs_f64();
            last_eval = format!("{:.3} (P(fail) {:.1e})", e.mean_t, e.p_fail);
            trainer.close_session(&mut clock);
            on_eval(trainer, improved)?;
        }
        bar.set_position(trainer.iteration());
        bar.set_message(format!(
            "loss {:.4} eps {:.3} Mean T {last_eval}",
            record.loss, record.epsilon
        ));
        if out_of_time {
            break;
        }
    }
    bar.finish_and_clear();
    Ok(())
}
