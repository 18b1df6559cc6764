//! Policies by name or file, resolved once, and the tables and memory they decide with.
//!
//! A program resolves `--policy NAME` or `--policy-file FILE` into a [`PolicySpec`] once, at
//! its edge: a heuristic, or a policy file parsed, validated and checked against the case.
//! Episodes and threads then build their own instance over shared [`Tables`] with
//! [`PolicySpec::instantiate`], which only borrows: a runtime [`AnyPolicy`], no box. A robot
//! keeps one [`Decider`], which owns the tables and the scratch memory.

use std::path::Path;

use plume_runtime::Real;
use plume_runtime::belief::Belief;
use plume_runtime::case::Case;
use plume_runtime::file::{FileError, PolicyFile};
use plume_runtime::grid::Action;
use plume_runtime::model::{Likelihood, ModelError};
use plume_runtime::policy::{AnyPolicy, FilePolicy, Heuristic, Policy, PolicyError};

use crate::case::describe_case;
use crate::rng::SimRng;

/// The most scratch a policy file may ask for per instance (one instance per worker thread).
pub const MAX_SCRATCH_BYTES: usize = 1 << 30;

/// Why a policy could not be resolved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyLoadError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] crate::fs::ReadError),
    /// The file is not a valid policy file.
    #[error("loading policy file {name}")]
    Invalid {
        /// The file's name.
        name: String,
        /// What is wrong with it.
        #[source]
        source: FileError,
    },
    /// The file was made for another case.
    #[error(
        "policy file {name} was made for another case than the one given: {file_case}; the case given is {given_case}"
    )]
    OtherCase {
        /// The file's name.
        name: String,
        /// The file's case, in one line.
        file_case: String,
        /// The case given, in one line.
        given_case: String,
    },
    /// The file asks for more memory per decision than a host instance may take.
    #[error(
        "policy file {name} needs {needed} bytes of scratch per decision (at most {MAX_SCRATCH_BYTES})"
    )]
    TooMuchScratch {
        /// The file's name.
        name: String,
        /// Bytes it asks for.
        needed: usize,
    },
    /// A two-step lookahead was asked of a policy that has no one-step scores to extend.
    #[error(
        "policy {name} has no two-step lookahead: only infotaxis, space-aware-infotaxis and feature-network files do"
    )]
    NoTwoStep {
        /// The policy's name.
        name: String,
    },
    /// No heuristic has this name.
    #[error("unknown policy {name:?}; known policies: {}", known_policy_names().join(", "))]
    UnknownPolicy {
        /// The name given.
        name: String,
    },
}

/// Every heuristic's name, in [`Heuristic::ALL`]'s order.
pub fn known_policy_names() -> Vec<&'static str> {
    Heuristic::ALL.iter().map(|h| h.name()).collect()
}

/// The heuristic called `name`; usable as a clap value parser.
pub fn parse_heuristic(name: &str) -> Result<Heuristic, PolicyLoadError> {
    Heuristic::from_name(name).ok_or_else(|| PolicyLoadError::UnknownPolicy {
        name: name.to_owned(),
    })
}

/// A policy file read and validated once, shared by every episode and thread.
#[derive(Clone, Debug)]
pub struct LoadedFile<'f> {
    /// The validated file.
    pub file: PolicyFile<'f>,
    /// Its name, for reports: the file name.
    pub name: String,
    /// The file's bytes (what `file` views).
    pub bytes: &'f [u8],
    /// Whether a value network averages `V` over its symmetry group (the file's default);
    /// see [`plume_runtime::policy::ValueNetwork::set_averaging`].
    pub averaging: bool,
    /// Whether a feature network decides by a two-step lookahead
    /// ([`plume_runtime::policy::TwoStep`]) instead of its own one-step lookahead.
    pub two_step: bool,
}

impl<'f> LoadedFile<'f> {
    /// Validates the policy-file `bytes` called `name`, which must have been made for `case`.
    pub fn new(
        bytes: &'f [u8],
        name: String,
        case: &Case,
    ) -> Result<LoadedFile<'f>, PolicyLoadError> {
        let file = match PolicyFile::parse(bytes) {
            Ok(file) => file,
            Err(source) => return Err(PolicyLoadError::Invalid { name, source }),
        };
        if !file.header().case.matches(case) {
            return Err(PolicyLoadError::OtherCase {
                name,
                file_case: describe_case(file.case()),
                given_case: describe_case(case),
            });
        }
        // One instance per worker thread: refuse, with the reason, what cannot be allocated.
        let needed = FilePolicy::<f64>::scratch_len(&file).saturating_mul(4);
        if needed > MAX_SCRATCH_BYTES {
            return Err(PolicyLoadError::TooMuchScratch { name, needed });
        }
        Ok(LoadedFile {
            file,
            name,
            bytes,
            averaging: true,
            two_step: false,
        })
    }
}

