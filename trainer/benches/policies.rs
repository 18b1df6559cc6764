//! Decision latency of policy-file policies, against the time to merely stream their bytes.
//!
//! Networks on `isotropic-small` with D4 averaging (as evaluated): the paper's size
//! (1369-512-512-512-1), OTTO's zoo network (3 x 128, on its own case), and a compact
//! 1369-64-64-1, and on `windy-detections` with y-flip averaging 13041-16-16-1 and
//! 13041-64-64-1 (the windy runs' sizes), each in f32 and i8; alpha-vector sets of 100, 1,000 and 10,000 vectors on
//! `isotropic-small`, dense and (1,000 and 10,000) in rank 30, and in rank 56 with the bundled
//! `windy-rare` set's 2,494 vectors, each low-rank set in f32 and i8 (the windy-rare ones also
//! closed under the y-flip, as bundled, `…-yflip`). Each policy's bytes are also summed as `u64`s (`stream/…`), which is what
//! reading them from memory costs at best; the table printed at the end gives, per policy, the
//! bytes a decision reads and the ratio decision / stream (1 would be at the memory limit), and
//! the multiply-adds of a decision and their rate. A network decision applies every weight to
//! the whole batch of `4·H·copies` successors (96 to 160 here), so it is bound by arithmetic,
//! not by memory: its ratio is of the order of the batch.
//!
//! Run: `cargo bench -p plume-trainer --bench policies` (add `-- --quick` for a fast pass).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group};
use plume_runtime::case::{Case, NamedCase, Preset};
use plume_runtime::file::{LOW_RANK_BLOCK, PolicyFile, WeightType};
use plume_runtime::grid::{Action, Symmetry};
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{FilePolicy, Policy};
use plume_runtime::prior::initial_belief;
use plume_trainer::io::otto_keras;
use plume_trainer::io::policy_file::{self, Dense, Network};
use rand_core::{RngCore, SeedableRng};

/// A network of the given hidden widths with random weights (decision cost does not depend
/// on the values: the belief is dense and no activation is skipped).
fn random_network(inputs: usize, hidden: &[usize], seed: u64, symmetry: Symmetry) -> Network {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut widths = vec![inputs];
    widths.extend_from_slice(hidden);
    widths.push(1);
    let layers = widths
        .windows(2)
        .map(|w| {
            let scale = (2.0 / w[0] as f32).sqrt();
            Dense {
                inputs: w[0],
                outputs: w[1],
                kernel: (0..w[0] * w[1])
                    .map(|_| (rng.next_u32() as f32 / u32::MAX as f32 - 0.5) * scale)
                    .collect(),
                bias: vec![0.01; w[1]],
            }
        })
        .collect();
    Network { layers, symmetry }
}

fn zoo_network() -> Network {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/reference/otto-zoo/zoo_model_2_1_4.h5");
    otto_keras::read_network(&path, Symmetry::D4).expect("zoo weights")
}

fn alpha_file(case: &Case, count: usize) -> Vec<u8> {
    let len = case.grid().offsets();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(count as u64);
    let actions: Vec<u8> = (0..count).map(|_| (rng.next_u32() % 4) as u8).collect();
    let vectors: Vec<f32> = (0..count * len)
        .map(|_| -((rng.next_u32() % 10_000) as f32) / 100.0)
        .collect();
    policy_file::write_alpha_vectors(case, &actions, &vectors, false).unwrap()
}

/// A low-rank set of `count` vectors over `rank` basis vectors (`plume compress`'s kind), its
/// numbers in `f32` or, as `plume export i8` writes them, in `i8`.
fn low_rank_file(case: &Case, count: usize, rank: usize, weights: WeightType) -> Vec<u8> {
    let len = case.grid().offsets();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64((count + rank) as u64);
    let mut uniform = || (rng.next_u32() % 10_000) as f32 / 10_000.0 - 0.5;
    let actions: Vec<u8> = (0..count).map(|k| (k % 4) as u8).collect();
    let basis: Vec<f32> = (0..rank * len).map(|_| uniform()).collect();
    let coefficients: Vec<f32> = (0..count * rank).map(|_| 100.0 * uniform()).collect();
    let write = match weights {
        WeightType::F32 => policy_file::write_low_rank_alpha_vectors,
        WeightType::I8 => policy_file::write_low_rank_alpha_vectors_i8,
    };
    write(case, &actions, &basis, &coefficients, false).unwrap()
}

