//! Files plume reads and writes: its own policy files and JSON files, and the formats of other
//! tools (OTTO's Keras weights, Cassandra's `.pomdp`, APPL SARSOP's `.policy`).

pub mod json;
pub mod otto_keras;
pub mod policy_file;
pub mod pomdp_export;
pub mod sarsop_policy;