/// A policy as chosen on the command line, or as a solver evaluates its current policy: `'f`
/// is how long the policy file it names lives (`'static` for files read by the command line).
#[derive(Clone, Copy, Debug)]
pub enum PolicySpec<'f> {
    /// One of the runtime's heuristics.
    Heuristic(Heuristic),
    /// The policy in a validated policy file.
    File(&'f LoadedFile<'f>),
    /// A two-step lookahead ([`plume_runtime::policy::TwoStep`]) over infotaxis or
    /// space-aware infotaxis.
    TwoStep(Heuristic),
}

impl PolicySpec<'static> {
    /// The policy in the file at `path`, which must have been made for `case`.
    pub fn from_file(path: &Path, case: &Case) -> Result<PolicySpec<'static>, PolicyLoadError> {
        let bytes = crate::fs::read_bounded(path)?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        Self::from_bytes(bytes, name, case)
    }

    /// The policy in the policy-file `bytes` called `name` (e.g. carried in a recording), which
    /// must have been made for `case`.
    pub fn from_bytes(
        bytes: Vec<u8>,
        name: String,
        case: &Case,
    ) -> Result<PolicySpec<'static>, PolicyLoadError> {
        // Leaked on purpose, once per program: the policy is used until the process exits, by
        // every thread. A solver that evaluates many short-lived policies borrows them
        // instead ([`LoadedFile::new`] and [`PolicySpec::File`]).
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        let loaded = LoadedFile::new(bytes, name, case)?;
        Ok(PolicySpec::File(Box::leak(Box::new(loaded))))
    }

    /// The same value network, deciding without averaging over its symmetry group; `None`
    /// for any other policy, which has no averaging. Leaked like the file it copies.
    pub fn without_averaging(self) -> Option<PolicySpec<'static>> {
        match self {
            PolicySpec::File(loaded) if loaded.file.network().is_ok() => {
                Some(PolicySpec::File(Box::leak(Box::new(LoadedFile {
                    name: format!("{} (no averaging)", loaded.name),
                    averaging: false,
                    ..loaded.clone()
                }))))
            }
            _ => None,
        }
    }

    /// The heuristic called `name`.
    pub fn from_name(name: &str) -> Result<PolicySpec<'static>, PolicyLoadError> {
        parse_heuristic(name).map(PolicySpec::Heuristic)
    }

    /// The same policy deciding by a two-step lookahead over its own scores: infotaxis,
    /// space-aware infotaxis or a feature network (a file is leaked like the one it copies);
    /// any other policy is refused.
    pub fn two_step(self) -> Result<PolicySpec<'static>, PolicyLoadError> {
        let refused = |name: &str| PolicyLoadError::NoTwoStep {
            name: name.to_owned(),
        };
        match self {
            PolicySpec::Heuristic(h) if h.has_one_step_scores() => Ok(PolicySpec::TwoStep(h)),
            PolicySpec::File(loaded) if loaded.file.feature_network().is_ok() => {
                Ok(PolicySpec::File(Box::leak(Box::new(LoadedFile {
                    name: format!("{} (two-step)", loaded.name),
                    two_step: true,
                    ..loaded.clone()
                }))))
            }
            PolicySpec::TwoStep(_) => Ok(self),
            other => Err(refused(other.name())),
        }
    }
}

impl<'f> PolicySpec<'f> {
    /// The stable name (a heuristic's, or the policy file's name).
    pub fn name(&self) -> &'f str {
        match self {
            PolicySpec::Heuristic(h) => h.name(),
            PolicySpec::File(loaded) => &loaded.name,
            PolicySpec::TwoStep(Heuristic::Infotaxis) => "infotaxis (two-step)",
            PolicySpec::TwoStep(Heuristic::SpaceAwareInfotaxis) => {
                "space-aware-infotaxis (two-step)"
            }
            PolicySpec::TwoStep(h) => h.name(),
        }
    }

    /// Scratch elements of `T` one instance needs on `case`.
    pub fn scratch_len(&self, case: &Case) -> usize {
        match self {
            PolicySpec::Heuristic(h) => h.scratch_len(case.grid()),
            PolicySpec::File(loaded) if loaded.two_step => case.grid().cells(),
            PolicySpec::File(_) => 0,
            PolicySpec::TwoStep(h) => h.two_step_scratch_len(case.grid()).unwrap_or(0),
        }
    }

    /// `f32` scratch elements one instance needs (policy files compute in `f32`).
    pub fn scratch_f32_len(&self) -> usize {
        match self {
            PolicySpec::Heuristic(_) | PolicySpec::TwoStep(_) => 0,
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
    ) -> Result<AnyPolicy<'a, T, SimRng>, PolicyError>
    where
        'f: 'a,
    {
        match self {
            PolicySpec::File(loaded) if loaded.two_step => {
                AnyPolicy::two_step_from_file(&loaded.file, lik, scratch, scratch_f32)
            }
            PolicySpec::File(loaded) => {
                let mut policy = AnyPolicy::from_file(&loaded.file, lik, scratch_f32)?;
                if let AnyPolicy::File(file_policy) = &mut policy {
                    file_policy.set_averaging(loaded.averaging);
                }
                Ok(policy)
            }
            PolicySpec::Heuristic(h) => h.instantiate(lik, scratch, rng),
            PolicySpec::TwoStep(h) => h.instantiate_two_step(lik, scratch),
        }
    }
}

