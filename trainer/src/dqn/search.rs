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
//!
//! With a [`WeightSearch`] the four weights of space-aware infotaxis' value inside `x_7`
//! (`w_u`, `w_d`, `a`, `c`; [`SpaceAwareWeights`]) are searched with the linear ones: a
//! candidate's `w = w_0 e^z` for the three weights (they must stay positive, and what matters
//! is their ratio) and `c = c_0 + z_c`, every `z` drawn as the `δ` are. The action gaps stay
//! those of the starting weights' `x_7`: they only set the units of the `δ`.
//!
//! The best of a hundred candidates on the same searches is partly the luckiest on them. A
//! final selection ([`FinalSelection`]) evaluates the best few again on other searches and
//! outputs the best there, whose figures on them carry no selection bias of the search's own.

use crate::error::{Context, Result, ensure};
use plume_runtime::case::Case;
use plume_runtime::features::FeatureSet;
use plume_runtime::file::WeightType;
use plume_runtime::grid::Symmetry;
use plume_runtime::policy::{Heuristic, SpaceAwareWeights};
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
    /// Search `x_7`'s four weights too, from those of `features` (which must be space-aware
    /// infotaxis' value, the anchor).
    pub weight_search: Option<WeightSearch>,
    /// Evaluate the best candidates again on other searches and output the best there.
    pub final_selection: Option<FinalSelection>,
}

/// The first deviations of `x_7`'s weights when they are searched (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightSearch {
    /// Of `ln w_u`, `ln w_d` and `ln a`.
    pub sigma_log: f64,
    /// Of the offset `c`.
    pub sigma_offset: f64,
}

/// The search's last step: its best candidates evaluated on other searches.
#[derive(Clone, Debug)]
pub struct FinalSelection {
    /// How many of the best (by the search's own evaluation) are evaluated again; the base
    /// heuristic is evaluated there too, for comparison.
    pub candidates: usize,
    /// On which searches: other seeds than the search's own.
    pub evaluator: FileEvaluator,
}

/// What the final selection gave.
#[derive(Clone, Debug, Serialize)]
pub struct FinalOutcome {
    /// The base heuristic on the final searches.
    pub base: Evaluation,
    /// The candidates evaluated (indices into [`Outcome::candidates`]) and their evaluations
    /// there, best first.
    pub candidates: Vec<(usize, Evaluation)>,
}

/// The weights of `x_7` that a search vector's weight coordinates `z` give from `start`:
/// `w = w_0 e^z` for the three weights and `c = c_0 + z_c`, held within what a file may carry.
pub fn weights_at(start: SpaceAwareWeights, z: &[f64; 4]) -> SpaceAwareWeights {
    let max = f64::from(SpaceAwareWeights::MAX);
    // Far past any weight that decides differently; keeps every candidate a valid file.
    let scaled = |w: f32, z: f64| (f64::from(w) * z.exp()).clamp(1e-6, max) as f32;
    SpaceAwareWeights {
        upwind: scaled(start.upwind, z[0]),
        downwind: scaled(start.downwind, z[1]),
        entropy: scaled(start.entropy, z[2]),
        offset: (f64::from(start.offset) + z[3]).clamp(-max, max) as f32,
    }
}

/// The policy of one search vector.
struct Drawn {
    /// `δ_0..δ_6` then `β`.
    parameters: [f64; PARAMETERS],
    /// `x_7`'s weights, where they are searched.
    weights: Option<SpaceAwareWeights>,
    /// The features it reads.
    features: FeatureSet,
    /// Its linear network on raw features.
    network: Network,
    /// Its policy file, in `f32`.
    bytes: Vec<u8>,
}

/// One evaluated candidate.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Its generation.
    pub generation: usize,
    /// `δ_0..δ_6` then `β`.
    pub parameters: [f64; PARAMETERS],
    /// `x_7`'s weights, where they are searched.
    pub space_aware_weights: Option<SpaceAwareWeights>,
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
    /// The features it reads (its `x_7`'s weights, where they were searched).
    pub features: FeatureSet,
    /// The action gaps the weights are scaled by.
    pub gaps: ActionGaps,
    /// The final selection, where the plan has one (`best` is its best).
    pub final_selection: Option<FinalOutcome>,
}

