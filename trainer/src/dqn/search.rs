//! Direct policy search over a linear value of belief features (`plume train search`).
//!
//! A feature network with no hidden layer, `V(x) = x_a + Σ_{i≠a} (δ_i / g_i) x_i + δ_β / g_β`,
//! decides by the one-step lookahead `Q(m) = 1 + Σ_h P(m,h) V(x'_{m,h})`. At `δ = 0` it is a
//! heuristic's own value, the *anchor* `x_a`, whose lookahead decides as the heuristic does:
//! space-aware infotaxis' `x_7`, or infotaxis' entropy `x_0` (the expected entropy after a move,
//! found sources counting 0); `--space-aware-weights` makes `x_7` space-aware infotaxis' value
//! under other weights (the `weighted-moments` set), which the search then starts from. The
//! lookahead's choice does not change when `V` is scaled, so fixing the anchor's weight at 1
//! loses nothing. What decides is how each term moves `Q` from
//! one move to another, so each is scaled by its *action gap* `g_i` relative to the anchor's:
//! `g_i` is the median, over beliefs of the heuristic's searches, of the deviation across the
//! 4 moves of `Σ_h P(m,h) x'_i` (of `Σ_h P(m,h)` for the bias) over the anchor's. `δ_i = 1`
//! moves `Q` between moves as much as the heuristic's value does: far from the source that is
//! a thousandth of a bit per move, while the mean offset moves by one cell, so unscaled
//! weights would drown the heuristic.
//!
//! Where fitting a value to targets leaves errors larger than the gaps between the moves
//! (`train features` on `windy-detections`: fit errors of a step, gaps of a fraction of one),
//! searching the few weights on the objective itself does not: the cross-entropy method draws
//! a population of `(δ, β)` around its mean, evaluates each by the runtime on the same fixed
//! searches, and moves the mean and deviations to the best (the elite). The best candidate
//! ever evaluated is the output; it is the heuristic's value unless a candidate beat it on
//! these searches, so the reported figures must come from other searches (`plume eval`).

use crate::error::{Context, Result, ensure};
use plume_runtime::case::Case;
use plume_runtime::features::FeatureSet;
use plume_runtime::file::WeightType;
use plume_runtime::grid::Symmetry;
use plume_runtime::policy::Heuristic;
use serde::Serialize;

use super::api::{Collection, collect};
use super::features::{Pool, policy_file, tabulate};
use crate::eval::selection::{Evaluation, FileEvaluator};
use crate::io::policy_file::{Dense, Network};
use plume_host::policy::{PolicySpec, Tables};
use plume_host::rng::{SimRng, Stream, stream, uniform};

/// Features of the set (the moments set's 8).
const F: usize = super::features::SET.len();
/// Searched parameters: the 7 weights other than the anchor's, and the bias.
pub const PARAMETERS: usize = F;

/// The feature whose lookahead decides as `base` does, the anchor a search of its value
/// starts from: infotaxis' entropy (`x_0`) or space-aware infotaxis' value (`x_7`); `None`
/// for a heuristic that is no feature's lookahead.
pub fn anchor_of(base: Heuristic) -> Option<usize> {
    match base {
        Heuristic::Infotaxis => Some(plume_runtime::features::ENTROPY),
        Heuristic::SpaceAwareInfotaxis => Some(plume_runtime::features::SPACE_AWARE_VALUE),
        _ => None,
    }
}

/// How the search runs.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Beliefs collected along the base heuristic for the features' deviations.
    pub collection: Collection,
    /// Generations of the cross-entropy method.
    pub generations: usize,
    /// Candidates drawn per generation (the mean is evaluated too).
    pub population: usize,
    /// Candidates the next generation's mean and deviations are taken from.
    pub elite: usize,
    /// The first generation's deviation of every `δ_i`.
    pub sigma: f64,
    /// The first generation's deviation of the bias's `δ_β`.
    pub sigma_bias: f64,
    /// A cheaper evaluation every candidate passes first: one that fails more than the base
    /// heuristic does on it, by more than `screen_margin`, is not evaluated in full (a
    /// looping candidate would run every full search to its step budget).
    pub screen: Option<FileEvaluator>,
    /// The failures a candidate may add on the screen.
    pub screen_margin: f64,
    /// The feature whose weight is fixed at 1 ([`anchor_of`] the base heuristic).
    pub anchor: usize,
    /// The features the candidates read: the moments, or the moments with `x_7` under other
    /// weights, so that the search starts from that generalised heuristic instead.
    pub features: FeatureSet,
}

/// One evaluated candidate.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Its generation.
    pub generation: usize,
    /// `δ_0..δ_6` then `β`.
    pub parameters: [f64; PARAMETERS],
    /// Its evaluation: the full one, or the screen's if it did not pass.
    pub evaluation: Evaluation,
    /// Whether it passed the screen (and `evaluation` is the full one).
    pub evaluated: bool,
}

/// What a search gave.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The base heuristic's evaluation on the same searches.
    pub base: Evaluation,
    /// Every candidate, in the order evaluated.
    pub candidates: Vec<Candidate>,
    /// The index of the best.
    pub best: usize,
    /// The best candidate's network, on raw features.
    pub network: Network,
    /// The action gaps the weights are scaled by.
    pub gaps: ActionGaps,
}