/// A case's likelihood tables (with the log plane), owned, built once and shared by every
/// episode and thread.
#[derive(Clone, Debug)]
pub struct Tables<T: Real> {
    case: Case,
    table: Vec<T>,
    log_table: Vec<T>,
}

impl<T: Real> Tables<T> {
    /// Builds `Pr(h | r)` and `ln Pr(h | r)` for `case`.
    pub fn new(case: &Case) -> Result<Self, ModelError> {
        let n = Likelihood::<T>::table_len(case);
        let (mut table, mut log_table) = (vec![T::ZERO; n], vec![T::ZERO; n]);
        Likelihood::build_with_log(case, &mut table, &mut log_table)?;
        // The checks `likelihood` relies on, once: a table that fails them is refused here.
        Likelihood::from_filled(case, &table, Some(&log_table))?;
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
    pub fn likelihood(&self) -> Likelihood<'_, T> {
        Likelihood::from_filled(&self.case, &self.table, Some(&self.log_table))
            .expect("Tables::new checked these very tables with from_filled")
    }
}

/// Everything one robot needs to decide, owned: the policy, the case's tables and the
/// policy's scratch memory, allocated once. Each decision binds the runtime's policy to them
/// (no validation, no allocation: the file was validated when it was resolved).
#[derive(Debug)]
pub struct Decider<T: Real> {
    policy: PolicySpec<'static>,
    tables: Tables<T>,
    scratch: Vec<T>,
    scratch_f32: Vec<f32>,
}

impl<T: Real> Decider<T> {
    /// A decider for `policy` on `case`: builds the tables, allocates the scratch and checks
    /// that the policy can be built over them, so a decision cannot fail for want of memory.
    pub fn new(policy: PolicySpec<'static>, case: &Case) -> Result<Self, DeciderError> {
        let tables = Tables::new(case)?;
        let mut decider = Decider {
            policy,
            scratch: vec![T::ZERO; policy.scratch_len(case)],
            scratch_f32: vec![0.0; policy.scratch_f32_len()],
            tables,
        };
        decider
            .bind(crate::rng::stream(0, 0, crate::rng::Stream::Policy))
            .map(drop)?;
        Ok(decider)
    }

    fn bind(&mut self, rng: SimRng) -> Result<AnyPolicy<'_, T, SimRng>, PolicyError> {
        self.policy.instantiate(
            self.tables.likelihood(),
            &mut self.scratch,
            &mut self.scratch_f32,
            rng,
        )
    }

    /// The move to make from `belief`; `rng` feeds a randomised policy (the random walk).
    pub fn choose(&mut self, belief: &Belief<'_, T>, rng: SimRng) -> Result<Action, PolicyError> {
        self.bind(rng)?.choose(belief)
    }

    /// The policy.
    pub fn policy(&self) -> PolicySpec<'static> {
        self.policy
    }

    /// The case's tables.
    pub fn tables(&self) -> &Tables<T> {
        &self.tables
    }
}

/// Why a [`Decider`] could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DeciderError {
    /// The case's tables could not be built.
    #[error("likelihood tables")]
    Tables(#[from] ModelError),
    /// The policy could not be built over them.
    #[error("policy")]
    Policy(#[from] PolicyError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_runtime::belief::KeptBelief;
    use plume_runtime::case::NamedCase;

    #[test]
    fn a_decider_decides_as_a_fresh_instance_does() {
        let case = NamedCase::Isotropic7x7.case();
        for h in Heuristic::ALL {
            let spec = PolicySpec::Heuristic(h);
            let mut decider = Decider::<f64>::new(spec, &case).unwrap();
            let tables = Tables::<f64>::new(&case).unwrap();
            let lik = tables.likelihood();
            let mut belief = KeptBelief::initial(&case, &lik, 1, vec![0.0; 49]).unwrap();
            let rng = || crate::rng::stream(7, 3, crate::rng::Stream::Policy);
            let (mut scratch, mut scratch_f32) = (vec![0.0; spec.scratch_len(&case)], vec![]);
            let mut fresh = spec
                .instantiate(lik, &mut scratch, &mut scratch_f32, rng())
                .unwrap();
            let view = belief.view();
            assert_eq!(decider.choose(&view, rng()), fresh.choose(&view), "{h}");
        }
    }

    #[test]
    fn bad_names_and_files_say_what_is_wrong() {
        let case = NamedCase::Isotropic7x7.case();
        let e = PolicySpec::from_name("oracle").unwrap_err().to_string();
        assert!(
            e.starts_with("unknown policy \"oracle\"; known policies: infotaxis,"),
            "{e}"
        );
        let e =
            PolicySpec::from_bytes(b"not a policy".to_vec(), "junk.bin".into(), &case).unwrap_err();
        assert!(matches!(e, PolicyLoadError::Invalid { .. }), "{e}");
        assert!(std::error::Error::source(&e).is_some());
        let e = PolicySpec::from_file(Path::new("/nonexistent/policy.bin"), &case).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/policy.bin"), "{e}");
    }
}
