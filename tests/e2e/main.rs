//! plume's end-to-end tests: one binary, one module per concern.

mod belief_invariants;
mod bessel;
mod evaluator;
mod reference_model;
mod reference_policies;
