//! Writing plume policy files (the format, and reading it, live in `plume_runtime::file`).
//!
//! The writer lays a file out with the runtime's own [`FileLayout`], so that what it writes is
//! by construction what the runtime reads; [`read_network`] and [`read_alpha_vectors`] go back
//! to owned weights, and a written file read back and written again is bit-identical.

use crate::error::{Context, Result, bail};
use plume_runtime::case::Case;
use plume_runtime::features::FeatureSet;
use plume_runtime::file::{
    AlphaSpec, CaseSpec, FeatureNetworkSpec, FileLayout, Header, LOW_RANK_BLOCK, LowRankAlphaSpec,
    NetworkSpec, NetworkView, PolicyFile, PolicySpec, Section, WeightType, write_file,
};
use plume_runtime::grid::{Action, Symmetry};

/// One dense layer, `y = x · kernel + bias`, in `f32`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Row-major `(inputs, outputs)`: `kernel[i * outputs + o]`.
    pub kernel: Vec<f32>,
    /// `outputs` biases.
    pub bias: Vec<f32>,
}

/// A value network in memory: dense layers, ReLU between them, and its averaging group.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// The layers, input first.
    pub layers: Vec<Dense>,
    /// The group `V` is averaged over at decision time.
    pub symmetry: Symmetry,
}

impl Network {
    /// Checks that consecutive layers fit and every array has its length.
    pub fn check(&self) -> Result<()> {
        if self.layers.is_empty() {
            bail!("a network needs at least one layer");
        }
        for (l, layer) in self.layers.iter().enumerate() {
            if layer.kernel.len() != layer.inputs * layer.outputs {
                bail!(
                    "layer {l}: kernel has {} weights, {}x{} expected",
                    layer.kernel.len(),
                    layer.inputs,
                    layer.outputs
                );
            }
            if layer.bias.len() != layer.outputs {
                bail!(
                    "layer {l}: {} biases, {} expected",
                    layer.bias.len(),
                    layer.outputs
                );
            }
            if let Some(i) = layer
                .kernel
                .iter()
                .chain(&layer.bias)
                .position(|v| !v.is_finite())
            {
                bail!("layer {l}: parameter {i} is not finite");
            }
            if let Some(next) = self.layers.get(l + 1)
                && next.inputs != layer.outputs
            {
                bail!(
                    "layer {}: {} inputs after {} outputs",
                    l + 1,
                    next.inputs,
                    layer.outputs
                );
            }
        }
        Ok(())
    }

    /// Number of parameters (weights and biases).
    pub fn parameters(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.kernel.len() + l.bias.len())
            .sum()
    }
}

/// An `i8` quantisation of one kernel: `w ≈ q · scale[o]`, symmetric, per output channel,
/// with the channel's largest magnitude mapped to 127.
pub fn quantise(layer: &Dense) -> (Vec<i8>, Vec<f32>) {
    let mut scales = vec![0.0f32; layer.outputs];
    for (i, w) in layer.kernel.iter().enumerate() {
        let o = i % layer.outputs;
        scales[o] = scales[o].max(w.abs());
    }
    for s in &mut scales {
        *s /= 127.0;
    }
    let q = layer
        .kernel
        .iter()
        .enumerate()
        .map(|(i, &w)| {
            let s = scales[i % layer.outputs];
            if s > 0.0 {
                (w / s).round().clamp(-127.0, 127.0) as i8
            } else {
                0
            }
        })
        .collect();
    (q, scales)
}

/// The file of `header` with the payload that `fill` writes into each section, laid out,
/// framed and checked by the runtime's own writer.
fn assemble(header: &Header, fill: impl FnMut(Section, &mut [u8])) -> Result<Vec<u8>> {
    let layout = FileLayout::for_header(header)?;
    let mut bytes = vec![0u8; layout.total_len()];
    write_file(header, &mut bytes, fill)?;
    // What the runtime accepts is the definition of a valid file.
    PolicyFile::parse(&bytes)
        .map_err(|e| crate::error::invalid!("written file does not load: {e}"))?;
    Ok(bytes)
}

