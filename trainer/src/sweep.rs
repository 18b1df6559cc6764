//! Training sweeps: one `plume train` command run over a grid of flag values (seeds, listed
//! hyperparameters), one run per array task, each in its own directory, and the runs ranked.
//!
//! A sweep directory holds `sweep.json` (the [`Sweep`]: the base command, the grid, the runs in
//! order, how runs are ranked) and, per run `K`, `run-K/` with the policy file, the trainer's
//! own outputs, `train.log`, and `manifest.json`, written last and atomically: a run has a
//! manifest only if it trained and was evaluated, so a failed or killed task is one without,
//! and rerunning just that task completes the sweep. Every run is evaluated on the same
//! searches (`rank.episodes`, `rank.seed`, apart from the training's own evaluations) so
//! that the ranking compares like with like.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Context, Result, bail, ensure};

/// `sweep.json`'s format.
pub const SWEEP_FORMAT: &str = "plume-sweep/1";
/// A run's manifest's format.
pub const MANIFEST_FORMAT: &str = "plume-sweep-run/1";
/// The most runs one sweep holds.
pub const MAX_RUNS: usize = 10_000;

/// How runs are evaluated for the ranking.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ranking {
    /// Searches per run.
    pub episodes: u64,
    /// Their seed.
    pub seed: u64,
}

/// One flag and the values the sweep gives it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Axis {
    /// The flag, without its dashes (`seed`, `learning-rate`).
    pub flag: String,
    /// Its values, as given.
    pub values: Vec<String>,
}

impl Axis {
    /// `FLAG=V1,V2,...`.
    pub fn parse(text: &str) -> std::result::Result<Axis, String> {
        let (flag, values) = text
            .split_once('=')
            .ok_or_else(|| format!("a sweep axis is FLAG=V1,V2,..., not {text:?}"))?;
        let flag = flag.trim().trim_start_matches("--").to_owned();
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_owned()).collect();
        if flag.is_empty() || values.iter().any(String::is_empty) {
            return Err(format!("a sweep axis is FLAG=V1,V2,..., not {text:?}"));
        }
        Ok(Axis { flag, values })
    }
}

/// One run: the flags it adds to the base command.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Run {
    /// Its task index, from 0.
    pub task: usize,
    /// `(flag, value)` per axis, in the axes' order.
    pub values: Vec<(String, String)>,
}

impl Run {
    /// The command-line arguments it adds.
    pub fn args(&self) -> Vec<String> {
        self.values
            .iter()
            .flat_map(|(flag, value)| [format!("--{flag}"), value.clone()])
            .collect()
    }
}

/// A sweep: what `sweep.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    /// [`SWEEP_FORMAT`].
    pub format: String,
    /// The `plume` arguments every run shares (`train dqn --case ...`), without `--out`.
    pub base: Vec<String>,
    /// The case (the base's `--case`), which the ranking evaluates on.
    pub case: String,
    /// The grid.
    pub axes: Vec<Axis>,
    /// Every combination, the first axis slowest.
    pub runs: Vec<Run>,
    /// How runs are ranked.
    pub rank: Ranking,
}

