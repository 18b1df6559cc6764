//! Sharded evaluation: shard `I` of `N` runs a run's `I`-th of `N` disjoint episode ranges and
//! writes a part file; merging the `N` parts gives the whole run's report, bit for bit.
//!
//! That holds because episode `i` draws only from streams seeded by `(seed, i)`, whatever else
//! runs, and because a part keeps the run's exact sums ([`Accumulator`], fixed-point
//! integers) rather than its figures: merged sums are the whole run's sums, in any order.
//!
//! A part names everything its episodes depend on: the plume version, the case (its name and
//! its parameters), the policy (its name and, for a file, a digest of its bytes), the
//! comparison policy, mode, precision, seed and the run's episode count, and which shard it is
//! (index, count, its episode range). [`merge`] refuses parts that disagree on any of these,
//! overlap, or leave a range uncovered, naming the part; a part is written atomically, so a
//! killed shard leaves no part at all rather than half of one, and merge reports it missing.

use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Accumulator, EvalReport, RunLabels, Summary};
use crate::error::{Error, Result, bail, ensure};
use plume_host::policy::PolicySpec;

/// The part file's format, first in every part.
pub const PART_FORMAT: &str = "plume-eval-part/1";

/// Shard `index` (from 0) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which, from 0 (a Slurm array's task id).
    pub index: u64,
    /// Of how many.
    pub count: u64,
}

