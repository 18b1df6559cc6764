//! The POMDP the solvers back up: states are the relative positions `u = source - agent`.
//!
//! A state is an index of the agent-centred layout of the policy files and of the runtime's
//! likelihood table: `(ux + nx-1)(2ny-1) + uy + ny-1`, with the centre `u = 0` the terminal
//! "found" state. In these coordinates the problem is translation-invariant:
//!
//! - a move by `δ` maps `u` to `u - δ` (a shift of the state grid); a move that would take `u`
//!   out of the relative domain leaves it unchanged, as in `plume export pomdp`, so that a
//!   solution computed here and an APPL SARSOP solution of the exported file solve the same
//!   POMDP;
//! - observing `h` multiplies the belief element-wise by `Pr(h | u)`, taken from the runtime's
//!   [`Likelihood`] (the one implementation of the model);
//! - every step costs 1 until the centre is entered; the centre is absorbing and free.
//!
//! With potential-based shaping (Ng, Harada & Russell 1999) the reward of a move from `u` to
//! `u'` is `-1 + γ φ(u') - φ(u)` with `φ(u) = -c |u|₁`, which rewards moving toward the source
//! (the paper's appendix C.2 prints the opposite sign). `φ(0) = 0`, so the optimal policy is
//! unchanged; the shaped value is `V' = V - φ`, and [`RelativeModel::unshape`] turns shaped
//! vectors back into values of the original problem.

use crate::error::{Result, ensure};
use plume_runtime::case::Case;
use plume_runtime::grid::{Action, Cell};
use plume_runtime::model::Likelihood;

/// The relative-position POMDP of a case, with its discount and shaping, in `f32`.
#[derive(Clone, Debug)]
pub struct RelativeModel {
    case: Case,
    states: usize,
    centre: usize,
    hit_values: usize,
    gamma: f32,
    shaping: f32,
    /// `Pr(h | u)`, `hit_values` planes of `states`; 0 at the centre.
    observation: Vec<f32>,
    /// Where each action takes each state.
    successor: [Vec<u32>; 4],
    /// The shaped reward of each action from each state (0 from the centre).
    reward: [Vec<f32>; 4],
    /// `|u|₁` per state.
    distance: Vec<f32>,
}

impl RelativeModel {
    /// The model of `case` with discount `gamma` in `(0, 1)` and shaping constant `shaping >= 0`.
    pub fn new(case: &Case, gamma: f64, shaping: f64) -> Result<RelativeModel> {
        ensure!(
            gamma > 0.0 && gamma < 1.0,
            "the discount must be in (0, 1), not {gamma}: point-based value iteration needs \
             gamma < 1"
        );
        ensure!(
            shaping.is_finite() && shaping >= 0.0,
            "the shaping constant must be finite and >= 0, not {shaping}"
        );
        let grid = case.grid();
        let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
        let (wx, wy) = (2 * nx - 1, 2 * ny - 1);
        let states = grid.offsets();
        let centre = ((nx - 1) * wy + ny - 1) as usize;
        let hit_values = case.hit_values();
        let mut table = vec![0.0f64; Likelihood::<f64>::table_len(case)];
        let lik = Likelihood::build(case, &mut table)?;
        let offset_of = |k: usize| ((k as i64) / wy - (nx - 1), (k as i64) % wy - (ny - 1));
        let mut observation = vec![0.0f32; hit_values * states];
        for k in 0..states {
            let (ux, uy) = offset_of(k);
            // Any agent and source cells `u` apart: the likelihood depends on `u` only.
            let agent = Cell::new((-ux).max(0) as u16, (-uy).max(0) as u16);
            let source = Cell::new(
                (i64::from(agent.x) + ux) as u16,
                (i64::from(agent.y) + uy) as u16,
            );
            for h in 0..hit_values {
                let p = lik
                    .get(h, agent, source)
                    .expect("both cells are on the grid");
                observation[h * states + k] = p as f32;
            }
        }
        let distance: Vec<f32> = (0..states)
            .map(|k| {
                let (ux, uy) = offset_of(k);
                (ux.abs() + uy.abs()) as f32
            })
            .collect();
        let successor = Action::ALL.map(|action| {
            let (dx, dy) = action.delta();
            (0..states)
                .map(|k| {
                    let (ux, uy) = offset_of(k);
                    let (vx, vy) = (ux - i64::from(dx), uy - i64::from(dy));
                    if k == centre || vx.abs() > nx - 1 || vy.abs() > ny - 1 {
                        k as u32
                    } else {
                        ((vx + nx - 1) * wy + vy + ny - 1) as u32
                    }
                })
                .collect::<Vec<u32>>()
        });
        debug_assert_eq!(wx * wy, states as i64);
        let (gamma, shaping) = (gamma as f32, shaping as f32);
        let reward = std::array::from_fn(|a| {
            (0..states)
                .map(|k| {
                    if k == centre {
                        0.0
                    } else {
                        let next = successor[a][k] as usize;
                        -1.0 + shaping * (distance[k] - gamma * distance[next])
                    }
                })
                .collect()
        });
        Ok(RelativeModel {
            case: *case,
            states,
            centre,
            hit_values,
            gamma,
            shaping,
            observation,
            successor,
            reward,
            distance,
        })
    }

