//! Value networks trained by model-based DQN (the paper's Algorithm 1).
//!
//! A network `V(b; w)` estimates the expected number of steps left from belief `b`; its policy
//! moves to minimise `Q(m) = 1 + Σ_h P(m, h) V(b'_{m,h})`. Training fits `V` to the one-step
//! lookahead of a delayed copy of itself on beliefs visited by its own (ε-greedy) searches, with
//! the transition probabilities known exactly from the model.
//!
//! - [`mlp`]: the network, its gradient and Adam, over `gemm`.
//! - [`lookahead`]: successor beliefs and their probabilities, from the runtime.
//! - [`train`]: the training loop, its schedule and resumable checkpoints.
//! - [`api`]: approximate policy iteration seeded by a heuristic (fit `V` to a policy's own
//!   measured steps to go, act by lookahead on it, repeat).
//! - [`features`]: fitted value iteration of a small network over belief features, seeded
//!   by a heuristic's searches.
//! - [`search`]: direct policy search (cross-entropy method) over a linear value of belief
//!   features, from space-aware infotaxis' own value.
//! - [`bench`](mod@bench): training speed on this machine (`plume bench train`).

pub mod api;
pub mod bench;
pub mod features;
pub mod lookahead;
pub mod mlp;
pub mod search;
pub mod train;