impl Outcome {
    /// Whether the best candidate evaluated better than the base heuristic.
    pub fn beats_base(&self) -> bool {
        self.candidates[self.best]
            .evaluation
            .better_than(&self.base)
    }
}

/// Each term's action gap relative to the anchor's (see the module docs): the weights' units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ActionGaps {
    /// `g_i / g_a` of each feature (1 for the anchor `x_a`).
    pub features: [f64; F],
    /// `g_β / g_a` of the bias.
    pub bias: f64,
}

impl ActionGaps {
    /// The gaps over every belief of `pool` (raw features): for each term, the median over
    /// the beliefs of its gap relative to the anchor `x_anchor`'s on the same belief. A median
    /// of ratios, not a ratio of means: near the source the heuristic's value moves `Q` a
    /// thousand times more than far from it, and a mean would be the near field's alone.
    pub fn of(pool: &Pool, anchor: usize) -> Result<ActionGaps> {
        ensure!(anchor < F, "feature {anchor} is not one of the {F}");
        let (slots, x, p) = pool.lookahead_rows();
        let hits = slots / 4;
        let mut ratios: Vec<Vec<f64>> = (0..=PARAMETERS)
            .map(|_| Vec::with_capacity(pool.len()))
            .collect();
        for i in 0..pool.len() {
            let p = &p[i * slots..(i + 1) * slots];
            let x = &x[i * slots * F..(i + 1) * slots * F];
            // Term k's expectation after each move: features 0..F, then the bias (Σ_h P).
            let gap = |k: usize| -> f64 {
                let e: [f64; 4] = std::array::from_fn(|m| {
                    (0..hits)
                        .map(|h| {
                            let j = m * hits + h;
                            let term = if k < F { f64::from(x[j * F + k]) } else { 1.0 };
                            f64::from(p[j]) * term
                        })
                        .sum()
                });
                let mean = e.iter().sum::<f64>() / 4.0;
                (e.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / 4.0).sqrt()
            };
            let reference = gap(anchor);
            // A belief on which the heuristic cannot tell the moves apart says nothing.
            if reference > 0.0 && reference.is_finite() {
                for (k, r) in ratios.iter_mut().enumerate() {
                    r.push(gap(k) / reference);
                }
            }
        }
        ensure!(
            !ratios[anchor].is_empty(),
            "the heuristic's value does not tell the moves apart on these beliefs"
        );
        let median = |mut r: Vec<f64>| {
            r.sort_by(f64::total_cmp);
            let m = r[r.len() / 2];
            // A term that does not differ between moves cannot matter: unit scale.
            if m > 0.0 && m.is_finite() { m } else { 1.0 }
        };
        let mut ratios = ratios.into_iter().map(median);
        Ok(ActionGaps {
            features: std::array::from_fn(|_| ratios.next().unwrap_or(1.0)),
            bias: ratios.next().unwrap_or(1.0),
        })
    }
}

/// The linear network of `parameters` on raw features, the anchor's weight 1.
pub fn network(parameters: &[f64; PARAMETERS], gaps: &ActionGaps, anchor: usize) -> Network {
    let mut kernel = vec![0.0f32; F];
    for (i, w) in kernel.iter_mut().enumerate() {
        *w = if i == anchor {
            1.0
        } else {
            let k = if i < anchor { i } else { i - 1 };
            (parameters[k] / gaps.features[i]) as f32
        };
    }
    Network {
        layers: vec![Dense {
            inputs: F,
            outputs: 1,
            kernel,
            bias: vec![(parameters[PARAMETERS - 1] / gaps.bias) as f32],
        }],
        symmetry: Symmetry::None,
    }
}