    /// The case.
    pub fn case(&self) -> &Case {
        &self.case
    }

    /// Number of states, `(2nx-1)(2ny-1)`.
    pub fn states(&self) -> usize {
        self.states
    }

    /// The terminal state `u = 0`.
    pub fn centre(&self) -> usize {
        self.centre
    }

    /// Number of hit values.
    pub fn hit_values(&self) -> usize {
        self.hit_values
    }

    /// The discount.
    pub fn gamma(&self) -> f32 {
        self.gamma
    }

    /// The shaping constant `c`.
    pub fn shaping(&self) -> f32 {
        self.shaping
    }

    /// `Pr(h | u)` over the states.
    pub fn observation(&self, h: usize) -> &[f32] {
        &self.observation[h * self.states..(h + 1) * self.states]
    }

    /// Where `action` takes each state.
    pub fn successor(&self, action: usize) -> &[u32] {
        &self.successor[action]
    }

    /// The shaped reward of `action` from each state.
    pub fn reward(&self, action: usize) -> &[f32] {
        &self.reward[action]
    }

    /// The belief after `action`, before its observation: `belief` pushed through the move.
    pub fn push_forward(&self, action: usize, belief: &[f32], out: &mut [f32]) {
        out.fill(0.0);
        for (&p, &next) in belief.iter().zip(&self.successor[action]) {
            out[next as usize] += p;
        }
    }

    /// A vector that is a lower bound of every shaped value: the worst reward forever,
    /// `min r / (1 - γ)`, Perseus's usual start.
    pub fn lower_bound(&self) -> Vec<f32> {
        let worst = self
            .reward
            .iter()
            .flat_map(|r| r.iter().enumerate())
            .filter(|&(k, _)| k != self.centre)
            .map(|(_, &r)| r)
            .fold(0.0f32, f32::min);
        let mut v = vec![worst / (1.0 - self.gamma); self.states];
        v[self.centre] = 0.0;
        v
    }

    /// The shaped values of the four blind policies, each repeating one action forever
    /// (Hauskrecht 2000): `α_a(u) = r_a(u) + γ α_a(T_a u)`, 0 at the centre, and
    /// `r_a(u) / (1 - γ)` where the move leaves `u` unchanged. Each is the value of a policy,
    /// so their maximum is a lower bound of the optimal value, and a far tighter start than
    /// [`RelativeModel::lower_bound`]: that one charges the worst shaped reward (a move away
    /// from the source) forever, while a blind policy pays a step a move (less, shaped, toward
    /// the source) and finds the source when it lies on its line.
    pub fn blind_vectors(&self) -> [Vec<f32>; 4] {
        let gamma = f64::from(self.gamma);
        std::array::from_fn(|a| {
            let (successor, reward) = (&self.successor[a], &self.reward[a]);
            let mut value: Vec<Option<f64>> = vec![None; self.states];
            value[self.centre] = Some(0.0);
            // A move in a fixed direction changes `u` until the centre or the domain's edge:
            // every chain ends at the centre or at a state the move leaves unchanged.
            let mut chain = Vec::new();
            for start in 0..self.states {
                let mut k = start;
                let mut end = loop {
                    if let Some(v) = value[k] {
                        break v;
                    }
                    let next = successor[k] as usize;
                    if next == k {
                        break f64::from(reward[k]) / (1.0 - gamma);
                    }
                    chain.push(k);
                    k = next;
                };
                value[k] = Some(end);
                while let Some(j) = chain.pop() {
                    end = f64::from(reward[j]) + gamma * end;
                    value[j] = Some(end);
                }
            }
            value
                .into_iter()
                .map(|v| v.expect("every chain was walked") as f32)
                .collect()
        })
    }

