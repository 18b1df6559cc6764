//! `plume bench train`: DQN training speed against a plain gemm product measured in the
//! same process.

use anyhow::Result;
use plume_trainer::dqn::{self, lookahead::Lookahead, train::Hyperparameters};

use crate::cli::*;

pub(crate) fn run_bench_train(args: BenchTrainArgs) -> Result<()> {
    let case = *args.case.case();
    let tables = plume_host::policy::Tables::<f64>::new(&case)?;
    let look = Lookahead::new(case, tables.likelihood());
    let sizes = if args.hidden.is_empty() {
        vec![vec![512, 512, 512], vec![64, 64]]
    } else {
        args.hidden.iter().map(|w| w.0.clone()).collect()
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let hidden = Hyperparameters::paper(&args.case).hidden[0];
    let rows = 64 * look.slots();
    let baseline = dqn::bench::gemm_baseline(rows, look.input_len(), hidden, 5);
    println!(
        "case {}, {} thread(s); baseline: one-thread gemm ({rows}x{}) . ({}x{hidden}) at {baseline:.1} GFLOP/s",
        args.case,
        pool.current_num_threads(),
        look.input_len(),
        look.input_len()
    );
    println!(
        "{:<16} {:>10} {:>10} {:>10} {:>14} {:>9} {:>12}",
        "hidden", "params", "s/iter", "GD steps/s", "transitions/s", "GFLOP/s", "x baseline"
    );
    for hidden in &sizes {
        let s = pool.install(|| dqn::bench::measure(&args.case, &look, hidden, args.iterations))?;
        let name = hidden
            .iter()
            .map(|w| w.to_string())
            .collect::<Vec<_>>()
            .join(",");
        println!(
            "{name:<16} {:>10} {:>10.4} {:>10.1} {:>14.0} {:>9.1} {:>12.2}",
            s.parameters,
            s.s_per_iteration,
            s.gd_steps_per_s,
            s.transitions_per_s,
            s.gflops,
            s.gflops / baseline
        );
    }
    Ok(())
}