fn put_f32s(out: &mut [u8], values: &[f32]) {
    for (chunk, v) in out.chunks_exact_mut(4).zip(values) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

/// The policy file of `net` for `case`, kernels stored as `weights`.
pub fn write_network(case: &Case, net: &Network, weights: WeightType) -> Result<Vec<u8>> {
    write_layers(case, net, weights, PolicySpec::ValueNetwork)
}

/// The policy file of a feature network `net` reading `features` for `case` (no averaging:
/// `net.symmetry` must be [`Symmetry::None`]), kernels stored as `weights`.
pub fn write_feature_network(
    case: &Case,
    features: FeatureSet,
    net: &Network,
    weights: WeightType,
) -> Result<Vec<u8>> {
    write_layers(case, net, weights, |network| {
        PolicySpec::FeatureNetwork(FeatureNetworkSpec { features, network })
    })
}

/// The file of `net`'s layers, the header's policy made by `policy` from their shape.
fn write_layers(
    case: &Case,
    net: &Network,
    weights: WeightType,
    policy: impl FnOnce(NetworkSpec) -> PolicySpec,
) -> Result<Vec<u8>> {
    net.check()?;
    let mut widths = heapless::Vec::new();
    widths
        .push(net.layers[0].inputs as u32)
        .map_err(|_| crate::error::invalid!("too many layers"))?;
    for layer in &net.layers {
        widths
            .push(layer.outputs as u32)
            .map_err(|_| crate::error::invalid!("at most 8 layers"))?;
    }
    let header = Header {
        case: CaseSpec::of(case),
        policy: policy(NetworkSpec {
            widths,
            weights,
            symmetry: net.symmetry,
        }),
    };
    let quantised: Vec<(Vec<i8>, Vec<f32>)> = match weights {
        WeightType::I8 => net.layers.iter().map(quantise).collect(),
        WeightType::F32 => Vec::new(),
    };
    assemble(&header, |section, out| match section {
        Section::Kernel(l) => match weights {
            WeightType::F32 => put_f32s(out, &net.layers[l].kernel),
            WeightType::I8 => {
                for (o, &q) in out.iter_mut().zip(&quantised[l].0) {
                    *o = q as u8;
                }
            }
        },
        Section::Scales(l) => put_f32s(out, &quantised[l].1),
        Section::Bias(l) => put_f32s(out, &net.layers[l].bias),
        _ => {}
    })
}

/// The policy file of an alpha-vector set for `case`: `vectors` is `actions.len()` rows of
/// `(2nx-1)(2ny-1)` entries in the agent-centred layout.
pub fn write_alpha_vectors(
    case: &Case,
    actions: &[u8],
    vectors: &[f32],
    lookahead: bool,
) -> Result<Vec<u8>> {
    let len = case.grid().offsets();
    if vectors.len() != actions.len() * len {
        bail!(
            "{} vector entries for {} vectors of {len}",
            vectors.len(),
            actions.len()
        );
    }
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::AlphaVectors(AlphaSpec {
            count: u32::try_from(actions.len()).context("too many vectors")?,
            lookahead,
            symmetry: Symmetry::None,
        }),
    };
    assemble(&header, |section, out| match section {
        Section::Actions => out.copy_from_slice(actions),
        Section::Vectors => put_f32s(out, vectors),
        _ => {}
    })
}

/// The policy file of a low-rank alpha-vector set for `case`: vector `k` is
/// `Σ_j coefficients[k·rank + j] · basis[j]`, `basis` being `rank` rows of `(2nx-1)(2ny-1)`
/// entries in the agent-centred layout.
pub fn write_low_rank_alpha_vectors(
    case: &Case,
    actions: &[u8],
    basis: &[f32],
    coefficients: &[f32],
    lookahead: bool,
) -> Result<Vec<u8>> {
    let spec = low_rank_spec(case, actions, basis, coefficients, lookahead)?;
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::LowRankAlphaVectors(spec),
    };
    assemble(&header, |section, out| match section {
        Section::Actions => out.copy_from_slice(actions),
        Section::Basis => put_f32s(out, basis),
        Section::Coefficients => put_f32s(out, coefficients),
        _ => {}
    })
}

/// The shape of a low-rank set given as `rank` basis rows of the case's offsets and `count ·
/// rank` coefficients, checked.
fn low_rank_spec(
    case: &Case,
    actions: &[u8],
    basis: &[f32],
    coefficients: &[f32],
    lookahead: bool,
) -> Result<LowRankAlphaSpec> {
    let len = case.grid().offsets();
    if actions.is_empty() || basis.is_empty() || !basis.len().is_multiple_of(len) {
        bail!(
            "{} basis entries and {} vectors: not a whole number of basis vectors of {len}",
            basis.len(),
            actions.len()
        );
    }
    let rank = basis.len() / len;
    if coefficients.len() != actions.len() * rank {
        bail!(
            "{} coefficients for {} vectors of rank {rank}",
            coefficients.len(),
            actions.len()
        );
    }
    Ok(LowRankAlphaSpec {
        count: u32::try_from(actions.len()).context("too many vectors")?,
        rank: u32::try_from(rank).context("rank too large")?,
        lookahead,
        symmetry: Symmetry::None,
    })
}

