//! The one-step lookahead a value network is trained on and decides with.
//!
//! From belief `b` (agent at `a`), move `m` takes the agent to `a_m` (a move off the grid
//! stays: MODEL.md, illegal moves are not excluded for networks). The source is found with
//! probability `b(a_m)`; otherwise `h` hits are seen with probability
//! `P(m, h) = Σ_s b(s) Pr(h | s; a_m)` and the belief becomes `b'_{m,h} = b · Pr(h | ·; a_m) / P`.
//! With `V` the expected steps left,
//!
//! `Q(m) = 1 + Σ_h P(m, h) V(b'_{m,h})` (the found branch has `V = 0`),
//!
//! and the training target is `y(b) = min_m Q(m)` with the target network: the paper's
//! `y = -1 + max_a Σ Pr(b'|b,a) v⁻(b')` counted in steps instead of rewards.
//!
//! `P` and `b'` come from the runtime (`Belief::joint_probabilities`,
//! `Belief::write_scaled_successor`) with the runtime's floor of `1e-10` on `P`: the network is
//! trained on inputs built by the same code as those it decides on in the runtime. Inputs are agent-centred,
//! `(2nx-1)(2ny-1)` wide, entry `(nx-1 + sx-ax)(2ny-1) + (ny-1 + sy-ay)` (MODEL.md), and are
//! written as the window of `nx (2ny-1)` entries that the grid can fill ([`Inputs`]).

use crate::error::{Result, invalid};
use plume_runtime::belief::{Belief, PROBABILITY_FLOOR};
use plume_runtime::case::Case;
use plume_runtime::grid::{Action, Cell, Grid, Symmetry};
use plume_runtime::model::{Likelihood, MAX_HIT_VALUES};
use plume_runtime::policy::{VALUE_TIE_TOLERANCE, first_within};
use serde::{Deserialize, Serialize};

#[cfg(doc)]
use super::mlp::Inputs;

/// A belief the trainer holds: probabilities over the grid cells (grid layout, `f64`) and the
/// agent's cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// `b(s)` for every cell, `x`-major as the runtime lays beliefs out.
    pub probs: Vec<f64>,
    /// The agent's cell.
    pub agent: Cell,
}

impl State {
    /// The state seen through element `k` of `group`, applied to the whole environment about
    /// the grid's centre (agent and belief alike). The model is invariant under the group, so
    /// this is the same search, seen rotated or mirrored.
    pub fn transformed(&self, grid: Grid, group: Symmetry, k: usize) -> State {
        let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
        // Doubled coordinates about the centre are integers whatever the parity of the sides.
        let map = |x: u16, y: u16| {
            let (dx, dy) = group.apply(k, 2 * i32::from(x) - (nx - 1), 2 * i32::from(y) - (ny - 1));
            Cell::new(((dx + nx - 1) / 2) as u16, ((dy + ny - 1) / 2) as u16)
        };
        let mut probs = vec![0.0; self.probs.len()];
        for (i, &p) in self.probs.iter().enumerate() {
            let c = grid.cell(i);
            probs[grid.index(map(c.x, c.y))] = p;
        }
        State {
            probs,
            agent: map(self.agent.x, self.agent.y),
        }
    }
}

/// Builds network inputs and lookahead probabilities for one case.
#[derive(Clone, Copy, Debug)]
pub struct Lookahead<'t> {
    case: Case,
    lik: Likelihood<'t, f64>,
}

/// Per-worker scratch of [`Lookahead`].
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    belief: Vec<f64>,
    grid: Vec<f32>,
}

impl<'t> Lookahead<'t> {
    /// The lookahead of `case` with the runtime's likelihood `lik`.
    pub fn new(case: Case, lik: Likelihood<'t, f64>) -> Self {
        Lookahead { case, lik }
    }

    /// The case.
    pub fn case(&self) -> &Case {
        &self.case
    }