impl Sweep {
    /// The sweep of `base` over the grid `axes`.
    pub fn plan(base: Vec<String>, axes: Vec<Axis>, rank: Ranking) -> Result<Sweep> {
        ensure!(
            matches!(base.first().map(String::as_str), Some("train"))
                && matches!(
                    base.get(1).map(String::as_str),
                    Some("dqn" | "perseus" | "api")
                ),
            "a sweep runs `train dqn`, `train perseus` or `train api`, not {:?}",
            base.join(" ")
        );
        let given = |flag: &str| {
            base.iter()
                .any(|a| a == &format!("--{flag}") || a.starts_with(&format!("--{flag}=")))
        };
        for reserved in ["out", "out-i8", "log", "plot", "quiet"] {
            ensure!(
                !given(reserved),
                "--{reserved} is the sweep's to set (each run writes into its own directory)"
            );
        }
        let case = base
            .iter()
            .position(|a| a == "--case")
            .and_then(|i| base.get(i + 1))
            .cloned()
            .or_else(|| {
                base.iter()
                    .find_map(|a| a.strip_prefix("--case=").map(str::to_owned))
            })
            .context("the training command needs its --case")?;
        ensure!(
            !axes.is_empty(),
            "a sweep needs at least one --vary FLAG=V1,V2,..."
        );
        for (i, axis) in axes.iter().enumerate() {
            ensure!(
                !given(&axis.flag),
                "--{} is both in the command and varied",
                axis.flag
            );
            ensure!(
                axes[..i].iter().all(|a| a.flag != axis.flag),
                "--{} is varied twice",
                axis.flag
            );
        }
        let total = axes
            .iter()
            .try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
            .filter(|&n| n <= MAX_RUNS)
            .with_context(|| format!("a sweep holds at most {MAX_RUNS} runs"))?;
        let runs = (0..total)
            .map(|task| {
                // Mixed radix, the first axis slowest.
                let mut rest = task;
                let mut values = vec![(String::new(), String::new()); axes.len()];
                for (slot, axis) in values.iter_mut().zip(&axes).rev() {
                    let n = axis.values.len();
                    *slot = (axis.flag.clone(), axis.values[rest % n].clone());
                    rest /= n;
                }
                Run { task, values }
            })
            .collect();
        Ok(Sweep {
            format: SWEEP_FORMAT.to_owned(),
            base,
            case,
            axes,
            runs,
            rank,
        })
    }

    /// `DIR/sweep.json`.
    pub fn file(dir: &Path) -> PathBuf {
        dir.join("sweep.json")
    }

    /// Run `task`'s directory.
    pub fn run_dir(dir: &Path, task: usize) -> PathBuf {
        dir.join(format!("run-{task}"))
    }

    /// Writes `DIR/sweep.json` (atomically), refusing to replace another sweep's.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = Sweep::file(dir);
        if path.exists() {
            let existing = Sweep::read(dir)?;
            ensure!(
                existing == *self,
                "{} holds another sweep: give a new directory",
                path.display()
            );
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        crate::io::json::write(&path, self)
    }

    /// Reads `DIR/sweep.json`.
    pub fn read(dir: &Path) -> Result<Sweep> {
        crate::io::json::read(&Sweep::file(dir), SWEEP_FORMAT, "sweep file")
    }

    /// Run `task`, or why there is none.
    pub fn run(&self, task: usize) -> Result<&Run> {
        match self.runs.get(task) {
            Some(run) => Ok(run),
            None => bail!(
                "the sweep has runs 0 to {}, not {task}",
                self.runs.len().saturating_sub(1)
            ),
        }
    }
}

/// What a finished run writes last.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// The run.
    pub run: Run,
    /// The whole `plume` command it trained with.
    pub command: Vec<String>,
    /// Its policy file, relative to the run's directory.
    pub policy: String,
    /// Seconds the training took.
    pub training_s: f64,
    /// The ranking evaluation (`plume eval --json` of the policy).
    pub evaluation: serde_json::Value,
}

impl Manifest {
    /// `RUN_DIR/manifest.json`.
    pub fn file(run_dir: &Path) -> PathBuf {
        run_dir.join("manifest.json")
    }

    /// Writes it, atomically.
    pub fn write(&self, run_dir: &Path) -> Result<()> {
        crate::io::json::write(&Manifest::file(run_dir), self)
    }

    /// Reads a run's manifest; `None` if the run has none (not finished).
    pub fn read(run_dir: &Path) -> Result<Option<Manifest>> {
        let path = Manifest::file(run_dir);
        if !path.exists() {
            return Ok(None);
        }
        crate::io::json::read(&path, MANIFEST_FORMAT, "run manifest").map(Some)
    }

    fn figure(&self, key: &str) -> f64 {
        self.evaluation[key].as_f64().unwrap_or(f64::NAN)
    }
}

/// The finished runs of a sweep, best first, and the tasks without a manifest.
#[derive(Clone, Debug)]
pub struct Ranked {
    /// The sweep.
    pub sweep: Sweep,
    /// Finished runs, by Mean T (a run whose Mean T is not a number last).
    pub runs: Vec<Manifest>,
    /// Tasks with no manifest (failed, cancelled, or not run yet).
    pub missing: Vec<usize>,
}