    /// `|u|₁` per state: the shaping potential is `-c` times it.
    pub fn distance(&self) -> &[f32] {
        &self.distance
    }

    /// A shaped vector as a value of the original problem: `α = α' + φ = α' - c |u|₁`.
    pub fn unshape(&self, vector: &mut [f32]) {
        for (v, &d) in vector.iter_mut().zip(&self.distance) {
            *v -= self.shaping * d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_runtime::case::Preset;

    #[test]
    fn observation_planes_are_distributions() {
        let model = RelativeModel::new(&Preset::IsotropicSmall.case(), 0.95, 0.5).unwrap();
        for k in 0..model.states() {
            let total: f32 = (0..model.hit_values())
                .map(|h| model.observation(h)[k])
                .sum();
            if k == model.centre() {
                assert_eq!(total, 0.0);
            } else {
                assert!((total - 1.0).abs() < 1e-5, "state {k}: {total}");
            }
        }
    }

    #[test]
    fn moves_shift_the_relative_position() {
        let model = RelativeModel::new(&Preset::IsotropicSmall.case(), 0.95, 0.0).unwrap();
        let wy = 37;
        let centre = model.centre();
        // Source one cell ahead in +x: moving +x (action 1) finds it.
        assert_eq!(model.successor(1)[centre + wy] as usize, centre);
        assert_eq!(model.successor(0)[centre + wy] as usize, centre + 2 * wy);
        // The edge of the relative domain keeps the state.
        assert_eq!(
            model.successor(0)[model.states() - 1] as usize,
            model.states() - 1
        );
        assert!((model.reward(1)[centre + wy] + 1.0).abs() < 1e-6);
    }

    #[test]
    fn shaping_rewards_approach() {
        let model = RelativeModel::new(&Preset::IsotropicSmall.case(), 0.9, 1.0).unwrap();
        let k = model.centre() + 3 * 37;
        // Toward the source (+x): -1 + (3 - 0.9 * 2); away: -1 + (3 - 0.9 * 4).
        assert!((model.reward(1)[k] - (-1.0 + 3.0 - 1.8)).abs() < 1e-6);
        assert!((model.reward(0)[k] - (-1.0 + 3.0 - 3.6)).abs() < 1e-6);
        let bound = model.lower_bound();
        assert!(bound.iter().all(|&v| v <= 0.0));
        assert!(RelativeModel::new(&Preset::IsotropicSmall.case(), 1.0, 0.0).is_err());
    }

    #[test]
    fn blind_vectors_are_the_discounted_returns_of_repeating_a_move() {
        let model = RelativeModel::new(&Preset::IsotropicSmall.case(), 0.9, 1.0).unwrap();
        let gamma = f64::from(model.gamma());
        let bound = model.lower_bound();
        for (a, vector) in model.blind_vectors().iter().enumerate() {
            assert_eq!(vector[model.centre()], 0.0);
            for (k, &value) in vector.iter().enumerate() {
                // The return summed move by move; 0.9^400 is below 1e-18.
                let (mut u, mut discount, mut sum) = (k, 1.0, 0.0);
                for _ in 0..400 {
                    if u == model.centre() {
                        break;
                    }
                    sum += discount * f64::from(model.reward(a)[u]);
                    discount *= gamma;
                    u = model.successor(a)[u] as usize;
                }
                assert!(
                    (f64::from(value) - sum).abs() <= 1e-4 * sum.abs().max(1.0),
                    "action {a}, state {k}: {value} against {sum}"
                );
                assert!(
                    value >= bound[k],
                    "a policy's value is above the worst bound"
                );
            }
        }
        // Unshaped, three cells toward the source cost three steps; a move away ends at the
        // domain's edge and pays a step forever.
        let model = RelativeModel::new(&Preset::IsotropicSmall.case(), 0.9, 0.0).unwrap();
        let k = model.centre() + 3 * 37;
        let blind = model.blind_vectors();
        assert!((blind[1][k] - -(1.0 + 0.9 + 0.81)).abs() < 1e-5);
        assert!((blind[0][k] - -10.0).abs() < 1e-4);
    }
}