/// `file`'s alpha-vector set with its header saying that the set is closed under `symmetry`
/// (the same numbers; [`Symmetry::None`] takes it back): the policy's value becomes the larger
/// of each vector's at the belief and at its mirror ([`AlphaSpec::symmetry`]), so that the
/// vectors count twice at twice a decision's work.
pub fn with_alpha_symmetry(file: &PolicyFile<'_>, symmetry: Symmetry) -> Result<Vec<u8>> {
    let mut header = file.header().clone();
    match &mut header.policy {
        PolicySpec::AlphaVectors(spec) => spec.symmetry = symmetry,
        PolicySpec::LowRankAlphaVectors(spec) | PolicySpec::LowRankAlphaVectorsI8(spec) => {
            spec.symmetry = symmetry
        }
        PolicySpec::ValueNetwork(_) | PolicySpec::FeatureNetwork(_) => bail!(
            "a {}, not an alpha-vector set (a network's file says its own averaging)",
            header.policy.kind_name()
        ),
    }
    let (bytes, old) = (file.bytes(), file.layout());
    // Every section is as long in both files; a version-1 `i8` set has no offsets section,
    // and its copy's offsets stay 0.
    assemble(&header, |section, out| {
        if let Some(range) = old.section(section) {
            out.copy_from_slice(&bytes[range]);
        }
    })
}

/// Symmetric `i8` quantisation of `values` in groups of `group` consecutive numbers (the last
/// one possibly shorter): `v ≈ q · scale[g]`, each group's largest magnitude mapped to 127.
fn quantise_groups(values: &[f32], group: usize) -> (Vec<i8>, Vec<f32>) {
    let mut q = Vec::with_capacity(values.len());
    let mut scales = Vec::with_capacity(values.len().div_ceil(group));
    for chunk in values.chunks(group) {
        let scale = chunk.iter().fold(0.0f32, |m, v| m.max(v.abs())) / 127.0;
        scales.push(scale);
        q.extend(chunk.iter().map(|&v| {
            if scale > 0.0 {
                (v / scale).round().clamp(-127.0, 127.0) as i8
            } else {
                0
            }
        }));
    }
    (q, scales)
}

/// A low-rank set's numbers as its `i8` copy stores them ([`quantise_low_rank`]).
#[derive(Clone, Debug, PartialEq)]
pub struct QuantisedLowRank {
    /// The basis rows, `q` of `q · scale`.
    pub basis: Vec<i8>,
    /// One scale per [`LOW_RANK_BLOCK`] entries of each basis row, row-major `(rank, blocks)`.
    pub basis_scales: Vec<f32>,
    /// Row-major `(count, rank)`, `q_kj` of `c_kj = o_j + q_kj · s_j`.
    pub coefficients: Vec<i8>,
    /// `s_j`, one per basis vector.
    pub coefficient_scales: Vec<f32>,
    /// `o_j`, one per basis vector.
    pub coefficient_offsets: Vec<f32>,
}