/// Bytes a low-rank decision reads: the basis rows over the grid's `rows` offsets and every
/// coefficient, in the numbers' width, and in `i8` their scales (one per block of the rows
/// read, one per column).
fn low_rank_read(rows: usize, count: usize, rank: usize, weights: WeightType) -> usize {
    match weights {
        WeightType::F32 => 4 * (rank * rows + count * rank),
        WeightType::I8 => {
            rank * rows + count * rank + 4 * rank * rows.div_ceil(LOW_RANK_BLOCK) + 4 * rank
        }
    }
}

/// Sums `bytes` as little-endian `u64`: one pass over the bytes at memory speed.
fn stream(bytes: &[u8]) -> u64 {
    bytes.chunks_exact(8).fold(0u64, |acc, c| {
        acc.wrapping_add(u64::from_le_bytes(c.try_into().unwrap()))
    })
}

struct Entry {
    name: String,
    case: Case,
    bytes: Vec<u8>,
    /// Bytes one decision reads from the policy.
    read: usize,
    /// Multiply-adds of one decision (networks: the batch through every layer, the first one
    /// over the grid's window only; alpha vectors: the rows read).
    macs: usize,
}

/// Multiply-adds of one network decision on `case`.
fn network_macs(case: &Case, file: &PolicyFile<'_>) -> usize {
    let net = file.network().unwrap();
    let batch = 4 * case.hit_values() * net.symmetry().copies();
    let layers = net.layers();
    let first = case.grid().cells() * layers[0].outputs();
    let rest: usize = layers[1..].iter().map(|l| l.inputs() * l.outputs()).sum();
    batch * (first + rest)
}

fn entries() -> Vec<Entry> {
    let small = Preset::IsotropicSmall.case();
    let zoo = NamedCase::IsotropicZooR4.case();
    let windy = Preset::WindyDetections.case();
    let inputs = small.grid().offsets();
    let windy_inputs = windy.grid().offsets();
    let mut out = Vec::new();
    for (name, case, net) in [
        (
            "paper-1369-512x3",
            small,
            random_network(inputs, &[512, 512, 512], 1, Symmetry::D4),
        ),
        ("zoo-1369-128x3", zoo, zoo_network()),
        (
            "compact-1369-64x2",
            small,
            random_network(inputs, &[64, 64], 2, Symmetry::D4),
        ),
        // The windy networks of the README's DQN and API runs (y-flip averaging).
        (
            "windy-13041-16x2",
            windy,
            random_network(windy_inputs, &[16, 16], 3, Symmetry::YFlip),
        ),
        (
            "windy-13041-64x2",
            windy,
            random_network(windy_inputs, &[64, 64], 4, Symmetry::YFlip),
        ),
    ] {
        for weights in [WeightType::F32, WeightType::I8] {
            let bytes = policy_file::write_network(&case, &net, weights).unwrap();
            let file = PolicyFile::parse(&bytes).unwrap();
            let read = file.network().unwrap().weight_bytes();
            let macs = network_macs(&case, &file);
            out.push(Entry {
                name: format!("{name}-{}", weights.name()),
                case,
                bytes,
                read,
                macs,
            });
        }
    }
    let rows = usize::from(small.grid().nx()) * (2 * usize::from(small.grid().ny()) - 1);
    for count in [100, 1_000, 10_000] {
        let bytes = alpha_file(&small, count);
        out.push(Entry {
            name: format!("alpha-{count}"),
            case: small,
            bytes,
            // The nx rows of each vector that the grid covers (nx · (2ny-1) f32; the window
            // proper is nx · ny of them, but its rows are 2ny-1 apart, so the cache lines
            // are about the same).
            read: 4 * count * rows,
            macs: count * rows,
        });
    }
    // The same policies stored in rank 30 (the bundled isotropic-small set's): 30 projections
    // of the belief, then 30 numbers per vector.
    // On windy-rare, the bundled rank-56 set's shape (2,494 vectors; 2,336 in the first one).
    let rare = Preset::WindyRare.case();
    let rare_rows = usize::from(rare.grid().nx()) * (2 * usize::from(rare.grid().ny()) - 1);
    for (case, rows, count, rank) in [
        (small, rows, 1_000, 30),
        (small, rows, 10_000, 30),
        (rare, rare_rows, 2_494, 56),
    ] {
        for weights in [WeightType::F32, WeightType::I8] {
            let prefix = if case == rare { "windy-rare-" } else { "" };
            let bytes = low_rank_file(&case, count, rank, weights);
            let (read, macs) = (
                low_rank_read(rows, count, rank, weights),
                rank * rows + count * rank,
            );
            if case == rare {
                // The bundled set is closed under the y-flip: the same numbers read and
                // multiplied once for the belief and once for its mirror.
                let file = PolicyFile::parse(&bytes).unwrap();
                out.push(Entry {
                    name: format!("{prefix}alpha-{count}-rank-{rank}-{}-yflip", weights.name()),
                    case,
                    bytes: policy_file::with_alpha_symmetry(&file, Symmetry::YFlip).unwrap(),
                    read: 2 * read,
                    macs: 2 * macs,
                });
            }
            out.push(Entry {
                name: format!("{prefix}alpha-{count}-rank-{rank}-{}", weights.name()),
                case,
                bytes,
                read,
                macs,
            });
        }
    }
    out
}

