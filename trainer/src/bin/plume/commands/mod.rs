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
pub(crate) mod search;
pub(crate) mod sweep;

impl crate::cli::CollectionFlags {
    /// The collection these flags ask for.
    pub(crate) fn collection(&self) -> anyhow::Result<plume_trainer::dqn::api::Collection> {
        if !(self.keep > 0.0 && self.keep <= 1.0) {
            anyhow::bail!("--keep must be in (0, 1]");
        }
        Ok(plume_trainer::dqn::api::Collection {
            episodes: self.episodes,
            keep: self.keep,
            min_p_not_found: self.min_p_not_found,
            mode: self.collect_mode,
            seed: self.seed,
        })
    }
}

impl crate::cli::RoundOutputFlags {
    /// The evaluator of every round on `case`.
    pub(crate) fn evaluator(
        &self,
        case: &plume_host::case::GivenCase,
    ) -> plume_trainer::eval::selection::FileEvaluator {
        plume_trainer::eval::selection::FileEvaluator {
            case: case.clone(),
            episodes: self.eval_episodes,
            seed: self.eval_seed,
            mode: self.eval_mode,
            t_max: self.eval_t_max,
            threads: self.threads,
        }
    }

    /// The i8 copy's path.
    pub(crate) fn out_i8(&self) -> std::path::PathBuf {
        crate::i8_path(&self.out, self.out_i8.as_ref())
    }
}
