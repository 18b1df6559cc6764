//! The checkpoint: a run's whole state, `postcard`-encoded after a magic with the format
//! version, written atomically; the compact form leaves the replay memory out.
//!
//! Version 2 is version 1's body followed by the run's [`Smoothing`] and its averaged
//! network, so a version-1 checkpoint (a run from before they existed, with neither) still
//! loads and goes on as it would have.

use super::*;

/// The first bytes of a checkpoint, with its format version.
const CHECKPOINT_MAGIC: &[u8; 8] = b"PLUMEDQ2";
/// Those of a checkpoint written before runs had a [`Smoothing`].
const CHECKPOINT_MAGIC_V1: &[u8; 8] = b"PLUMEDQ1";
/// The checkpoint's file name inside its directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";

impl Trainer {
    /// The checkpoint's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut bytes = CHECKPOINT_MAGIC.to_vec();
        let body = (self, &self.smoothing, &self.average);
        bytes.extend(postcard::to_allocvec(&body).context("encoding the checkpoint")?);
        Ok(bytes)
    }

    /// A run from a checkpoint's bytes, checked against `case`.
    pub fn from_bytes(bytes: &[u8], case: &Case) -> Result<Self> {
        const CORRUPT: &str = "the checkpoint is truncated or corrupt";
        let trainer = if let Some(body) = bytes.strip_prefix(CHECKPOINT_MAGIC.as_slice()) {
            let (mut trainer, smoothing, average): (Trainer, Smoothing, Option<Mlp>) =
                postcard::from_bytes(body).context(CORRUPT)?;
            trainer.smoothing = smoothing;
            trainer.average = average;
            trainer
        } else if let Some(body) = bytes.strip_prefix(CHECKPOINT_MAGIC_V1.as_slice()) {
            postcard::from_bytes(body).context(CORRUPT)?
        } else {
            bail!("not a plume DQN checkpoint (or one of another format version)");
        };
        trainer.check(case)?;
        Ok(trainer)
    }

    /// Refuses a state that this code could not go on training on `case`: a checkpoint is
    /// data, and a damaged or foreign one must give an error, not a panic or a silently wrong
    /// run.
    fn check(&self, case: &Case) -> Result<()> {
        ensure!(
            self.case == CaseSpec::of(case),
            "the checkpoint is of a different case ({:?})",
            self.case
        );
        self.hyper.validate()?;
        self.smoothing.validate(self.hyper.learning_rate)?;
        let mut widths = vec![case.grid().offsets()];
        widths.extend_from_slice(&self.hyper.hidden);
        widths.push(1);
        for net in [&self.net, &self.target]
            .into_iter()
            .chain(self.best.as_ref().map(|b| &b.net))
            .chain(self.average.as_ref())
        {
            ensure!(
                net.widths() == widths && net.params().len() == parameter_count(&widths),
                "the checkpoint's networks do not have the shape of its hyperparameters"
            );
            ensure!(
                net.params().iter().all(|w| w.is_finite()),
                "the checkpoint holds a network with a non-finite weight"
            );
        }
        ensure!(
            self.average.is_some() == (self.smoothing.average_over.is_some() && self.iteration > 0),
            "the checkpoint's averaged network does not fit its run"
        );
        ensure!(
            self.adam.moments_len() == self.net.parameters(),
            "the checkpoint's optimiser does not fit its network"
        );
        ensure!(
            self.memory.len() <= self.hyper.memory
                && (self.memory_next < self.memory.len().max(1))
                && self.searches.len() == ENV_STREAMS,
            "the checkpoint's replay memory or searches are inconsistent"
        );
        let grid = case.grid();
        let states = self
            .memory
            .iter()
            .chain(self.searches.iter().filter_map(|s| s.state.as_ref()));
        for state in states {
            ensure!(
                state.probs.len() == grid.cells()
                    && grid.contains(state.agent)
                    && state.probs.iter().all(|p| p.is_finite() && *p >= 0.0),
                "the checkpoint holds a belief that is not one of this case"
            );
        }
        Ok(())
    }

    /// The run without its replay memory: a checkpoint small enough to commit (the memory is
    /// most of a full one: `memory` beliefs of `8 · cells` bytes each). A run resumed from it
    /// refills the memory from its searches within `memory / transitions` iterations, so it is
    /// no longer bit-exact with one that never stopped; until then its minibatches are drawn
    /// from the few beliefs collected since the resume.
    pub fn compact(&self) -> Trainer {
        Trainer {
            memory: Vec::new(),
            memory_next: 0,
            ..self.clone()
        }
    }

    /// Writes the checkpoint to `dir/checkpoint.bin`, atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(plume_host::fs::write_atomic(
            &dir.join(CHECKPOINT_FILE),
            &self.to_bytes()?,
        )?)
    }

    /// The run saved in `dir`, checked against `case`.
    pub fn load(dir: &Path, case: &Case) -> Result<Self> {
        let path = dir.join(CHECKPOINT_FILE);
        let bytes = plume_host::fs::read_bounded(&path)?;
        Self::from_bytes(&bytes, case).with_context(|| format!("loading {}", path.display()))
    }
}
