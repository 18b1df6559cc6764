//! plume's end-to-end tests: one binary, one module per concern.

mod alpha_vectors;
mod belief_invariants;
mod bessel;
mod bridge_sessions;
mod bundled_policies;
mod evaluator;
mod policy_files;
mod pomdp_export;
mod reference_model;
mod reference_policies;
mod value_network;
