//! The header: the case a policy was made for and the policy's shape, `postcard`-encoded
//! after the prefix.

use super::*;

/// The case a policy was made for, as stored in the header.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CaseSpec {
    /// Grid cells along x.
    pub nx: u16,
    /// Grid cells along y.
    pub ny: u16,
    /// The agent's start cell.
    pub start: Cell,
    /// The hit model and its parameters.
    pub hit_model: HitModel,
    /// Number of hit values, `hmax + 1`.
    pub hit_values: u8,
    /// The step budget the policy was evaluated with (informative: not compared).
    pub t_max: u32,
}

impl CaseSpec {
    /// The description of `case`.
    pub fn of(case: &Case) -> CaseSpec {
        CaseSpec {
            nx: case.grid().nx(),
            ny: case.grid().ny(),
            start: case.start(),
            hit_model: *case.hit_model(),
            hit_values: case.hit_values() as u8,
            t_max: case.t_max(),
        }
    }

    /// The validated case.
    pub fn to_case(&self) -> Result<Case, ModelError> {
        let grid = Grid::new(self.nx, self.ny).ok_or(ModelError::BadParameter("grid size"))?;
        Case::new(
            grid,
            self.start,
            self.hit_model,
            self.hit_values,
            self.t_max,
        )
    }

    /// True if a policy made for this case is valid on `case`: same grid, start, hit model
    /// (bit for bit) and hit values. `t_max` may differ.
    pub fn matches(&self, case: &Case) -> bool {
        let other = CaseSpec::of(case);
        self.nx == other.nx
            && self.ny == other.ny
            && self.start == other.start
            && self.hit_values == other.hit_values
            && same_model(&self.hit_model, &other.hit_model)
    }
}

fn same_model(a: &HitModel, b: &HitModel) -> bool {
    let bits = |m: &HitModel| match *m {
        HitModel::Isotropic {
            lambda_over_dx,
            r_dt,
        } => (0u8, [lambda_over_dx.to_bits(), r_dt.to_bits(), 0]),
        HitModel::Windy {
            r_bar,
            v_bar,
            tau_bar,
        } => (1u8, [r_bar.to_bits(), v_bar.to_bits(), tau_bar.to_bits()]),
    };
    bits(a) == bits(b)
}

/// How weights are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum WeightType {
    /// IEEE `f32`.
    F32,
    /// `i8`, with one `f32` scale per output channel.
    I8,
}

impl WeightType {
    /// Bytes per kernel weight.
    pub const fn bytes(self) -> usize {
        match self {
            WeightType::F32 => 4,
            WeightType::I8 => 1,
        }
    }

    /// The stable name (`f32`, `i8`).
    pub const fn name(self) -> &'static str {
        match self {
            WeightType::F32 => "f32",
            WeightType::I8 => "i8",
        }
    }
}

/// A dense ReLU network estimating the expected number of remaining steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NetworkSpec {
    /// Layer widths, input first: `[(2nx-1)(2ny-1), hidden…, 1]`.
    pub widths: heapless::Vec<u32, { MAX_LAYERS + 1 }>,
    /// Kernel storage.
    pub weights: WeightType,
    /// The group the value is averaged over at decision time.
    pub symmetry: Symmetry,
}

impl NetworkSpec {
    /// Number of dense layers.
    pub fn layers(&self) -> usize {
        self.widths.len().saturating_sub(1)
    }

    /// The widest hidden layer (0 without hidden layers).
    pub fn max_hidden_width(&self) -> usize {
        let n = self.widths.len();
        if n < 3 {
            return 0;
        }
        self.widths[1..n - 1]
            .iter()
            .map(|&w| w as usize)
            .max()
            .unwrap_or(0)
    }

    /// Number of parameters (weights, scales excluded, and biases).
    pub fn parameters(&self) -> usize {
        self.widths
            .windows(2)
            .map(|w| (w[0] as usize) * (w[1] as usize) + w[1] as usize)
            .sum()
    }
}

/// A set of alpha vectors over the agent-centred offsets, each with its action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AlphaSpec {
    /// Number of vectors (at least 1).
    pub count: u32,
    /// Decide by one-step lookahead over the successor beliefs instead of the action of the
    /// best vector.
    pub lookahead: bool,
    /// The group the set is closed under: [`Symmetry::YFlip`] makes the policy's value
    /// `max_k max(α_k · b, α_k · σb)` with `σ` the flip `y → -y` (the mirror of a vector is
    /// taken with its move mirrored), so a solve's vectors count twice for the same numbers
    /// (format version 3; [`Symmetry::None`] in earlier files).
    pub symmetry: Symmetry,
}