/// A standard normal draw (Box–Muller).
fn normal(rng: &mut SimRng) -> f64 {
    let u = uniform(rng).max(f64::MIN_POSITIVE);
    let v = uniform(rng);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// `a` before `b` if it evaluated better.
fn order(a: &Evaluation, b: &Evaluation) -> std::cmp::Ordering {
    if a.better_than(b) {
        std::cmp::Ordering::Less
    } else if b.better_than(a) {
        std::cmp::Ordering::Greater
    } else {
        std::cmp::Ordering::Equal
    }
}

/// Runs `plan` from `base` on `case`; `on_candidate` sees every candidate as it is evaluated,
/// and its network when it is the best so far (to write it as the search goes).
pub fn search(
    case: &Case,
    base: PolicySpec<'_>,
    plan: &Plan,
    evaluator: &FileEvaluator,
    mut on_candidate: impl FnMut(&Candidate, Option<&Network>) -> Result<()>,
) -> Result<Outcome> {
    ensure!(
        plan.generations >= 1 && plan.population >= 1,
        "at least one generation of at least one candidate"
    );
    ensure!(
        (1..=plan.population + 1).contains(&plan.elite),
        "the elite must be between 1 and the population plus its mean"
    );
    ensure!(
        plan.sigma > 0.0 && plan.sigma_bias >= 0.0,
        "deviations must be positive"
    );
    ensure!(
        plan.features.len() == F,
        "the search's features are the moments set's {F}"
    );
    plan.features
        .check()
        .map_err(|e| crate::error::invalid!("feature set: {e}"))?;
    let tables = Tables::<f64>::new(case)?;
    let (samples, _) =
        collect(case, base, &plan.collection, 0).context("collecting the base's beliefs")?;
    let mut states = samples.states;
    states.extend(samples.unmeasured);
    let nan = vec![f32::NAN; states.len()];
    let pool = tabulate(
        case,
        &tables.likelihood(),
        &states,
        &nan,
        false,
        plan.features,
    )?;
    ensure!(!pool.is_empty(), "no beliefs were collected");
    let gaps = ActionGaps::of(&pool, plan.anchor)?;
    let base_eval = evaluator.evaluate_policy(base)?;
    let screen_base = match &plan.screen {
        Some(screen) => Some(screen.evaluate_policy(base)?),
        None => None,
    };
    let mut rng = stream(plan.collection.seed, 0, Stream::Training);
    let mut mean = [0.0f64; PARAMETERS];
    let mut deviation = [plan.sigma; PARAMETERS];
    deviation[PARAMETERS - 1] = plan.sigma_bias;
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut best: Option<usize> = None;
    for generation in 0..plan.generations {
        let mut drawn = vec![mean];
        for _ in 0..plan.population {
            drawn.push(std::array::from_fn(|k| {
                mean[k] + deviation[k] * normal(&mut rng)
            }));
        }
        let start = candidates.len();
        for parameters in drawn {
            let net = network(&parameters, &gaps, plan.anchor);
            let bytes = policy_file(case, plan.features, &net, WeightType::F32)?;
            let screened = match (&plan.screen, screen_base) {
                (Some(screen), Some(b)) => {
                    let e = screen.evaluate(&bytes, "search candidate")?;
                    (e.p_fail > b.p_fail + plan.screen_margin).then_some(e)
                }
                _ => None,
            };
            let (evaluation, evaluated) = match screened {
                Some(e) => (e, false),
                None => (evaluator.evaluate(&bytes, "search candidate")?, true),
            };
            let candidate = Candidate {
                generation,
                parameters,
                evaluation,
                evaluated,
            };
            let is_best =
                evaluated && best.is_none_or(|b| evaluation.better_than(&candidates[b].evaluation));
            if is_best {
                best = Some(candidates.len());
            }
            on_candidate(&candidate, is_best.then_some(&net))?;
            candidates.push(candidate);
        }
        // The elite: the best of the candidates that passed the screen. If none did, the
        // draws were too far: the same mean, half the deviations.
        let mut ranked: Vec<usize> = (start..candidates.len())
            .filter(|&i| candidates[i].evaluated)
            .collect();
        ranked.sort_by(|&a, &b| order(&candidates[a].evaluation, &candidates[b].evaluation));
        let elite = &ranked[..plan.elite.min(ranked.len())];
        if elite.is_empty() {
            for d in &mut deviation {
                *d *= 0.5;
            }
            continue;
        }
        for k in 0..PARAMETERS {
            let values: Vec<f64> = elite.iter().map(|&i| candidates[i].parameters[k]).collect();
            let m = values.iter().sum::<f64>() / values.len() as f64;
            let var = values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / values.len() as f64;
            mean[k] = m;
            // A floor keeps the search from collapsing on a lucky draw.
            let floor = if k == PARAMETERS - 1 {
                0.05 * plan.sigma_bias
            } else {
                0.05 * plan.sigma
            };
            deviation[k] = var.sqrt().max(floor);
        }
    }
    let best = best.unwrap_or(0);
    Ok(Outcome {
        base: base_eval,
        network: network(&candidates[best].parameters, &gaps, plan.anchor),
        candidates,
        best,
        gaps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_origin_is_the_heuristics_value() {
        let gaps = ActionGaps {
            features: [2.0; F],
            bias: 4.0,
        };
        for base in [Heuristic::SpaceAwareInfotaxis, Heuristic::Infotaxis] {
            let anchor = anchor_of(base).unwrap();
            let net = network(&[0.0; PARAMETERS], &gaps, anchor);
            let mut want = vec![0.0f32; F];
            want[anchor] = 1.0;
            assert_eq!(net.layers[0].kernel, want);
            assert_eq!(net.layers[0].bias, vec![0.0]);
            // δ is per action gap of its term, the anchor's left out of the parameters.
            let mut p = [0.0; PARAMETERS];
            p[3] = 1.0;
            p[PARAMETERS - 1] = 3.0;
            let net = network(&p, &gaps, anchor);
            let term = if anchor <= 3 { 4 } else { 3 };
            assert_eq!(net.layers[0].kernel[term], 0.5);
            assert_eq!(net.layers[0].kernel[anchor], 1.0);
            assert_eq!(net.layers[0].bias, vec![0.75]);
        }
        assert_eq!(anchor_of(Heuristic::Greedy), None);
    }
}