    /// The runtime's likelihood.
    pub fn likelihood(&self) -> &Likelihood<'t, f64> {
        &self.lik
    }

    /// Width of a network input: `(2nx-1)(2ny-1)`.
    pub fn input_len(&self) -> usize {
        self.case.grid().offsets()
    }

    /// Width of the window of an input that a belief can fill: `nx` blocks of `2ny-1`
    /// (see [`Inputs`]).
    pub fn window_len(&self) -> usize {
        let grid = self.case.grid();
        usize::from(grid.nx()) * (2 * usize::from(grid.ny()) - 1)
    }

    /// Where the window of an agent at `agent` starts in the input.
    pub fn window_start(&self, agent: Cell) -> usize {
        let grid = self.case.grid();
        (usize::from(grid.nx()) - 1 - usize::from(agent.x)) * (2 * usize::from(grid.ny()) - 1)
    }

    /// Successors of one belief: 4 moves × hit values.
    pub fn slots(&self) -> usize {
        4 * self.case.hit_values()
    }

    /// The window start of each of `state`'s successors, in slot order (slot
    /// `m · hit_values + h`, as [`Self::write_successors`] lays them out): where a batch can
    /// place their rows before writing them.
    pub fn successor_window_starts(&self, state: &State) -> impl Iterator<Item = usize> + '_ {
        let (grid, hits) = (self.case.grid(), self.case.hit_values());
        let agent = state.agent;
        Action::ALL.into_iter().flat_map(move |action| {
            core::iter::repeat_n(self.window_start(grid.step_or_stay(agent, action)), hits)
        })
    }

    /// Writes the grid-layout values `grid_values`, seen from `agent`, into the window `x`;
    /// returns the window's start.
    fn scatter(&self, agent: Cell, grid_values: impl Iterator<Item = f32>, x: &mut [f32]) -> usize {
        let grid = self.case.grid();
        let ny = usize::from(grid.ny());
        let wy = 2 * ny - 1;
        // Source (sx, sy) is at input (nx-1 + sx - ax)·wy + (ny-1 + sy - ay): window row sx,
        // the belief's row in columns `column..column + ny`, zeros around it.
        let column = ny - 1 - usize::from(agent.y);
        let mut values = grid_values;
        let window = usize::from(grid.nx()) * wy;
        x[window..].fill(0.0);
        for row in x[..window].chunks_exact_mut(wy) {
            let (before, rest) = row.split_at_mut(column);
            let (belief, after) = rest.split_at_mut(ny);
            before.fill(0.0);
            after.fill(0.0);
            for (x, v) in belief.iter_mut().zip(&mut values) {
                *x = v;
            }
        }
        self.window_start(agent)
    }

    /// The network input of `state` (its own value `V(b)`) as a window (`window_len` wide)
    /// into `x`; returns its start.
    pub fn write_input(&self, state: &State, x: &mut [f32]) -> usize {
        self.scatter(state.agent, state.probs.iter().map(|&p| p as f32), x)
    }

    /// The runtime's view of `state`, in `scratch`.
    fn belief<'s>(&self, state: &State, scratch: &'s mut Vec<f64>) -> Result<Belief<'s, f64>> {
        scratch.clear();
        scratch.extend_from_slice(&state.probs);
        Belief::from_storage_checked(self.case.grid(), state.agent, scratch)
            .map_err(|e| invalid!("invalid belief: {e}"))
    }

    /// The inputs of the `slots()` successors of `state`: windows into `x`
    /// (`slots × window_len`, slot `m · hit_values + h`), their starts into `starts` and their
    /// probabilities `P(m, h)` (floored) into `p`.
    pub fn write_successors(
        &self,
        state: &State,
        x: &mut [f32],
        starts: &mut [usize],
        p: &mut [f64],
        scratch: &mut Scratch,
    ) -> Result<()> {
        let rows: [usize; 4 * MAX_HIT_VALUES] = core::array::from_fn(|j| j);
        self.write_successors_to(state, &rows[..self.slots()], x, starts, p, scratch)
    }

    /// [`Self::write_successors`] with slot `j`'s window in row `rows[j]` of `x` and its start
    /// in `starts[rows[j]]` (`p` stays in slot order): a batch can hold its rows in order of
    /// window start, which the network's first layer then reads in place.
    pub fn write_successors_to(
        &self,
        state: &State,
        rows: &[usize],
        x: &mut [f32],
        starts: &mut [usize],
        p: &mut [f64],
        scratch: &mut Scratch,
    ) -> Result<()> {
        let (window, hits) = (self.window_len(), self.case.hit_values());
        let grid = self.case.grid();
        scratch.grid.resize(grid.cells(), 0.0);
        let belief = self.belief(state, &mut scratch.belief)?;
        for (m, action) in Action::ALL.into_iter().enumerate() {
            let cell = grid.step_or_stay(state.agent, action);
            let joint = belief
                .joint_probabilities(&self.lik, cell)
                .map_err(|e| invalid!("lookahead: {e}"))?;
            for (h, &z) in joint[..hits].iter().enumerate() {
                let slot = m * hits + h;
                let floored = z.max(PROBABILITY_FLOOR);
                p[slot] = floored;
                belief
                    .write_scaled_successor(&self.lik, cell, h, 1.0 / floored, &mut scratch.grid)
                    .map_err(|e| invalid!("lookahead: {e}"))?;
                let r = rows[slot];
                let row = &mut x[r * window..(r + 1) * window];
                starts[r] = self.scatter(cell, scratch.grid.iter().copied(), row);
            }
        }
        Ok(())
    }

    /// `Q(m)` for the four moves from the successors' probabilities `p` and values `v`.
    pub fn q_values(&self, p: &[f64], v: &[f32]) -> [f64; 4] {
        let hits = self.case.hit_values();
        let mut q = [1.0f64; 4];
        for (m, q) in q.iter_mut().enumerate() {
            for h in 0..hits {
                *q += p[m * hits + h] * f64::from(v[m * hits + h]);
            }
        }
        q
    }
}