/// An alpha-vector set stored in low rank: vector `k` is `α_k = Σ_j c_kj β_j`, a combination
/// of `rank` basis vectors over the agent-centred offsets. The policy is the same as the dense
/// set's (`max_k α_k · b`); a decision projects the belief on the basis once (`rank` dot
/// products over the grid) and then combines `rank` numbers per vector, so both the file and a
/// decision's work scale with `rank · offsets + count · rank` instead of `count · offsets`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LowRankAlphaSpec {
    /// Number of vectors (at least 1).
    pub count: u32,
    /// Number of basis vectors (1 to `count`).
    pub rank: u32,
    /// Decide by one-step lookahead, as [`AlphaSpec::lookahead`].
    pub lookahead: bool,
    /// The group the set is closed under, as [`AlphaSpec::symmetry`].
    pub symmetry: Symmetry,
}

/// Entries of a basis vector that share one scale in an `i8` low-rank set
/// ([`PolicySpec::LowRankAlphaVectorsI8`]). One scale per row is not enough: the
/// `windy-rare` set's decisions rest on value differences of about 0.1 in 45, and a basis row
/// spans entries from near 0 to its largest; 64 keeps the scales at 1/16 of the `i8` bytes.
pub const LOW_RANK_BLOCK: usize = 64;

impl LowRankAlphaSpec {
    /// Numbers stored: the basis and the coefficients.
    pub fn numbers(&self, offsets: usize) -> usize {
        let rank = self.rank as usize;
        rank * offsets + self.count as usize * rank
    }
}

/// A dense ReLU network over [`crate::features`] of each successor belief instead of the
/// whole agent-centred belief: `widths[0]` is the set's length, and there is no averaging (the
/// features are already invariant under the windy cases' `y`-flip).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FeatureNetworkSpec {
    /// The features the network reads.
    pub features: FeatureSet,
    /// The layers; `symmetry` is [`Symmetry::None`].
    pub network: NetworkSpec,
}

/// What the file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PolicySpec {
    /// A value network.
    ValueNetwork(NetworkSpec),
    /// An alpha-vector set.
    AlphaVectors(AlphaSpec),
    /// A value network over belief features (a later variant: files of the other two kinds
    /// encode as before).
    FeatureNetwork(FeatureNetworkSpec),
    /// An alpha-vector set stored in low rank (a later variant: earlier files encode as
    /// before).
    LowRankAlphaVectors(LowRankAlphaSpec),
    /// A low-rank alpha-vector set whose basis and coefficients are `i8`: basis entry
    /// `q · s` with one scale `s` per [`LOW_RANK_BLOCK`] entries of each basis vector,
    /// coefficient `q · s_j` with one scale per basis vector `j` (a later variant).
    LowRankAlphaVectorsI8(LowRankAlphaSpec),
}

impl PolicySpec {
    /// The stable name of the kind (`value-network`, `alpha-vectors`, `feature-network`,
    /// `low-rank-alpha-vectors`, `low-rank-alpha-vectors-i8`).
    pub fn kind_name(&self) -> &'static str {
        match self {
            PolicySpec::ValueNetwork(_) => "value-network",
            PolicySpec::AlphaVectors(_) => "alpha-vectors",
            PolicySpec::FeatureNetwork(_) => "feature-network",
            PolicySpec::LowRankAlphaVectors(_) => "low-rank-alpha-vectors",
            PolicySpec::LowRankAlphaVectorsI8(_) => "low-rank-alpha-vectors-i8",
        }
    }
}

/// The header: the case and the policy's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Header {
    /// The case the policy was made for.
    pub case: CaseSpec,
    /// The policy.
    pub policy: PolicySpec,
}

impl Header {
    /// The format version a file with this header is written in: the oldest that holds it
    /// (3 for an alpha-vector set closed under a symmetry, whose header says so; 2 for an
    /// `i8` low-rank set, whose coefficients have offsets; 1 for everything else).
    pub fn format_version(&self) -> u16 {
        if self.alpha_symmetry() != Symmetry::None {
            3
        } else if matches!(self.policy, PolicySpec::LowRankAlphaVectorsI8(_)) {
            2
        } else {
            1
        }
    }

    /// The group an alpha-vector set is closed under ([`Symmetry::None`] for a network).
    pub const fn alpha_symmetry(&self) -> Symmetry {
        match &self.policy {
            PolicySpec::AlphaVectors(spec) => spec.symmetry,
            PolicySpec::LowRankAlphaVectors(spec) | PolicySpec::LowRankAlphaVectorsI8(spec) => {
                spec.symmetry
            }
            PolicySpec::ValueNetwork(_) | PolicySpec::FeatureNetwork(_) => Symmetry::None,
        }
    }