/// The `i8` copy of a low-rank set (`rank` basis rows of `len` entries, `count · rank`
/// coefficients): each basis row in blocks of [`LOW_RANK_BLOCK`] entries with a scale each,
/// and the coefficients by column, each with an offset (the middle of the column's range) and
/// a scale. Per-row scales lose far more here than in a network's kernel: on `windy-rare` a
/// basis row spans entries from near 0 to its largest, and the coefficients of later basis
/// vectors are orders of magnitude below the first's. Without the offsets the first column
/// (5,682 to 5,698 there, a step of 45 at one scale) is nearly one number, and the `i8` copy
/// searched 4.6 % longer than the `f32` set.
pub fn quantise_low_rank(basis: &[f32], coefficients: &[f32], rank: usize) -> QuantisedLowRank {
    let len = basis.len() / rank.max(1);
    let (mut basis_q, mut basis_scales) = (Vec::new(), Vec::new());
    for row in basis.chunks(len.max(1)) {
        let (q, s) = quantise_groups(row, LOW_RANK_BLOCK);
        basis_q.extend(q);
        basis_scales.extend(s);
    }
    let count = coefficients.len() / rank.max(1);
    let mut coefficients_q = vec![0i8; coefficients.len()];
    let (mut coefficient_scales, mut coefficient_offsets) = (Vec::new(), Vec::new());
    for j in 0..rank {
        let column = || (0..count).map(|k| coefficients[k * rank + j]);
        let (low, high) = column().fold((f32::INFINITY, f32::NEG_INFINITY), |(low, high), c| {
            (low.min(c), high.max(c))
        });
        let offset = if count == 0 {
            0.0
        } else {
            0.5 * low + 0.5 * high
        };
        let centred: Vec<f32> = column().map(|c| c - offset).collect();
        let (q, s) = quantise_groups(&centred, count.max(1));
        for (k, q) in q.into_iter().enumerate() {
            coefficients_q[k * rank + j] = q;
        }
        coefficient_scales.push(s.first().copied().unwrap_or(0.0));
        coefficient_offsets.push(offset);
    }
    QuantisedLowRank {
        basis: basis_q,
        basis_scales,
        coefficients: coefficients_q,
        coefficient_scales,
        coefficient_offsets,
    }
}

/// [`write_low_rank_alpha_vectors`] with the basis and coefficients stored in `i8`
/// ([`quantise_low_rank`]): a quarter of the bytes.
pub fn write_low_rank_alpha_vectors_i8(
    case: &Case,
    actions: &[u8],
    basis: &[f32],
    coefficients: &[f32],
    lookahead: bool,
) -> Result<Vec<u8>> {
    let spec = low_rank_spec(case, actions, basis, coefficients, lookahead)?;
    let quantised = quantise_low_rank(basis, coefficients, spec.rank as usize);
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::LowRankAlphaVectorsI8(spec),
    };
    let put_i8s = |out: &mut [u8], values: &[i8]| {
        for (b, &q) in out.iter_mut().zip(values) {
            *b = q as u8;
        }
    };
    assemble(&header, |section, out| match section {
        Section::Actions => out.copy_from_slice(actions),
        Section::Basis => put_i8s(out, &quantised.basis),
        Section::Coefficients => put_i8s(out, &quantised.coefficients),
        Section::BasisScales => put_f32s(out, &quantised.basis_scales),
        Section::CoefficientScales => put_f32s(out, &quantised.coefficient_scales),
        Section::CoefficientOffsets => put_f32s(out, &quantised.coefficient_offsets),
        _ => {}
    })
}

/// The averaging group the reference evaluates a case's networks with: the square's 8
/// symmetries on isotropic square grids, the `y` flip otherwise.
pub fn default_symmetry(case: &Case) -> Symmetry {
    if case.hit_model().is_isotropic() && case.grid().nx() == case.grid().ny() {
        Symmetry::D4
    } else {
        Symmetry::YFlip
    }
}

