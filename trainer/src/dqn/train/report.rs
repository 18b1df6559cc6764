//! A run's records, as CSV and as a learning curve.

use super::*;

/// Writes every record as CSV: `iteration,loss,epsilon,episodes,elapsed_s,mean_t,
/// mean_t_stderr,p_fail` (the last three empty where the network was not evaluated).
pub fn write_log(path: &Path, records: &[Record]) -> Result<()> {
    use std::io::Write;
    // Rewritten whole at every checkpoint: atomically, so a crash keeps the previous log.
    let mut out = plume_host::fs::AtomicFile::create(path)?;
    writeln!(
        out,
        "iteration,loss,epsilon,episodes,elapsed_s,mean_t,mean_t_stderr,p_fail"
    )?;
    for r in records {
        write!(
            out,
            "{},{:.6e},{:.6},{},{:.2}",
            r.iteration, r.loss, r.epsilon, r.episodes, r.elapsed_s
        )?;
        match r.evaluation {
            Some(e) => writeln!(
                out,
                ",{:.4},{:.4},{:.3e}",
                e.mean_t, e.mean_t_stderr, e.p_fail
            )?,
            None => writeln!(out, ",,,")?,
        }
    }
    Ok(out.commit()?)
}

/// The learning curve: evaluated Mean T against iterations.
pub fn plot_curve(path: &Path, case_name: &str, records: &[Record], episodes: u64) -> Result<()> {
    let points: Vec<(f64, f64)> = records
        .iter()
        .filter_map(|r| r.evaluation.map(|e| (r.iteration as f64, e.mean_t)))
        .collect();
    let label = format!("Mean T, {episodes} episodes (marginal, fixed seed)");
    crate::plot::learning_curve(
        path,
        &format!("DQN on {case_name}"),
        "iteration",
        "Mean T (steps)",
        &[crate::plot::Series {
            label: &label,
            points: &points,
        }],
    )
}