    /// Decodes the header of a file of format `version`, returning the bytes after it.
    /// Versions 1 and 2 encode the alpha-vector specs without their symmetry.
    pub(super) fn decode(bytes: &[u8], version: u16) -> Result<(Header, &[u8]), FileError> {
        if version >= 3 {
            postcard::take_from_bytes(bytes).map_err(|_| FileError::BadHeader)
        } else {
            let (old, rest): (before_3::Header, &[u8]) =
                postcard::take_from_bytes(bytes).map_err(|_| FileError::BadHeader)?;
            Ok((old.into(), rest))
        }
    }

    /// Encodes the header as a file of format `version` stores it, into `out`; a header that
    /// version cannot hold (a symmetric set before version 3) is refused.
    pub(super) fn encode<'o>(
        &self,
        version: u16,
        out: &'o mut [u8],
    ) -> Result<&'o mut [u8], FileError> {
        let encoded = if version >= 3 {
            postcard::to_slice(self, out)
        } else {
            let old = before_3::Header::try_from(self)?;
            postcard::to_slice(&old, out)
        };
        encoded.map_err(|_| FileError::BadHeader)
    }
}

/// The header as format versions 1 and 2 encode it: the alpha-vector specs without their
/// symmetry (postcard is not self-describing, so a field is a new encoding).
mod before_3 {
    use super::{
        CaseSpec, Deserialize, FeatureNetworkSpec, FileError, NetworkSpec, Serialize, Symmetry,
    };

    #[derive(Serialize, Deserialize)]
    pub(super) struct AlphaSpec {
        count: u32,
        lookahead: bool,
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct LowRankAlphaSpec {
        count: u32,
        rank: u32,
        lookahead: bool,
    }

    #[derive(Serialize, Deserialize)]
    pub(super) enum PolicySpec {
        ValueNetwork(NetworkSpec),
        AlphaVectors(AlphaSpec),
        FeatureNetwork(FeatureNetworkSpec),
        LowRankAlphaVectors(LowRankAlphaSpec),
        LowRankAlphaVectorsI8(LowRankAlphaSpec),
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct Header {
        case: CaseSpec,
        policy: PolicySpec,
    }

    fn low_rank(spec: LowRankAlphaSpec) -> super::LowRankAlphaSpec {
        super::LowRankAlphaSpec {
            count: spec.count,
            rank: spec.rank,
            lookahead: spec.lookahead,
            symmetry: Symmetry::None,
        }
    }

    impl From<Header> for super::Header {
        fn from(old: Header) -> super::Header {
            use super::PolicySpec as New;
            let policy = match old.policy {
                PolicySpec::ValueNetwork(net) => New::ValueNetwork(net),
                PolicySpec::AlphaVectors(spec) => New::AlphaVectors(super::AlphaSpec {
                    count: spec.count,
                    lookahead: spec.lookahead,
                    symmetry: Symmetry::None,
                }),
                PolicySpec::FeatureNetwork(spec) => New::FeatureNetwork(spec),
                PolicySpec::LowRankAlphaVectors(spec) => New::LowRankAlphaVectors(low_rank(spec)),
                PolicySpec::LowRankAlphaVectorsI8(spec) => {
                    New::LowRankAlphaVectorsI8(low_rank(spec))
                }
            };
            super::Header {
                case: old.case,
                policy,
            }
        }
    }

    impl TryFrom<&super::Header> for Header {
        type Error = FileError;

        fn try_from(new: &super::Header) -> Result<Header, FileError> {
            use super::PolicySpec as New;
            // The layout's own check: these versions hold no group.
            super::super::layout::check_alpha_symmetry(new.alpha_symmetry(), 2)?;
            let low_rank = |spec: &super::LowRankAlphaSpec| LowRankAlphaSpec {
                count: spec.count,
                rank: spec.rank,
                lookahead: spec.lookahead,
            };
            let policy = match &new.policy {
                New::ValueNetwork(net) => PolicySpec::ValueNetwork(net.clone()),
                New::AlphaVectors(spec) => PolicySpec::AlphaVectors(AlphaSpec {
                    count: spec.count,
                    lookahead: spec.lookahead,
                }),
                New::FeatureNetwork(spec) => PolicySpec::FeatureNetwork(spec.clone()),
                New::LowRankAlphaVectors(spec) => PolicySpec::LowRankAlphaVectors(low_rank(spec)),
                New::LowRankAlphaVectorsI8(spec) => {
                    PolicySpec::LowRankAlphaVectorsI8(low_rank(spec))
                }
            };
            Ok(Header {
                case: new.case,
                policy,
            })
        }
    }
}