fn bench_policies(c: &mut Criterion) {
    for entry in entries() {
        let case = entry.case;
        let file = PolicyFile::load(&entry.bytes, &case).unwrap();
        let mut table = vec![0.0f32; Likelihood::<f32>::table_len(&case)];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut storage = vec![0.0f32; case.grid().cells()];
        let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
        for action in [Action::XMinus, Action::XMinus, Action::YPlus] {
            let cell = case.grid().step_or_stay(belief.agent(), action);
            belief.observe(&lik, cell, 0).unwrap();
        }
        let mut scratch = vec![0.0f32; FilePolicy::<f32>::scratch_len(&file)];
        let mut policy = FilePolicy::new(&file, lik, &mut scratch).unwrap();
        c.bench_function(&format!("decide/{}", entry.name), |b| {
            b.iter(|| black_box(policy.choose(black_box(&belief)).unwrap()))
        });
        c.bench_function(&format!("stream/{}", entry.name), |b| {
            b.iter(|| black_box(stream(black_box(&entry.bytes))))
        });
    }
}

/// Criterion's mean estimate of a benchmark, in ns, from its `estimates.json`.
fn mean_ns(id: &str) -> Option<f64> {
    let dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"));
    let path = dir.join("criterion").join(id).join("new/estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    json["mean"]["point_estimate"].as_f64()
}

fn report() {
    println!(
        "\n{:<24} {:>12} {:>12} {:>12} {:>10} {:>8} {:>10} {:>8}",
        "policy", "file bytes", "read/decide", "decide", "stream", "ratio", "MMAC", "GMAC/s"
    );
    for entry in entries() {
        let (Some(decide), Some(stream)) = (
            mean_ns(&format!("decide_{}", entry.name)),
            mean_ns(&format!("stream_{}", entry.name)),
        ) else {
            continue;
        };
        // Time to stream the bytes a decision reads, from the measured rate over the file.
        let stream_read = stream * entry.read as f64 / entry.bytes.len() as f64;
        println!(
            "{:<24} {:>12} {:>12} {:>10.1}us {:>8.1}us {:>8.1} {:>10.2} {:>8.2}",
            entry.name,
            entry.bytes.len(),
            entry.read,
            decide / 1e3,
            stream_read / 1e3,
            decide / stream_read,
            entry.macs as f64 / 1e6,
            entry.macs as f64 / decide
        );
    }
}

criterion_group!(benches, bench_policies);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    report();
}
