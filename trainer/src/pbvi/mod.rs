//! Point-based value iteration: Perseus over beliefs collected by a heuristic, and pruning of
//! alpha-vector sets to a budget.
//!
//! A point-based solver approximates the optimal value by a piecewise-linear convex function
//! `V(b) = max_{α ∈ Γ} α · b` (paper, section 3.2) whose vectors act on the relative states
//! `u = source - agent` ([`RelativeModel`]); the runtime executes such a set from a policy
//! file ([`plume_runtime::policy::AlphaVectors`]). The olfactory search is undiscounted, and
//! these solvers need a discount `γ < 1` (0.95 to 0.98 in the paper); the values of a
//! written set are those of the discounted problem without shaping,
//! `-(1 - E[γ^T]) / (1 - γ)`.
//!
//! - [`beliefs`]: the belief set, along epsilon-greedy searches of a heuristic.
//! - [`perseus`]: backups and stages. [`solve`]: the solve with evaluation and early stop.
//! - [`prune`]: greedy maximum coverage to a vector budget.
//! - [`low_rank`]: the same vectors in fewer numbers, as a truncated SVD.
//! - [`basis`]: a subspace a solve keeps every vector in, so that it is written in low rank.

pub mod alpha_set;
pub mod basis;
pub mod beliefs;
pub mod low_rank;
pub mod model;
pub mod perseus;
pub mod prune;
pub mod solve;

pub use alpha_set::AlphaSet;
pub use basis::Basis;
pub use beliefs::{BeliefSet, Collection};
pub use low_rank::LowRankSet;
pub use model::RelativeModel;
