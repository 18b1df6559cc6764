//! plume's offline side (std): evaluate policies on the olfactory-search POMDP, compute
//! alpha-vector policies with Perseus and prune them to a budget ([`pbvi`]), train value networks
//! by model-based DQN ([`dqn`]), and plot.
//!
//! Everything about the model (likelihood, belief update, B0, policy decisions) comes from
//! `plume-runtime`; this crate adds what a robot does not need: many episodes in parallel, the
//! statistics the paper reports, plots and a command line (`plume`, in `src/bin/plume/`: the
//! flags in `cli.rs`, one module per command). What it shares with the ROS node (named cases,
//! policies resolved once, likelihood tables, random streams, atomic writes) is in
//! `plume-host`; its errors are typed ([`error`]).

pub mod dqn;
pub mod error;
pub mod eval;
pub mod io;
pub mod linalg;
pub mod pbvi;
pub mod plot;
pub mod sweep;

/// The worker pool of a command: `threads` workers, or one per core when `None`. Results do
/// not depend on the count; every parallel loop is made deterministic in its own right.
pub fn thread_pool(threads: Option<usize>) -> error::Result<rayon::ThreadPool> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n);
    }
    Ok(builder.build()?)
}