/// What `plume inspect` prints: the header, parameter count, and the flash and RAM the policy
/// needs on a robot running the runtime in `f32`.
pub fn describe(file: &PolicyFile<'_>) -> String {
    use plume_runtime::model::{HitModel, Likelihood};
    use plume_runtime::policy::{FilePolicy, ValueNetwork};
    use std::fmt::Write;
    let header = file.header();
    let case = file.case();
    let grid = case.grid();
    let mut out = String::new();
    let bytes = file.bytes();
    let crc = u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap_or([0; 4]));
    let _ = writeln!(
        out,
        "format       plume policy file v{}, {} bytes, CRC-32 {crc:#010x}",
        file.version(),
        bytes.len()
    );
    let _ = writeln!(out, "kind         {}", header.policy.kind_name());
    let model = match *case.hit_model() {
        HitModel::Isotropic {
            lambda_over_dx,
            r_dt,
        } => format!("isotropic, lambda_over_dx {lambda_over_dx}, R_dt {r_dt}"),
        HitModel::Windy {
            r_bar,
            v_bar,
            tau_bar,
        } => format!("windy, R_bar {r_bar}, V_bar {v_bar}, tau_bar {tau_bar}"),
    };
    let _ = writeln!(
        out,
        "case         {}x{}, start {}, {model}, {} hit values, Tmax {}",
        grid.nx(),
        grid.ny(),
        case.start(),
        case.hit_values(),
        case.t_max()
    );
    let (parameters, streamed) = match &header.policy {
        PolicySpec::ValueNetwork(spec) => {
            let widths: Vec<String> = spec.widths.iter().map(u32::to_string).collect();
            let copies = spec.symmetry.copies();
            let _ = writeln!(
                out,
                "layers       {} ({} weights), ReLU hidden, linear output",
                widths.join("-"),
                spec.weights.name()
            );
            let _ = writeln!(
                out,
                "symmetry     {:?}: V averaged over {copies} cop{}; batch of {} successor inputs per decision",
                spec.symmetry,
                if copies == 1 { "y" } else { "ies" },
                ValueNetwork::<f32>::batch(case.hit_values(), copies)
            );
            let streamed = file.network().map_or(0, |n| n.weight_bytes());
            (spec.parameters(), streamed)
        }
        PolicySpec::FeatureNetwork(spec) => {
            let widths: Vec<String> = spec.network.widths.iter().map(u32::to_string).collect();
            let _ = writeln!(
                out,
                "layers       {} ({} weights), ReLU hidden, linear output",
                widths.join("-"),
                spec.network.weights.name()
            );
            let _ = writeln!(
                out,
                "features     {} ({} per belief); batch of {} successor rows per decision",
                spec.features.name(),
                spec.features.len(),
                4 * case.hit_values()
            );
            if let FeatureSet::WeightedMoments(w) = spec.features {
                let sign = if w.offset < 0.0 { '-' } else { '+' };
                let _ = writeln!(
                    out,
                    "x_7          log2({} D_up + {} D_down + D_across + {} 2^(H-1) {sign} {})",
                    w.upwind,
                    w.downwind,
                    w.entropy,
                    w.offset.abs()
                );
            }
            let streamed = file.feature_network().map_or(0, |(_, n)| n.weight_bytes());
            (spec.network.parameters(), streamed)
        }
        PolicySpec::AlphaVectors(spec) => {
            let _ = writeln!(
                out,
                "vectors      {} of {} entries (f32); decision: {}",
                spec.count,
                grid.offsets(),
                alpha_decision(spec.lookahead, spec.symmetry)
            );
            let n = spec.count as usize * grid.offsets();
            // The nx rows of each vector that the grid covers, read contiguously (once per
            // copy of the belief).
            let rows = usize::from(grid.nx()) * (2 * usize::from(grid.ny()) - 1);
            (n, spec.count as usize * rows * 4 * spec.symmetry.copies())
        }
        PolicySpec::LowRankAlphaVectors(spec) | PolicySpec::LowRankAlphaVectorsI8(spec) => {
            let weights = match header.policy {
                PolicySpec::LowRankAlphaVectorsI8(_) => WeightType::I8,
                _ => WeightType::F32,
            };
            let _ = writeln!(
                out,
                "vectors      {} of {} entries, in rank {} ({} basis and coefficients); \
                 decision: {}",
                spec.count,
                grid.offsets(),
                spec.rank,
                weights.name(),
                alpha_decision(spec.lookahead, spec.symmetry)
            );
            let (count, rank) = (spec.count as usize, spec.rank as usize);
            // The basis' rows that the grid covers, and every coefficient (with their
            // scales in `i8`).
            let rows = usize::from(grid.nx()) * (2 * usize::from(grid.ny()) - 1);
            let scales = match weights {
                WeightType::F32 => 0,
                WeightType::I8 => (rank * (rows.div_ceil(LOW_RANK_BLOCK) + 1) + rank) * 4,
            };
            (
                spec.numbers(grid.offsets()),
                ((rank * rows + count * rank) * weights.bytes() + scales) * spec.symmetry.copies(),
            )
        }
    };
    let _ = writeln!(out, "parameters   {parameters}");
    let _ = writeln!(
        out,
        "flash        {} bytes (the file; used in place)",
        bytes.len()
    );
    let _ = writeln!(out, "read/decision {streamed} bytes of weights");
    let scratch = FilePolicy::<f32>::scratch_len(file) * 4;
    for (name, size) in [("f32", 4usize), ("f64", 8)] {
        let belief = grid.cells() * size;
        // A feature network's entropies read the log plane too.
        let planes = if matches!(header.policy, PolicySpec::FeatureNetwork(_)) {
            2
        } else {
            1
        };
        let table = Likelihood::<f32>::table_len(case) * size * planes;
        let _ = writeln!(
            out,
            "RAM ({name})    {} bytes: belief {belief}, likelihood tables {table}, policy scratch {scratch} (f32)",
            belief + table + scratch
        );
    }
    out
}

