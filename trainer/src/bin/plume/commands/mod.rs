//! The subcommands' handlers, one module each: they call the library and format its reports.

pub(crate) mod api;
pub(crate) mod bench;
pub(crate) mod compress;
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

    /// Prints the base heuristic's evaluation on every round's searches.
    pub(crate) fn report_base(
        &self,
        base: impl std::fmt::Display,
        e: &plume_trainer::eval::selection::Evaluation,
    ) {
        eprintln!(
            "{base}: Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
            e.mean_t, e.mean_t_stderr, e.p_fail, self.eval_episodes, self.eval_seed
        );
    }

    /// Writes the output (`f32`) and its i8 copy, and evaluates on the same searches (in
    /// `pool`) the copy that was not `evaluated` during training (the i8 copy after an `f32`
    /// fit, the `f32` weights after a quantisation-aware one); returns that evaluation.
    pub(crate) fn write_outputs(
        &self,
        case: &plume_host::case::GivenCase,
        f32_bytes: &[u8],
        i8_bytes: &[u8],
        evaluated: plume_runtime::file::WeightType,
        pool: &rayon::ThreadPool,
    ) -> anyhow::Result<plume_trainer::eval::selection::Evaluation> {
        use plume_runtime::file::WeightType;
        crate::write_file(&self.out, f32_bytes)?;
        crate::write_file(&self.out_i8(), i8_bytes)?;
        let (other, name) = match evaluated {
            WeightType::F32 => (i8_bytes, "i8 copy"),
            WeightType::I8 => (f32_bytes, "f32 weights"),
        };
        Ok(pool.install(|| self.evaluator(case).evaluate(other, name))?)
    }
}
