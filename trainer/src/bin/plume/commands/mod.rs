//! The subcommands' handlers, one module each: they call the library and format its reports.

pub(crate) mod api;
pub(crate) mod bench;
pub(crate) mod dqn;
pub(crate) mod eval;
pub(crate) mod export;
pub(crate) mod features;
pub(crate) mod import;
pub(crate) mod inspect;
pub(crate) mod perseus;
pub(crate) mod plot;
pub(crate) mod prune;
pub(crate) mod sweep;
