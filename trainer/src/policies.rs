//! Policies by name, instantiated over shared likelihood tables for one episode at a time.

use std::path::Path;

use anyhow::{Context, Result, bail};
use plume_runtime::Real;
use plume_runtime::case::Case;
use plume_runtime::file::PolicyFile;
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{
    FilePolicy, Greedy, Heuristic, Infotaxis, MeanDistance, MostLikelyState, Policy, RandomWalk,
    SpaceAwareInfotaxis,
};

use crate::rng::SimRng;

/// A policy as chosen on the command line, or as a solver evaluates its current policy: `'f`
/// is how long the policy file it names lives (`'static` for files read by the command line).
#[derive(Clone, Copy, Debug)]
pub enum PolicySpec<'f> {
    /// One of the runtime's heuristics.
    Heuristic(Heuristic),
    /// The policy in a validated policy file.
    File(&'f LoadedFile<'f>),
}

/// A case in one line, for error messages.
pub fn describe_case(case: &Case) -> String {
    format!(
        "{}x{} grid, start {}, {:?}, {} hit values",
        case.grid().nx(),
        case.grid().ny(),
        case.start(),
        case.hit_model(),
        case.hit_values()
    )
}

/// The most scratch a policy file may ask for per instance (one instance per worker thread).
pub const MAX_SCRATCH_BYTES: usize = 1 << 30;

/// A policy file read and validated once, shared by every episode and thread.
#[derive(Debug)]
pub struct LoadedFile<'f> {
    /// The validated file.
    pub file: PolicyFile<'f>,
    /// Its name, for reports: the file name.
    pub name: String,
    /// The file's bytes (what `file` views).
    pub bytes: &'f [u8],
}

impl<'f> LoadedFile<'f> {
    /// Validates the policy-file `bytes` called `name`, which must have been made for `case`.
    pub fn new(bytes: &'f [u8], name: String, case: &Case) -> Result<LoadedFile<'f>> {
        let file = PolicyFile::parse(bytes).map_err(anyhow::Error::msg)?;
        if !file.header().case.matches(case) {
            bail!(
                "policy file {name} was made for another case than the one given: {}; the case given is {}",
                describe_case(file.case()),
                describe_case(case)
            );
        }
        // One instance per worker thread: refuse, with the reason, what cannot be allocated.
        let scratch = FilePolicy::<f64>::scratch_len(&file).saturating_mul(4);
        if scratch > MAX_SCRATCH_BYTES {
            bail!(
                "policy file {name} needs {scratch} bytes of scratch per decision (at most {MAX_SCRATCH_BYTES})"
            );
        }
        Ok(LoadedFile { file, name, bytes })
    }
}

impl PolicySpec<'static> {
    /// The policy in the file at `path`, which must have been made for `case`.
    pub fn from_file(path: &Path, case: &Case) -> Result<PolicySpec<'static>> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        Self::from_bytes(bytes, name, case)
            .with_context(|| format!("loading policy file {}", path.display()))
    }

    /// The policy in the policy-file `bytes` called `name` (e.g. carried in a recording), which
    /// must have been made for `case`.
    pub fn from_bytes(bytes: Vec<u8>, name: String, case: &Case) -> Result<PolicySpec<'static>> {
        // Leaked on purpose: the policy is used until the process exits, by every thread. A
        // solver that evaluates many short-lived policies borrows them instead
        // ([`LoadedFile::new`] and [`PolicySpec::File`]).
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        let loaded = LoadedFile::new(bytes, name, case)?;
        Ok(PolicySpec::File(Box::leak(Box::new(loaded))))
    }

    /// The policy called `name` (a heuristic's stable name).
    pub fn from_name(name: &str) -> Result<PolicySpec<'static>> {
        match Heuristic::from_name(name) {
            Some(h) => Ok(PolicySpec::Heuristic(h)),
            None => {
                let known: Vec<&str> = Heuristic::ALL.iter().map(|h| h.name()).collect();
                bail!(
                    "unknown policy {name:?}; known policies: {}",
                    known.join(", ")
                )
            }
        }
    }
}

impl<'f> PolicySpec<'f> {
    /// The stable name (a heuristic's, or the policy file's name).
    pub fn name(&self) -> &'f str {
        match self {
            PolicySpec::Heuristic(h) => h.name(),
            PolicySpec::File(loaded) => &loaded.name,
        }
    }

    /// Scratch elements of `T` one instance needs on `case`.
    pub fn scratch_len(&self, case: &Case) -> usize {
        match self {
            PolicySpec::Heuristic(h) if h.needs_log_table() => {
                Infotaxis::<f64>::scratch_len(case.grid())
            }
            PolicySpec::Heuristic(_) | PolicySpec::File(_) => 0,
        }
    }

    /// `f32` scratch elements one instance needs (policy files compute in `f32`).
    pub fn scratch_f32_len(&self) -> usize {
        match self {
            PolicySpec::Heuristic(_) => 0,
            PolicySpec::File(loaded) => FilePolicy::<f64>::scratch_len(&loaded.file),
        }
    }

    /// An instance over `lik` with `scratch` and `scratch_f32`; `rng` feeds randomised
    /// policies.
    pub fn instantiate<'a, T: Real>(
        &self,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
        scratch_f32: &'a mut [f32],
        rng: SimRng,
    ) -> Result<Box<dyn Policy<T> + 'a>>
    where
        'f: 'a,
    {
        Ok(match self {
            PolicySpec::File(loaded) => Box::new(
                FilePolicy::new(&loaded.file, lik, scratch_f32).map_err(anyhow::Error::msg)?,
            ),
            PolicySpec::Heuristic(Heuristic::Infotaxis) => Box::new(Infotaxis::new(lik, scratch)?),
            PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis) => {
                Box::new(SpaceAwareInfotaxis::new(lik, scratch)?)
            }
            PolicySpec::Heuristic(Heuristic::Greedy) => Box::new(Greedy),
            PolicySpec::Heuristic(Heuristic::MeanDistance) => Box::new(MeanDistance),
            PolicySpec::Heuristic(Heuristic::MostLikelyState) => Box::new(MostLikelyState),
            PolicySpec::Heuristic(Heuristic::RandomWalk) => Box::new(RandomWalk::new(rng)),
        })
    }
}

/// A case's likelihood tables (with the log plane), owned, built once and shared by every
/// episode and thread.
pub struct Tables<T: Real> {
    case: Case,
    table: Vec<T>,
    log_table: Vec<T>,
}

impl<T: Real> Tables<T> {
    /// Builds `Pr(h | r)` and `ln Pr(h | r)` for `case`.
    pub fn new(case: &Case) -> Result<Self> {
        let n = Likelihood::<T>::table_len(case);
        let (mut table, mut log_table) = (vec![T::ZERO; n], vec![T::ZERO; n]);
        Likelihood::build_with_log(case, &mut table, &mut log_table)?;
        Ok(Tables {
            case: *case,
            table,
            log_table,
        })
    }

    /// The case.
    pub fn case(&self) -> &Case {
        &self.case
    }

    /// The runtime's view of the tables.
    pub fn likelihood(&self) -> Result<Likelihood<'_, T>> {
        Ok(Likelihood::from_filled(
            &self.case,
            &self.table,
            Some(&self.log_table),
        )?)
    }
}
