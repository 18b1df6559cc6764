//! What plume's programs on a host computer share, on top of the runtime: the trainer
//! (`plume`) and the ROS 2 node (`plume-bridge`) both stand on this crate, and neither on the
//! other.
//!
//! - [`case`]: a case name (`--case windy-detections`) resolved once into its
//!   [`NamedCase`](plume_runtime::case::NamedCase), with the error a user reads;
//! - [`policy`]: a policy name or file resolved once ([`PolicySpec`](policy::PolicySpec)),
//!   the likelihood tables a case needs ([`Tables`](policy::Tables)), and a
//!   [`Decider`](policy::Decider) that owns everything a robot needs to decide;
//! - [`rng`]: one reproducible random stream per (seed, episode, purpose);
//! - [`error`]: an error's chain on one line, for the typed errors of both;
//! - [`fs`]: the one atomic, synced file write that every output goes through;
//! - `cli` (feature `cli`): clap value parsers that resolve `--case` and `--policy` as the
//!   arguments are parsed, listing the known names in `--help`.
//!
//! The model itself stays in the runtime: nothing here computes a likelihood or a belief.

#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod case;
#[cfg(feature = "cli")]
pub mod cli;
pub mod error;
pub mod fs;
pub mod policy;
pub mod rng;