/// A low-rank alpha-vector set's numbers, as [`write_low_rank_alpha_vectors`] takes them.
#[derive(Clone, Debug, PartialEq)]
pub struct LowRankParts {
    /// One action index (0..4) per vector.
    pub actions: Vec<u8>,
    /// `rank` basis rows over the agent-centred offsets.
    pub basis: Vec<f32>,
    /// Row-major `(count, rank)`.
    pub coefficients: Vec<f32>,
    /// Whether the file decides by one-step lookahead.
    pub lookahead: bool,
    /// How the file stores them.
    pub weights: WeightType,
    /// The group the set is closed under ([`with_alpha_symmetry`] writes it back).
    pub symmetry: Symmetry,
}

/// The low-rank set in a validated file, dequantised to `f32` if it is stored in `i8`.
pub fn read_low_rank_alpha_vectors(file: &PolicyFile<'_>) -> Result<LowRankParts> {
    let set = file.alpha_vectors()?;
    let (count, rank, len) = (set.count(), set.rank(), set.len());
    if rank == 0 {
        bail!("a dense alpha-vector set, not a low-rank one");
    }
    Ok(LowRankParts {
        actions: (0..count).map(|k| set.action(k)).collect(),
        basis: (0..rank)
            .flat_map(|j| (0..len).map(move |i| set.basis_entry(j, i)))
            .collect(),
        coefficients: (0..count)
            .flat_map(|k| (0..rank).map(move |j| set.coefficient(k, j)))
            .collect(),
        lookahead: set.lookahead(),
        weights: set.weights(),
        symmetry: set.symmetry(),
    })
}

/// The network in a validated file, dequantised to `f32`, and the kernels' storage type.
pub fn read_network(file: &PolicyFile<'_>) -> Result<(Network, WeightType)> {
    Ok(network_of(&file.network()?))
}

/// The feature network in a validated file, dequantised to `f32`, its features and the
/// kernels' storage type.
pub fn read_feature_network(file: &PolicyFile<'_>) -> Result<(FeatureSet, Network, WeightType)> {
    let (features, view) = file.feature_network()?;
    let (net, weights) = network_of(&view);
    Ok((features, net, weights))
}

fn network_of(view: &NetworkView<'_>) -> (Network, WeightType) {
    let layers = view
        .layers()
        .iter()
        .map(|layer| Dense {
            inputs: layer.inputs(),
            outputs: layer.outputs(),
            kernel: (0..layer.inputs() * layer.outputs())
                .map(|i| layer.weight(i / layer.outputs(), i % layer.outputs()))
                .collect(),
            bias: (0..layer.outputs()).map(|o| layer.bias(o)).collect(),
        })
        .collect();
    let weights = view.layers()[0].weights();
    (
        Network {
            layers,
            symmetry: view.symmetry(),
        },
        weights,
    )
}

fn alpha_decision(lookahead: bool, symmetry: Symmetry) -> String {
    let rule = if lookahead {
        "one-step lookahead"
    } else {
        "action of the best vector"
    };
    match symmetry {
        Symmetry::None => rule.to_owned(),
        // Validated at parse: an alpha-vector set's only group is the flip.
        _ => format!("{rule}; closed under the y-flip (each vector and its mirror)"),
    }
}

/// The actions and vectors of a validated alpha-vector file's policy (a low-rank set's vectors
/// recombined, as the runtime sums them); a set closed under the `y`-flip gives its vectors,
/// then their mirrors with their moves flipped, the set its policy maximises over.
pub fn read_alpha_vectors(file: &PolicyFile<'_>) -> Result<(Vec<u8>, Vec<f32>)> {
    let set = file.alpha_vectors()?;
    let mut actions: Vec<u8> = (0..set.count()).map(|k| set.action(k)).collect();
    let mut vectors: Vec<f32> = (0..set.count())
        .flat_map(|k| (0..set.len()).map(move |i| set.entry(k, i)))
        .collect();
    if set.symmetry() == Symmetry::YFlip {
        let mirrors = mirrored_y(file.case(), &actions, &vectors);
        actions.extend(mirrors.0);
        vectors.extend(mirrors.1);
    }
    Ok((actions, vectors))
}