impl Outcome {
    /// Whether the best candidate evaluated better than the base heuristic: on the final
    /// selection's searches where there was one, else on the search's own.
    pub fn beats_base(&self) -> bool {
        match &self.final_selection {
            Some(f) => f
                .candidates
                .first()
                .is_some_and(|(_, e)| e.better_than(&f.base)),
            None => self.candidates[self.best]
                .evaluation
                .better_than(&self.base),
        }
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

/// The candidates from index `from` on that passed the screen, best first.
fn ranked(candidates: &[Candidate], from: usize) -> Vec<usize> {
    let mut ranked: Vec<usize> = (from..candidates.len())
        .filter(|&i| candidates[i].evaluated)
        .collect();
    ranked.sort_by(|&a, &b| order(&candidates[a].evaluation, &candidates[b].evaluation));
    ranked
}

/// Runs `plan` from `base` on `case`; `on_candidate` sees every candidate as it is evaluated,
/// and its policy file when it is the best so far (to write it as the search goes).
pub fn search(
    case: &Case,
    base: PolicySpec<'_>,
    plan: &Plan,
    evaluator: &FileEvaluator,
    mut on_candidate: impl FnMut(&Candidate, Option<&[u8]>) -> Result<()>,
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
    if let Some(w) = plan.weight_search {
        ensure!(
            plan.anchor == plume_runtime::features::SPACE_AWARE_VALUE,
            "x_7's weights are searched from space-aware infotaxis' value, the anchor"
        );
        ensure!(
            w.sigma_log >= 0.0
                && w.sigma_offset >= 0.0
                && w.sigma_log.is_finite()
                && w.sigma_offset.is_finite()
                && w.sigma_log + w.sigma_offset > 0.0,
            "the weights' deviations must be finite, not negative, and not both 0"
        );
    }
    if let Some(f) = &plan.final_selection {
        ensure!(
            f.candidates >= 1,
            "a final selection evaluates at least one candidate"
        );
    }
    let start_weights = plan.features.space_aware_weights();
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
    // The search vector: the δ and β, then (where searched) x_7's four weight coordinates.
    let mut deviation = vec![plan.sigma; PARAMETERS];
    deviation[PARAMETERS - 1] = plan.sigma_bias;
    if let Some(w) = plan.weight_search {
        deviation.extend([w.sigma_log, w.sigma_log, w.sigma_log, w.sigma_offset]);
    }
    let floors: Vec<f64> = deviation.iter().map(|d| 0.05 * d).collect();
    // The policy a search vector is.
    let policy_at = |v: &[f64]| -> Result<Drawn> {
        let parameters: [f64; PARAMETERS] = std::array::from_fn(|k| v[k]);
        let weights = plan
            .weight_search
            .map(|_| weights_at(start_weights, &std::array::from_fn(|k| v[PARAMETERS + k])));
        let features = weights.map_or(plan.features, FeatureSet::WeightedMoments);
        let network = network(&parameters, &gaps, plan.anchor);
        let bytes = policy_file(case, features, &network, WeightType::F32)?;
        Ok(Drawn {
            parameters,
            weights,
            features,
            network,
            bytes,
        })
    };
    let mut rng = stream(plan.collection.seed, 0, Stream::Training);
    let mut mean = vec![0.0f64; deviation.len()];
    let mut vectors: Vec<Vec<f64>> = Vec::new();
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut best: Option<usize> = None;
    for generation in 0..plan.generations {
        let mut drawn = vec![mean.clone()];
        for _ in 0..plan.population {
            drawn.push(
                mean.iter()
                    .zip(&deviation)
                    .map(|(m, d)| m + d * normal(&mut rng))
                    .collect(),
            );
        }
        let start = candidates.len();
        for vector in drawn {
            let policy = policy_at(&vector)?;
            let bytes = policy.bytes.as_slice();
            let screened = match (&plan.screen, screen_base) {
                (Some(screen), Some(b)) => {
                    let e = screen.evaluate(bytes, "search candidate")?;
                    (e.p_fail > b.p_fail + plan.screen_margin).then_some(e)
                }
                _ => None,
            };
            let (evaluation, evaluated) = match screened {
                Some(e) => (e, false),
                None => (evaluator.evaluate(bytes, "search candidate")?, true),
            };
            let candidate = Candidate {
                generation,
                parameters: policy.parameters,
                space_aware_weights: policy.weights,
                evaluation,
                evaluated,
            };
            let is_best =
                evaluated && best.is_none_or(|b| evaluation.better_than(&candidates[b].evaluation));
            if is_best {
                best = Some(candidates.len());
            }
            // With a final selection the file written as the search goes is still the best
            // by the search's own evaluation: the one kept if the run is cut off.
            on_candidate(&candidate, is_best.then_some(bytes))?;
            candidates.push(candidate);
            vectors.push(vector);
        }
        // The elite: the best of the candidates that passed the screen. If none did, the
        // draws were too far: the same mean, half the deviations.
        let ranked = ranked(&candidates, start);
        let elite = &ranked[..plan.elite.min(ranked.len())];
        if elite.is_empty() {
            for d in &mut deviation {
                *d *= 0.5;
            }
            continue;
        }
        for k in 0..mean.len() {
            let values: Vec<f64> = elite.iter().map(|&i| vectors[i][k]).collect();
            let m = values.iter().sum::<f64>() / values.len() as f64;
            let var = values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / values.len() as f64;
            mean[k] = m;
            // A floor keeps the search from collapsing on a lucky draw.
            deviation[k] = var.sqrt().max(floors[k]);
        }
    }
    let mut best = best.unwrap_or(0);
    let final_selection = match &plan.final_selection {
        None => None,
        Some(f) => {
            let ranked = ranked(&candidates, 0);
            // A vector evaluated twice (a mean kept when no draw passed the screen) is one
            // candidate.
            let mut chosen: Vec<usize> = Vec::new();
            for i in ranked {
                if chosen.len() < f.candidates && !chosen.iter().any(|&c| vectors[c] == vectors[i])
                {
                    chosen.push(i);
                }
            }
            let mut finals = Vec::new();
            for i in chosen {
                let policy = policy_at(&vectors[i])?;
                finals.push((i, f.evaluator.evaluate(&policy.bytes, "search candidate")?));
            }
            finals.sort_by(|a, b| order(&a.1, &b.1));
            if let Some(&(i, _)) = finals.first() {
                best = i;
            }
            Some(FinalOutcome {
                base: f.evaluator.evaluate_policy(base)?,
                candidates: finals,
            })
        }
    };
    let Drawn {
        features, network, ..
    } = policy_at(&vectors[best])?;
    Ok(Outcome {
        base: base_eval,
        network,
        features,
        candidates,
        best,
        gaps,
        final_selection,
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

    #[test]
    fn weight_coordinates_scale_the_weights_and_shift_the_offset() {
        let start = SpaceAwareWeights::PAPER;
        assert_eq!(weights_at(start, &[0.0; 4]), start);
        let w = weights_at(start, &[2f64.ln(), -(2f64.ln()), 0.0, 0.25]);
        assert!((w.upwind - 2.0).abs() < 1e-6 && (w.downwind - 0.5).abs() < 1e-6);
        assert_eq!((w.entropy, w.offset), (1.0, -0.25));
        // However far a draw, the weights stay ones a file may carry.
        for z in [[1e3, -1e3, 50.0, 1e9], [-1e3, 1e3, -50.0, -1e9]] {
            let w = weights_at(start, &z);
            assert_eq!(w.check(), Ok(()), "{w:?}");
        }
        assert_eq!(
            weights_at(start, &[1e3, 0.0, 0.0, 0.0]).upwind,
            SpaceAwareWeights::MAX
        );
    }
}
