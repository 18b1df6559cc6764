//! Policies by name, instantiated over shared likelihood tables for one episode at a time.

use anyhow::{Result, bail};
use plume_runtime::Real;
use plume_runtime::case::Case;
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{
    Greedy, Heuristic, Infotaxis, MeanDistance, MostLikelyState, Policy, RandomWalk,
    SpaceAwareInfotaxis,
};

use crate::rng::SimRng;

/// A policy as chosen on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// One of the runtime's heuristics.
    Heuristic(Heuristic),
}

impl PolicySpec {
    /// The policy called `name` (a heuristic's stable name).
    pub fn from_name(name: &str) -> Result<PolicySpec> {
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

    /// The stable name.
    pub fn name(&self) -> &'static str {
        match self {
            PolicySpec::Heuristic(h) => h.name(),
        }
    }

    /// Scratch elements one instance needs on `case`.
    pub fn scratch_len(&self, case: &Case) -> usize {
        match self {
            PolicySpec::Heuristic(h) if h.needs_log_table() => {
                Infotaxis::<f64>::scratch_len(case.grid())
            }
            PolicySpec::Heuristic(_) => 0,
        }
    }

    /// An instance over `lik` with `scratch`; `rng` feeds randomised policies.
    pub fn instantiate<'a, T: Real>(
        &self,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
        rng: SimRng,
    ) -> Result<Box<dyn Policy<T> + 'a>> {
        Ok(match self {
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