/// Each vector of a set over `case`'s agent-centred offsets flipped `y → -y`, with its move.
pub fn mirrored_y(case: &Case, actions: &[u8], vectors: &[f32]) -> (Vec<u8>, Vec<f32>) {
    let height = 2 * usize::from(case.grid().ny()) - 1;
    let flipped = actions
        .iter()
        .map(|&a| Action::from_index(a).map_or(a, |a| a.flipped_y() as u8))
        .collect();
    // Offset `(ux, uy)` is entry `(nx-1+ux)·height + (ny-1+uy)`: the flip reverses each row.
    let mirrored = vectors
        .chunks(height)
        .flat_map(|row| row.iter().rev().copied())
        .collect();
    (flipped, mirrored)
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_runtime::case::Preset;

    fn tiny_network(inputs: usize) -> Network {
        let dense = |inputs: usize, outputs: usize, seed: f32| Dense {
            inputs,
            outputs,
            kernel: (0..inputs * outputs)
                .map(|i| ((i as f32 * 0.37 + seed).sin()) * 0.1)
                .collect(),
            bias: (0..outputs).map(|o| o as f32 * 0.01).collect(),
        };
        Network {
            layers: vec![dense(inputs, 8, 0.0), dense(8, 4, 1.0), dense(4, 1, 2.0)],
            symmetry: Symmetry::D4,
        }
    }

    #[test]
    fn f32_network_round_trips_bit_exactly() {
        let case = Preset::IsotropicSmall.case();
        let net = tiny_network(case.grid().offsets());
        let bytes = write_network(&case, &net, WeightType::F32).unwrap();
        let file = PolicyFile::load(&bytes, &case).unwrap();
        let (back, weights) = read_network(&file).unwrap();
        assert_eq!(weights, WeightType::F32);
        assert_eq!(back, net);
        assert_eq!(write_network(&case, &back, weights).unwrap(), bytes);
    }

    #[test]
    fn i8_network_is_close_and_stable() {
        let case = Preset::IsotropicSmall.case();
        let net = tiny_network(case.grid().offsets());
        let bytes = write_network(&case, &net, WeightType::I8).unwrap();
        let file = PolicyFile::load(&bytes, &case).unwrap();
        let (back, weights) = read_network(&file).unwrap();
        assert_eq!(weights, WeightType::I8);
        for (a, b) in net.layers.iter().zip(&back.layers) {
            let max = a.kernel.iter().fold(0.0f32, |m, w| m.max(w.abs()));
            for (x, y) in a.kernel.iter().zip(&b.kernel) {
                // Half a quantisation step of the largest channel.
                assert!((x - y).abs() <= max / 254.0 + 1e-7, "{x} vs {y}");
            }
            assert_eq!(a.bias, b.bias);
        }
        // Re-quantising dequantised weights gives the same file.
        assert_eq!(write_network(&case, &back, WeightType::I8).unwrap(), bytes);
    }

    #[test]
    fn alpha_vectors_round_trip() {
        let case = Preset::IsotropicSmall.case();
        let len = case.grid().offsets();
        let actions = vec![0u8, 3, 1];
        let vectors: Vec<f32> = (0..3 * len).map(|i| -(i as f32) * 1e-3).collect();
        let bytes = write_alpha_vectors(&case, &actions, &vectors, true).unwrap();
        let file = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(read_alpha_vectors(&file).unwrap(), (actions, vectors));
        assert!(file.alpha_vectors().unwrap().lookahead());
    }

    #[test]
    fn non_finite_weights_are_refused_before_quantisation() {
        let case = Preset::IsotropicSmall.case();
        let mut net = tiny_network(case.grid().offsets());
        net.layers[1].kernel[3] = f32::NAN;
        for weights in [WeightType::F32, WeightType::I8] {
            let err = write_network(&case, &net, weights).unwrap_err().to_string();
            assert!(err.contains("layer 1: parameter 3 is not finite"), "{err}");
        }
    }

    #[test]
    fn wrong_case_is_refused() {
        let case = Preset::IsotropicSmall.case();
        let net = tiny_network(case.grid().offsets());
        let bytes = write_network(&case, &net, WeightType::F32).unwrap();
        let other = Preset::IsotropicLarge.case();
        assert_eq!(
            PolicyFile::load(&bytes, &other).unwrap_err(),
            plume_runtime::file::FileError::CaseMismatch
        );
    }
}
