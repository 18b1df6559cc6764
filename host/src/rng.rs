//! Seeded random numbers: one independent, reproducible stream per (seed, episode, purpose).

use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The generator every simulation uses.
pub type SimRng = Pcg64Mcg;

/// What a stream is used for, so that streams of one episode never overlap.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Stream {
    /// Initial hit, true source and hits.
    Environment = 1,
    /// The policy's own randomness (random walk).
    Policy = 2,
    /// A solver's exploration while it collects data (random moves, which beliefs to keep).
    Exploration = 3,
    /// A learner's own draws: initial weights, minibatches.
    Training = 4,
}

/// SplitMix64 finaliser: a bijective mix that decorrelates nearby seeds.
const fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed `k` of a family `tag` derived from `seed`: far from `seed` and from small seeds, so
/// that derived runs never replay the searches of a run seeded by hand (an evaluation's).
pub const fn derived_seed(seed: u64, tag: u64, k: u64) -> u64 {
    mix(mix(seed ^ tag) ^ k)
}

/// The stream for `purpose` in episode `episode` of a run seeded with `seed`.
pub fn stream(seed: u64, episode: u64, purpose: Stream) -> SimRng {
    SimRng::seed_from_u64(mix(mix(mix(seed) ^ episode) ^ purpose as u64))
}

/// A uniform draw in `[0, 1)` with 53 random bits.
pub fn uniform(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The index drawn from the (not necessarily normalised) weights `w` by inverse CDF with the
/// uniform `u`; the last index with positive weight if rounding leaves `u` past the end.
pub fn pick(weights: impl IntoIterator<Item = f64>, u: f64) -> usize {
    let weights: Vec<f64> = weights.into_iter().collect();
    let total: f64 = weights.iter().sum();
    let target = u * total;
    let mut cumulative = 0.0;
    let mut last = 0;
    for (i, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            cumulative += w;
            last = i;
            if target < cumulative {
                return i;
            }
        }
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        let a = stream(1, 0, Stream::Environment).next_u64();
        assert_eq!(a, stream(1, 0, Stream::Environment).next_u64());
        assert_ne!(a, stream(1, 1, Stream::Environment).next_u64());
        assert_ne!(a, stream(1, 0, Stream::Policy).next_u64());
        assert_ne!(a, stream(2, 0, Stream::Environment).next_u64());
    }

    #[test]
    fn pick_follows_weights() {
        assert_eq!(pick([0.0, 1.0, 0.0], 0.0), 1);
        assert_eq!(pick([0.5, 0.5], 0.49), 0);
        assert_eq!(pick([0.5, 0.5], 0.51), 1);
        assert_eq!(pick([0.5, 0.5, 0.0], 0.999_999_999_999), 1);
    }
}