/// The move the runtime's value-network policy would take for `q`: the first within its tie
/// tolerance of the lowest.
pub fn best_move(q: &[f64; 4]) -> usize {
    first_within(q, VALUE_TIE_TOLERANCE, false).index()
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_host::policy::Tables;
    use plume_runtime::case::NamedCase;
    use plume_runtime::prior::initial_belief;

    #[test]
    fn successor_probabilities_and_inputs_are_the_runtimes() {
        let case = NamedCase::Isotropic7x7.case();
        let tables = Tables::<f64>::new(&case).unwrap();
        let lik = tables.likelihood();
        let look = Lookahead::new(case, lik);
        let mut storage = vec![0.0; case.grid().cells()];
        let b0 = initial_belief(&case, &lik, 1, &mut storage).unwrap();
        let state = State {
            probs: b0.probabilities().to_vec(),
            agent: b0.agent(),
        };
        let (n, slots) = (look.window_len(), look.slots());
        let mut x = vec![0.0f32; slots * n];
        let mut starts = vec![0; slots];
        let mut p = vec![0.0; slots];
        look.write_successors(&state, &mut x, &mut starts, &mut p, &mut Scratch::default())
            .unwrap();
        let hits = case.hit_values();
        for (m, action) in Action::ALL.into_iter().enumerate() {
            let cell = case.grid().step_or_stay(state.agent, action);
            // Found, or one of the hit branches: the probabilities sum to 1.
            let total: f64 = b0.p_end(cell) + p[m * hits..(m + 1) * hits].iter().sum::<f64>();
            assert!((total - 1.0).abs() < 1e-9, "{total}");
            for h in 0..hits {
                // The successor input is the runtime's Bayes update, seen from the new cell.
                let mut copy = state.probs.clone();
                let mut next =
                    Belief::from_storage_checked(case.grid(), state.agent, &mut copy).unwrap();
                next.observe(&lik, cell, h).unwrap();
                let mut expected = vec![0.0f32; n];
                let start = look.write_input(
                    &State {
                        probs: next.probabilities().to_vec(),
                        agent: cell,
                    },
                    &mut expected,
                );
                assert_eq!(starts[m * hits + h], start);
                let row = &x[(m * hits + h) * n..(m * hits + h + 1) * n];
                for (a, b) in row.iter().zip(&expected) {
                    assert!((a - b).abs() <= 1e-6, "{a} vs {b}");
                }
                assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn transforms_are_symmetries_of_the_grid() {
        let case = NamedCase::Isotropic7x7.case();
        let grid = case.grid();
        let probs: Vec<f64> = (0..grid.cells()).map(|i| i as f64).collect();
        let state = State {
            probs,
            agent: Cell::new(1, 2),
        };
        for k in 0..8 {
            let t = state.transformed(grid, Symmetry::D4, k);
            let mut sorted = t.probs.clone();
            sorted.sort_by(f64::total_cmp);
            assert_eq!(sorted, state.probs, "element {k} permutes the cells");
            // Distances between agent and cells are preserved.
            for i in 0..grid.cells() {
                let j = t.probs.iter().position(|&v| v == state.probs[i]).unwrap();
                assert_eq!(
                    grid.cell(i).manhattan(state.agent),
                    grid.cell(j).manhattan(t.agent)
                );
            }
        }
        assert_eq!(state.transformed(grid, Symmetry::D4, 0), state);
    }
}