impl Shard {
    /// The whole run as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// `I/N`, with `0 <= I < N`.
    pub fn parse(text: &str) -> std::result::Result<Shard, String> {
        let (index, count) = text
            .split_once('/')
            .ok_or_else(|| format!("a shard is I/N (from 0/N to N-1/N), not {text:?}"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u64>()
                .map_err(|_| format!("a shard is I/N with whole numbers, not {text:?}"))
        };
        let shard = Shard {
            index: parse(index)?,
            count: parse(count)?,
        };
        if shard.count == 0 || shard.index >= shard.count {
            return Err(format!(
                "shard {text}: the index runs from 0 to N-1 (N at least 1)"
            ));
        }
        Ok(shard)
    }

    /// This shard's episodes of a run of `episodes`: `[I E / N, (I + 1) E / N)`, so that the
    /// `N` shards cover the run once and differ in size by at most one episode.
    pub fn episodes(&self, episodes: u64) -> Range<u64> {
        let at = |i: u64| (u128::from(i) * u128::from(episodes) / u128::from(self.count)) as u64;
        at(self.index)..at(self.index + 1)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What one shard writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    /// [`PART_FORMAT`].
    pub format: String,
    /// The plume version that ran it.
    pub plume: String,
    /// Names and settings.
    pub labels: RunLabels,
    /// The case's parameters (grid, start, hit model, `Tmax`).
    pub case: serde_json::Value,
    /// `crc32 XXXXXXXX, N bytes` of the policy file, if the policy is one.
    pub policy_digest: Option<String>,
    /// The same of the comparison policy's file.
    pub compare_digest: Option<String>,
    /// The whole run's episodes.
    pub episodes: u64,
    /// Which shard.
    pub shard: Shard,
    /// Its episodes.
    pub range: Range<u64>,
    /// Its wall-clock seconds.
    pub wall_s: f64,
    /// Its exact sums.
    pub sums: Accumulator,
}

fn digest(policy: &PolicySpec<'_>) -> Option<String> {
    match policy {
        PolicySpec::Heuristic(_) | PolicySpec::TwoStep(_) => None,
        PolicySpec::File(loaded) => Some(format!(
            "crc32 {:08x}, {} bytes{}",
            plume_runtime::file::crc32(loaded.bytes),
            loaded.bytes.len(),
            if loaded.two_step { ", two-step" } else { "" }
        )),
    }
}

impl Part {
    /// The part of `report`, which ran `shard`'s episodes.
    pub fn of(report: &EvalReport<'_>, shard: Shard) -> Result<Part> {
        let config = &report.config;
        let range = shard.episodes(config.episodes);
        ensure!(
            report.sums.episodes() == range.end - range.start,
            "the report holds {} episodes, shard {shard} has {}",
            report.sums.episodes(),
            range.end - range.start
        );
        Ok(Part {
            format: PART_FORMAT.to_owned(),
            plume: env!("CARGO_PKG_VERSION").to_owned(),
            labels: report.labels(),
            case: serde_json::to_value(plume_runtime::file::CaseSpec::of(config.case.case()))?,
            policy_digest: digest(&config.policy),
            compare_digest: config.compare.as_ref().and_then(digest),
            episodes: config.episodes,
            shard,
            range,
            wall_s: report.wall_s,
            sums: report.sums.clone(),
        })
    }

    /// Writes the part to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::io::json::write(path, self)
    }

    /// Reads a part file.
    pub fn read(path: &Path) -> Result<Part> {
        crate::io::json::read(path, PART_FORMAT, "part file")
    }
}

/// The merged run.
#[derive(Clone, Debug)]
pub struct Merged {
    /// Names and settings.
    pub labels: RunLabels,
    /// The whole run's statistics: those an unsharded run reports, bit for bit.
    pub summary: Summary,
    /// The parts' wall-clock seconds, summed (the work, not the elapsed time).
    pub wall_s: f64,
}

/// Merges `parts` (each with the name it is reported by, such as its path): every shard of one
/// run, once.
pub fn merge(parts: &[(String, Part)]) -> Result<Merged> {
    let Some((first_name, first)) = parts.first() else {
        bail!("no parts to merge");
    };
    let mut by_index: Vec<Option<&str>> = vec![None; first.shard.count.min(1 << 20) as usize];
    ensure!(
        first.shard.count as usize == by_index.len(),
        "{first_name}: {} shards is more than merge takes",
        first.shard.count
    );
    let mut sums = Accumulator::default();
    let mut wall_s = 0.0;
    for (name, part) in parts {
        // Everything the episodes depend on, as the first part has it.
        let disagree = |what: &str, theirs: String, ours: String| -> Error {
            crate::error::invalid!(
                "{name}: {what} {theirs} where {first_name} has {ours}: not shards of one run"
            )
        };
        macro_rules! same {
            ($what:expr, $field:expr) => {
                if $field(part) != $field(first) {
                    return Err(disagree(
                        $what,
                        format!("{:?}", $field(part)),
                        format!("{:?}", $field(first)),
                    ));
                }
            };
        }
        same!("plume version", |p: &Part| p.plume.clone());
        same!("case", |p: &Part| p.labels.case.clone());
        same!("case parameters", |p: &Part| p.case.to_string());
        same!("policy", |p: &Part| p.labels.policy.clone());
        same!("policy file", |p: &Part| p.policy_digest.clone());
        same!("comparison policy", |p: &Part| p.labels.compare.clone());
        same!("comparison policy file", |p: &Part| p
            .compare_digest
            .clone());
        same!("mode", |p: &Part| p.labels.mode);
        same!("precision", |p: &Part| p.labels.precision);
        same!("seed", |p: &Part| p.labels.seed);
        same!("episode count", |p: &Part| p.episodes);
        same!("shard count", |p: &Part| p.shard.count);
        let shard = part.shard;
        ensure!(
            shard.index < shard.count && part.range == shard.episodes(part.episodes),
            "{name}: shard {shard} of {} episodes is episodes {:?}, not {:?}",
            part.episodes,
            shard.episodes(part.episodes),
            part.range
        );
        ensure!(
            part.sums.episodes() == part.range.end - part.range.start,
            "{name}: holds {} episodes where shard {shard} has {}",
            part.sums.episodes(),
            part.range.end - part.range.start
        );
        let slot = &mut by_index[shard.index as usize];
        if let Some(other) = slot {
            bail!("{name} and {other} are both shard {shard}");
        }
        *slot = Some(name);
        sums.merge(&part.sums);
        wall_s += part.wall_s;
    }
    let missing: Vec<String> = by_index
        .iter()
        .enumerate()
        .filter(|(_, name)| name.is_none())
        .map(|(i, _)| {
            let shard = Shard {
                index: i as u64,
                count: first.shard.count,
            };
            format!("{shard} (episodes {:?})", shard.episodes(first.episodes))
        })
        .collect();
    ensure!(
        missing.is_empty(),
        "{} of {} shards missing: {}",
        missing.len(),
        first.shard.count,
        missing.join(", ")
    );
    let physical = first.labels.mode == super::Mode::Physical;
    Ok(Merged {
        labels: first.labels.clone(),
        summary: sums.summary(physical),
        wall_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_a_run_once() {
        for episodes in [0, 1, 7, 1000, 20_001] {
            for count in [1, 2, 3, 7, 64] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.episodes(episodes);
                    assert_eq!(r.start, next);
                    assert!(r.end - r.start <= episodes / count + 1);
                    next = r.end;
                }
                assert_eq!(next, episodes);
            }
        }
    }

    #[test]
    fn shard_notation() {
        assert_eq!(Shard::parse("2/5"), Ok(Shard { index: 2, count: 5 }));
        assert_eq!(Shard::parse("0/1"), Ok(Shard::WHOLE));
        for bad in ["5/5", "1/0", "2", "-1/4", "a/b", "1/2/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }
}