/// Collects the manifests of the sweep in `dir`.
pub fn collect(dir: &Path) -> Result<Ranked> {
    let sweep = Sweep::read(dir)?;
    let mut runs = Vec::new();
    let mut missing = Vec::new();
    for run in &sweep.runs {
        let run_dir = Sweep::run_dir(dir, run.task);
        match Manifest::read(&run_dir)? {
            Some(m) => {
                ensure!(
                    m.run == *run,
                    "{} is not task {}'s run: {:?}",
                    Manifest::file(&run_dir).display(),
                    run.task,
                    m.run.values
                );
                runs.push(m);
            }
            None => missing.push(run.task),
        }
    }
    runs.sort_by(|a, b| {
        let key = |m: &Manifest| {
            let t = m.figure("mean_t");
            (t.is_nan(), if t.is_nan() { 0.0 } else { t })
        };
        key(a)
            .partial_cmp(&key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(Ranked {
        sweep,
        runs,
        missing,
    })
}

impl Ranked {
    fn header(&self) -> Vec<String> {
        let mut header = vec!["rank".to_owned(), "task".to_owned()];
        header.extend(self.sweep.axes.iter().map(|a| a.flag.clone()));
        header.extend(
            ["mean_t", "mean_t_stderr", "p_fail", "training_s", "policy"].map(str::to_owned),
        );
        header
    }

    fn rows(&self) -> Vec<Vec<String>> {
        self.runs
            .iter()
            .enumerate()
            .map(|(rank, m)| {
                let mut row = vec![(rank + 1).to_string(), m.run.task.to_string()];
                row.extend(m.run.values.iter().map(|(_, v)| v.clone()));
                row.push(format!("{:.4}", m.figure("mean_t")));
                row.push(format!("{:.4}", m.figure("mean_t_stderr")));
                row.push(format!("{:.3e}", m.figure("p_fail")));
                row.push(format!("{:.1}", m.training_s));
                row.push(format!("run-{}/{}", m.run.task, m.policy));
                row
            })
            .collect()
    }

    /// The table as CSV (a header line, then a line per finished run, best first).
    pub fn csv(&self) -> String {
        let quote = |v: &String| {
            if v.contains([',', '"', '\n']) {
                format!("\"{}\"", v.replace('"', "\"\""))
            } else {
                v.clone()
            }
        };
        std::iter::once(self.header())
            .chain(self.rows())
            .map(|row| row.iter().map(quote).collect::<Vec<_>>().join(",") + "\n")
            .collect()
    }

    /// The table in Markdown, with what it ranks by.
    pub fn markdown(&self) -> String {
        let header = self.header();
        let mut text = format!(
            "Ranked by Mean T over {} searches (seed {}) on {}; {} of {} runs finished.\n\n",
            self.sweep.rank.episodes,
            self.sweep.rank.seed,
            self.sweep.case,
            self.runs.len(),
            self.sweep.runs.len()
        );
        text += &format!("| {} |\n", header.join(" | "));
        text += &format!("|{}\n", "---|".repeat(header.len()));
        for row in self.rows() {
            text += &format!("| {} |\n", row.join(" | "));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base(args: &str) -> Vec<String> {
        args.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn a_grid_is_every_combination_first_axis_slowest() {
        let rank = Ranking {
            episodes: 10,
            seed: 9,
        };
        let axes = vec![
            Axis::parse("seed=0,1").unwrap(),
            Axis::parse("--learning-rate=1e-3,5e-4,1e-4").unwrap(),
        ];
        let sweep = Sweep::plan(base("train dqn --case isotropic-7x7"), axes, rank).unwrap();
        assert_eq!(sweep.case, "isotropic-7x7");
        assert_eq!(sweep.runs.len(), 6);
        assert_eq!(sweep.runs[4].args(), base("--seed 1 --learning-rate 5e-4"));
        for bad in [
            "train dqn --case c --out x",
            "train dqn --case c --seed 3",
            "train dqn",
            "eval --case c",
        ] {
            let axes = vec![Axis::parse("seed=0,1").unwrap()];
            assert!(Sweep::plan(base(bad), axes, rank).is_err(), "{bad}");
        }
        assert!(Axis::parse("seed").is_err());
        assert!(Axis::parse("seed=1,,2").is_err());
    }
}
