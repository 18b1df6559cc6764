//! The policy file: one validated blob that carries any policy plume runs to the robot.
//!
//! A file is read in place, from a `&'static [u8]` (`include_bytes!` in firmware, or a flash
//! partition) or from bytes a host read from disk. [`PolicyFile::parse`] validates everything
//! once (framing, CRC, header, shapes, every weight) and returns a typed [`FileError`]; after
//! that the views it hands out are infallible and never copy the payload.
//!
//! # Layout
//! All integers and floats are little-endian.
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 8 | magic `PLUMEPOL` |
//! | 8 | 2 | format version, [`VERSION`] |
//! | 10 | 2 | flags, 0 (reserved) |
//! | 12 | 4 | header length `n` |
//! | 16 | 4 | total length `L`, CRC included |
//! | 20 | `n` | [`Header`], `postcard`-encoded |
//! | … | | payload sections, each starting at a multiple of [`ALIGN`] from the start, zero-padded |
//! | `L - 4` | 4 | [`crc32`] of bytes `0..L-4` |
//!
//! Payload of a value network, layer after layer: the kernel, row-major `(inputs, outputs)`
//! (Keras' layout), as `f32` or `i8`; for `i8`, one `f32` scale per output (weight =
//! `q · scale[o]`); the bias, `outputs` `f32`. Payload of an alpha-vector set: one action byte
//! per vector, then the vectors, `f32`, each over the agent-centred offsets (below).
//!
//! Network inputs and alpha vectors use the *agent-centred* layout of MODEL.md: for a source
//! `s` and the agent `a`, entry `(nx-1 + sx-ax)·(2ny-1) + (ny-1 + sy-ay)`, `(2nx-1)(2ny-1)`
//! entries in all; the centre is the "found" state.
//!
//! Bytes past `L` are ignored, so a file can sit in a larger, erased flash partition.

mod crc;

pub use crc::crc32;

use crate::case::Case;
use crate::grid::{Cell, Grid, Symmetry};
use crate::model::{HitModel, ModelError};
use core::fmt;
use serde::{Deserialize, Serialize};

/// The first 8 bytes of every policy file.
pub const MAGIC: [u8; 8] = *b"PLUMEPOL";
/// The format version this runtime reads and writes.
pub const VERSION: u16 = 1;
/// Bytes before the header: magic, version, flags, header length, total length.
pub const PREFIX_LEN: usize = 20;
/// Alignment of every payload section, from the start of the file (a cache line). The runtime
/// reads with `from_le_bytes` and needs no alignment; to have the sections aligned in memory
/// too, place the file at an aligned address (e.g. `include_bytes!` inside a
/// `#[repr(C, align(64))]` struct).
pub const ALIGN: usize = 64;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// The most dense layers a value network may have.
pub const MAX_LAYERS: usize = 8;
/// The longest header this runtime reads (the postcard encoding of any valid [`Header`] is
/// well below: at most 9 widths and a case, about 100 bytes).
pub const MAX_HEADER_LEN: usize = 256;
/// The widest hidden layer a value network may have (the paper's widest is 1024). The input
/// width is fixed by the grid, `(2nx-1)(2ny-1)`.
pub const MAX_WIDTH: u32 = 1 << 16;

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
}

/// What the file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PolicySpec {
    /// A value network.
    ValueNetwork(NetworkSpec),
    /// An alpha-vector set.
    AlphaVectors(AlphaSpec),
}

impl PolicySpec {
    /// The stable name of the kind (`value-network`, `alpha-vectors`).
    pub fn kind_name(&self) -> &'static str {
        match self {
            PolicySpec::ValueNetwork(_) => "value-network",
            PolicySpec::AlphaVectors(_) => "alpha-vectors",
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

/// Why a policy file was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FileError {
    /// Fewer bytes than the file says it has.
    Truncated {
        /// Bytes the file needs.
        needed: usize,
        /// Bytes given.
        given: usize,
    },
    /// Not a plume policy file.
    BadMagic,
    /// A format version this runtime does not read.
    UnsupportedVersion(u16),
    /// Reserved flags set.
    UnsupportedFlags(u16),
    /// The CRC does not match: the file is corrupt.
    CrcMismatch {
        /// CRC stored in the file.
        stored: u32,
        /// CRC of the bytes.
        computed: u32,
    },
    /// The header does not decode.
    BadHeader,
    /// The header's case is invalid.
    BadCase(ModelError),
    /// Shapes that contradict each other or the file's length.
    InconsistentShapes(&'static str),
    /// A weight, bias, scale or vector entry that is not finite (or a negative scale).
    NonFinite {
        /// The section (`kernel`, `scale`, `bias`, `vectors`).
        section: &'static str,
        /// The layer (0 for alpha vectors).
        layer: usize,
        /// Element index within the section.
        index: usize,
    },
    /// An alpha vector whose action is not 0..4.
    BadAction {
        /// The vector.
        vector: usize,
        /// The byte found.
        action: u8,
    },
    /// The file was made for another case than the one configured.
    CaseMismatch,
    /// The file holds another kind of policy than the one asked for.
    WrongKind,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FileError::Truncated { needed, given } => {
                write!(f, "policy file truncated: {given} bytes, {needed} needed")
            }
            FileError::BadMagic => f.write_str("not a plume policy file (bad magic)"),
            FileError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "policy file format version {v}, this runtime reads {VERSION}"
                )
            }
            FileError::UnsupportedFlags(v) => write!(f, "policy file flags {v:#x} not supported"),
            FileError::CrcMismatch { stored, computed } => write!(
                f,
                "policy file corrupt: CRC {computed:#010x}, file says {stored:#010x}"
            ),
            FileError::BadHeader => f.write_str("policy file header does not decode"),
            FileError::BadCase(e) => write!(f, "policy file case invalid: {e}"),
            FileError::InconsistentShapes(what) => {
                write!(f, "policy file shapes inconsistent: {what}")
            }
            FileError::NonFinite {
                section,
                layer,
                index,
            } => write!(
                f,
                "policy file holds a non-finite or negative value: {section} of layer {layer}, element {index}"
            ),
            FileError::BadAction { vector, action } => {
                write!(f, "alpha vector {vector} has action {action}, not 0..4")
            }
            FileError::CaseMismatch => {
                f.write_str("policy file was made for another case than the configured one")
            }
            FileError::WrongKind => f.write_str("policy file holds another kind of policy"),
        }
    }
}

impl core::error::Error for FileError {}

/// Where one dense layer's sections are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct LayerLayout {
    inputs: usize,
    outputs: usize,
    kernel: usize,
    /// 0 for `f32` weights.
    scales: usize,
    bias: usize,
}

/// Where every payload section is, computed from the header alone.
// No heap to box the large variant into; one layout exists per loaded file.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sections {
    Network {
        layers: [LayerLayout; MAX_LAYERS],
        count: usize,
        weights: WeightType,
    },
    Alpha {
        count: usize,
        len: usize,
        actions: usize,
        vectors: usize,
    },
}

/// The byte layout of a file: where its sections go and its total length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileLayout {
    sections: Sections,
    payload_start: usize,
    total_len: usize,
}

/// Writes a policy file for `header` into `out`, which must hold at least
/// [`FileLayout::for_header`]`(header)?.total_len()` bytes, and returns its length. `fill` is
/// given each payload section (see [`FileLayout::section`]) to write, little-endian; the
/// prefix, the padding and the CRC are written here. The values are not checked: a writer
/// should [`PolicyFile::parse`] what it wrote (a NaN weight, say, is refused there).
pub fn write_file(
    header: &Header,
    out: &mut [u8],
    mut fill: impl FnMut(Section, &mut [u8]),
) -> Result<usize, FileError> {
    let layout = FileLayout::for_header(header)?;
    let total = layout.total_len();
    if out.len() < total {
        return Err(FileError::Truncated {
            needed: total,
            given: out.len(),
        });
    }
    let out = &mut out[..total];
    out.fill(0);
    let header_len = postcard::to_slice(header, &mut out[PREFIX_LEN..])
        .map_err(|_| FileError::BadHeader)?
        .len();
    out[..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&VERSION.to_le_bytes());
    out[12..16].copy_from_slice(&(header_len as u32).to_le_bytes());
    out[16..20].copy_from_slice(&(total as u32).to_le_bytes());
    let mut sections = [Section::Actions; 2 + 3 * MAX_LAYERS];
    sections[1] = Section::Vectors;
    for l in 0..MAX_LAYERS {
        sections[2 + 3 * l] = Section::Kernel(l);
        sections[3 + 3 * l] = Section::Scales(l);
        sections[4 + 3 * l] = Section::Bias(l);
    }
    for section in sections {
        if let Some(range) = layout.section(section) {
            fill(section, &mut out[range]);
        }
    }
    let end = total - CRC_LEN;
    let crc = crc32(&out[..end]);
    out[end..].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// A section of the payload, for writers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Section {
    /// Layer `l`'s kernel (`inputs · outputs` weights).
    Kernel(usize),
    /// Layer `l`'s per-output scales (`i8` weights only).
    Scales(usize),
    /// Layer `l`'s bias.
    Bias(usize),
    /// The alpha vectors' action bytes.
    Actions,
    /// The alpha vectors.
    Vectors,
}

fn align_up(n: usize) -> Option<usize> {
    n.checked_add(ALIGN - 1).map(|m| m / ALIGN * ALIGN)
}

/// `base + count * size`, `None` on overflow.
fn extent(base: usize, count: usize, size: usize) -> Option<usize> {
    count.checked_mul(size).and_then(|n| base.checked_add(n))
}

impl FileLayout {
    /// The layout of a file with `header`, whose postcard encoding is `header_len` bytes.
    pub fn new(header: &Header, header_len: usize) -> Result<FileLayout, FileError> {
        const OVERFLOW: FileError = FileError::InconsistentShapes("sizes overflow");
        let case = header.case.to_case().map_err(FileError::BadCase)?;
        let offsets = case.grid().offsets();
        let payload_start = PREFIX_LEN
            .checked_add(header_len)
            .and_then(align_up)
            .ok_or(OVERFLOW)?;
        let mut at = payload_start;
        let mut place = |count: usize, size: usize| -> Result<usize, FileError> {
            let start = align_up(at).ok_or(OVERFLOW)?;
            at = extent(start, count, size).ok_or(OVERFLOW)?;
            Ok(start)
        };
        let sections = match &header.policy {
            PolicySpec::ValueNetwork(net) => {
                let count = net.layers();
                if count == 0 || count > MAX_LAYERS {
                    return Err(FileError::InconsistentShapes("1 to 8 dense layers"));
                }
                if net.widths[1..].iter().any(|&w| w == 0 || w > MAX_WIDTH) {
                    return Err(FileError::InconsistentShapes("layer width 0 or too wide"));
                }
                if net.widths[0] as usize != offsets {
                    return Err(FileError::InconsistentShapes(
                        "input width is not (2nx-1)(2ny-1)",
                    ));
                }
                if net.widths[count] != 1 {
                    return Err(FileError::InconsistentShapes("output width is not 1"));
                }
                check_symmetry(net.symmetry, &case)?;
                let mut layers = [LayerLayout::default(); MAX_LAYERS];
                for (l, layer) in layers.iter_mut().enumerate().take(count) {
                    let (inputs, outputs) = (net.widths[l] as usize, net.widths[l + 1] as usize);
                    let weights = inputs.checked_mul(outputs).ok_or(OVERFLOW)?;
                    let kernel = place(weights, net.weights.bytes())?;
                    let scales = match net.weights {
                        WeightType::F32 => 0,
                        WeightType::I8 => place(outputs, 4)?,
                    };
                    let bias = place(outputs, 4)?;
                    *layer = LayerLayout {
                        inputs,
                        outputs,
                        kernel,
                        scales,
                        bias,
                    };
                }
                Sections::Network {
                    layers,
                    count,
                    weights: net.weights,
                }
            }
            PolicySpec::AlphaVectors(alpha) => {
                let count = alpha.count as usize;
                if count == 0 {
                    return Err(FileError::InconsistentShapes("no alpha vectors"));
                }
                let actions = place(count, 1)?;
                let len = offsets;
                let vectors = place(count.checked_mul(len).ok_or(OVERFLOW)?, 4)?;
                Sections::Alpha {
                    count,
                    len,
                    actions,
                    vectors,
                }
            }
        };
        let total_len = at.checked_add(CRC_LEN).ok_or(OVERFLOW)?;
        if total_len > u32::MAX as usize {
            return Err(OVERFLOW);
        }
        Ok(FileLayout {
            sections,
            payload_start,
            total_len,
        })
    }

    /// The layout of a file with `header` (its postcard encoding computed here).
    pub fn for_header(header: &Header) -> Result<FileLayout, FileError> {
        let mut encoded = [0u8; MAX_HEADER_LEN];
        let header_len = postcard::to_slice(header, &mut encoded)
            .map_err(|_| FileError::BadHeader)?
            .len();
        FileLayout::new(header, header_len)
    }

    /// The file's length in bytes, CRC included.
    pub const fn total_len(&self) -> usize {
        self.total_len
    }

    /// Where the payload starts.
    pub const fn payload_start(&self) -> usize {
        self.payload_start
    }

    /// The byte range of a section; `None` if this file has no such section.
    pub fn section(&self, section: Section) -> Option<core::ops::Range<usize>> {
        match (self.sections, section) {
            (
                Sections::Network {
                    layers,
                    count,
                    weights,
                },
                Section::Kernel(l) | Section::Scales(l) | Section::Bias(l),
            ) if l < count => {
                let layer = layers[l];
                Some(match section {
                    Section::Kernel(_) => {
                        layer.kernel..layer.kernel + layer.inputs * layer.outputs * weights.bytes()
                    }
                    Section::Scales(_) if weights == WeightType::I8 => {
                        layer.scales..layer.scales + 4 * layer.outputs
                    }
                    Section::Scales(_) => return None,
                    _ => layer.bias..layer.bias + 4 * layer.outputs,
                })
            }
            (
                Sections::Alpha {
                    count,
                    actions,
                    vectors,
                    len,
                },
                Section::Actions | Section::Vectors,
            ) => Some(if section == Section::Actions {
                actions..actions + count
            } else {
                vectors..vectors + 4 * count * len
            }),
            _ => None,
        }
    }
}

fn check_symmetry(symmetry: Symmetry, case: &Case) -> Result<(), FileError> {
    if symmetry == Symmetry::D4
        && (!case.hit_model().is_isotropic() || case.grid().nx() != case.grid().ny())
    {
        return Err(FileError::InconsistentShapes(
            "D4 averaging needs an isotropic model on a square grid",
        ));
    }
    Ok(())
}

/// Reads `f32` `i` of a little-endian section (callers index within the section).
#[inline(always)]
pub(crate) fn f32_at(bytes: &[u8], i: usize) -> f32 {
    let b = &bytes[4 * i..4 * i + 4];
    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

fn u16_at(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

/// A validated policy file, borrowing its bytes.
#[derive(Clone, Debug)]
pub struct PolicyFile<'a> {
    header: Header,
    case: Case,
    layout: FileLayout,
    bytes: &'a [u8],
}

impl<'a> PolicyFile<'a> {
    /// Validates `bytes` (see the module docs) without checking which case it is for.
    pub fn parse(bytes: &'a [u8]) -> Result<PolicyFile<'a>, FileError> {
        if bytes.len() < PREFIX_LEN {
            return Err(FileError::Truncated {
                needed: PREFIX_LEN,
                given: bytes.len(),
            });
        }
        if bytes[..8] != MAGIC {
            return Err(FileError::BadMagic);
        }
        let version = u16_at(bytes, 8);
        if version != VERSION {
            return Err(FileError::UnsupportedVersion(version));
        }
        let flags = u16_at(bytes, 10);
        if flags != 0 {
            return Err(FileError::UnsupportedFlags(flags));
        }
        let header_len = u32_at(bytes, 12) as usize;
        let total_len = u32_at(bytes, 16) as usize;
        let framing_min = PREFIX_LEN
            .checked_add(header_len)
            .and_then(|n| n.checked_add(CRC_LEN));
        if framing_min.is_none_or(|min| total_len < min) {
            return Err(FileError::InconsistentShapes(
                "total length shorter than the header",
            ));
        }
        if bytes.len() < total_len {
            return Err(FileError::Truncated {
                needed: total_len,
                given: bytes.len(),
            });
        }
        let bytes = &bytes[..total_len];
        let stored = u32_at(bytes, total_len - CRC_LEN);
        let computed = crc32(&bytes[..total_len - CRC_LEN]);
        if stored != computed {
            return Err(FileError::CrcMismatch { stored, computed });
        }
        let (header, rest): (Header, &[u8]) =
            postcard::take_from_bytes(&bytes[PREFIX_LEN..PREFIX_LEN + header_len])
                .map_err(|_| FileError::BadHeader)?;
        if !rest.is_empty() {
            return Err(FileError::BadHeader);
        }
        // One file, one byte string: the header must be postcard's own encoding of itself
        // (no overlong varints), so that a file read and written back is the same bytes.
        let mut canonical = [0u8; MAX_HEADER_LEN];
        match postcard::to_slice(&header, &mut canonical) {
            Ok(encoded) if *encoded == bytes[PREFIX_LEN..PREFIX_LEN + header_len] => {}
            _ => return Err(FileError::BadHeader),
        }
        let layout = FileLayout::new(&header, header_len)?;
        if layout.total_len != total_len {
            return Err(FileError::InconsistentShapes(
                "payload length differs from what the header implies",
            ));
        }
        let case = header.case.to_case().map_err(FileError::BadCase)?;
        let file = PolicyFile {
            header,
            case,
            layout,
            bytes,
        };
        file.check_values()?;
        Ok(file)
    }

    /// [`PolicyFile::parse`], then checks that the file was made for `case`.
    pub fn load(bytes: &'a [u8], case: &Case) -> Result<PolicyFile<'a>, FileError> {
        let file = PolicyFile::parse(bytes)?;
        if !file.header.case.matches(case) {
            return Err(FileError::CaseMismatch);
        }
        Ok(file)
    }

    /// Every byte outside the header and the sections (alignment padding) must be zero.
    fn check_padding(&self) -> Result<(), FileError> {
        let header_end = PREFIX_LEN + (u32_at(self.bytes, 12) as usize);
        let mut at = header_end;
        let mut sections = [Section::Actions; 2 + 3 * MAX_LAYERS];
        let count = match self.layout.sections {
            Sections::Network { count, .. } => {
                for l in 0..count {
                    sections[3 * l] = Section::Kernel(l);
                    sections[3 * l + 1] = Section::Scales(l);
                    sections[3 * l + 2] = Section::Bias(l);
                }
                3 * count
            }
            Sections::Alpha { .. } => {
                sections[1] = Section::Vectors;
                2
            }
        };
        let end = self.bytes.len() - CRC_LEN;
        for section in &sections[..count] {
            if let Some(range) = self.layout.section(*section) {
                if self.bytes[at..range.start].iter().any(|&b| b != 0) {
                    return Err(FileError::InconsistentShapes("non-zero padding"));
                }
                at = range.end;
            }
        }
        if self.bytes[at..end].iter().any(|&b| b != 0) {
            return Err(FileError::InconsistentShapes("non-zero padding"));
        }
        Ok(())
    }

    fn check_values(&self) -> Result<(), FileError> {
        self.check_padding()?;
        let finite = |section: &'static str, layer: usize, data: &[u8], positive: bool| {
            for (index, chunk) in data.chunks_exact(4).enumerate() {
                let v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
                if !v.is_finite() || (positive && v < 0.0) {
                    return Err(FileError::NonFinite {
                        section,
                        layer,
                        index,
                    });
                }
            }
            Ok(())
        };
        match self.layout.sections {
            Sections::Network { count, weights, .. } => {
                for l in 0..count {
                    if weights == WeightType::F32 {
                        finite("kernel", l, self.section(Section::Kernel(l)), false)?;
                    } else {
                        finite("scale", l, self.section(Section::Scales(l)), true)?;
                    }
                    finite("bias", l, self.section(Section::Bias(l)), false)?;
                }
            }
            Sections::Alpha { .. } => {
                for (vector, &action) in self.section(Section::Actions).iter().enumerate() {
                    if action >= 4 {
                        return Err(FileError::BadAction { vector, action });
                    }
                }
                finite("vectors", 0, self.section(Section::Vectors), false)?;
            }
        }
        Ok(())
    }

    /// The bytes of a section (empty if the file has none).
    fn section(&self, section: Section) -> &'a [u8] {
        match self.layout.section(section) {
            Some(range) => &self.bytes[range],
            None => &[],
        }
    }

    /// The header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The validated case the policy was made for.
    pub const fn case(&self) -> &Case {
        &self.case
    }

    /// The file's bytes (its length, CRC included, is what the policy takes in flash).
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The value network, if the file holds one.
    pub fn network(&self) -> Result<NetworkView<'a>, FileError> {
        let (PolicySpec::ValueNetwork(spec), Sections::Network { count, weights, .. }) =
            (&self.header.policy, self.layout.sections)
        else {
            return Err(FileError::WrongKind);
        };
        let mut layers = [DenseView::EMPTY; MAX_LAYERS];
        for (l, layer) in layers.iter_mut().enumerate().take(count) {
            *layer = DenseView {
                inputs: spec.widths[l] as usize,
                outputs: spec.widths[l + 1] as usize,
                weights,
                kernel: self.section(Section::Kernel(l)),
                scales: self.section(Section::Scales(l)),
                bias: self.section(Section::Bias(l)),
            };
        }
        Ok(NetworkView {
            layers,
            count,
            symmetry: spec.symmetry,
        })
    }

    /// The alpha vectors, if the file holds them.
    pub fn alpha_vectors(&self) -> Result<AlphaView<'a>, FileError> {
        match (&self.header.policy, self.layout.sections) {
            (PolicySpec::AlphaVectors(spec), Sections::Alpha { count, len, .. }) => Ok(AlphaView {
                count,
                len,
                lookahead: spec.lookahead,
                actions: self.section(Section::Actions),
                vectors: self.section(Section::Vectors),
            }),
            _ => Err(FileError::WrongKind),
        }
    }
}

/// One dense layer of a validated file, in place.
#[derive(Clone, Copy, Debug)]
pub struct DenseView<'a> {
    inputs: usize,
    outputs: usize,
    weights: WeightType,
    kernel: &'a [u8],
    scales: &'a [u8],
    bias: &'a [u8],
}

impl<'a> DenseView<'a> {
    const EMPTY: DenseView<'static> = DenseView {
        inputs: 0,
        outputs: 0,
        weights: WeightType::F32,
        kernel: &[],
        scales: &[],
        bias: &[],
    };

    /// Input width.
    pub const fn inputs(&self) -> usize {
        self.inputs
    }

    /// Output width.
    pub const fn outputs(&self) -> usize {
        self.outputs
    }

    /// Kernel storage.
    pub const fn weights(&self) -> WeightType {
        self.weights
    }

    /// Kernel weight `(i, o)`, dequantised.
    ///
    /// # Panics
    /// If `i >= inputs()` or `o >= outputs()`.
    pub fn weight(&self, i: usize, o: usize) -> f32 {
        let at = i * self.outputs + o;
        match self.weights {
            WeightType::F32 => f32_at(self.kernel, at),
            WeightType::I8 => f32::from(self.kernel[at] as i8) * f32_at(self.scales, o),
        }
    }

    /// Bias of output `o`.
    pub fn bias(&self, o: usize) -> f32 {
        f32_at(self.bias, o)
    }

    /// The scale of output `o` (1 for `f32` kernels).
    pub fn scale(&self, o: usize) -> f32 {
        match self.weights {
            WeightType::F32 => 1.0,
            WeightType::I8 => f32_at(self.scales, o),
        }
    }

    /// The kernel's bytes, row-major `(inputs, outputs)`, as stored.
    #[inline(always)]
    pub(crate) fn kernel_bytes(&self) -> &'a [u8] {
        self.kernel
    }

    /// Bytes of this layer's kernel, scales and bias.
    pub fn bytes(&self) -> usize {
        self.kernel.len() + self.scales.len() + self.bias.len()
    }
}

/// Decoding of kernel entries, one implementation per [`WeightType`], so that the decision
/// kernels are compiled once for each with the conversion inlined (and no branch per weight).
pub(crate) trait KernelCodec {
    /// Entries `at..at + N` (not scaled).
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N];
    /// Entries `at..at + out.len()` (not scaled).
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]);
}

/// `f32` little-endian kernels.
pub(crate) struct F32Codec;
/// `i8` kernels (scaled per output by the caller).
pub(crate) struct I8Codec;

impl KernelCodec for F32Codec {
    #[inline(always)]
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N] {
        let bytes = &kernel[4 * at..4 * (at + N)];
        core::array::from_fn(|j| {
            f32::from_le_bytes([
                bytes[4 * j],
                bytes[4 * j + 1],
                bytes[4 * j + 2],
                bytes[4 * j + 3],
            ])
        })
    }

    #[inline(always)]
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]) {
        let bytes = &kernel[4 * at..4 * (at + out.len())];
        for (o, b) in out.iter_mut().zip(bytes.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
}

impl KernelCodec for I8Codec {
    #[inline(always)]
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N] {
        let bytes = &kernel[at..at + N];
        core::array::from_fn(|j| f32::from(bytes[j] as i8))
    }

    #[inline(always)]
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]) {
        let bytes = &kernel[at..at + out.len()];
        for (o, &b) in out.iter_mut().zip(bytes) {
            *o = f32::from(b as i8);
        }
    }
}

/// The layers of a validated value network, in place.
#[derive(Clone, Copy, Debug)]
pub struct NetworkView<'a> {
    layers: [DenseView<'a>; MAX_LAYERS],
    count: usize,
    symmetry: Symmetry,
}

impl<'a> NetworkView<'a> {
    /// The dense layers, input first.
    pub fn layers(&self) -> &[DenseView<'a>] {
        &self.layers[..self.count]
    }

    /// The averaging group.
    pub const fn symmetry(&self) -> Symmetry {
        self.symmetry
    }

    /// The widest hidden layer.
    pub fn max_hidden_width(&self) -> usize {
        self.layers()
            .iter()
            .take(self.count - 1)
            .map(|l| l.outputs)
            .max()
            .unwrap_or(0)
    }

    /// Bytes of weights, scales and biases: what one decision streams.
    pub fn weight_bytes(&self) -> usize {
        self.layers().iter().map(DenseView::bytes).sum()
    }
}

/// A validated alpha-vector set, in place.
#[derive(Clone, Copy, Debug)]
pub struct AlphaView<'a> {
    count: usize,
    len: usize,
    lookahead: bool,
    actions: &'a [u8],
    vectors: &'a [u8],
}

impl<'a> AlphaView<'a> {
    /// Number of vectors.
    pub const fn count(&self) -> usize {
        self.count
    }

    /// Entries per vector, `(2nx-1)(2ny-1)`.
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Always false: a validated set has at least one vector.
    pub const fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// True if the file asks for one-step lookahead.
    pub const fn lookahead(&self) -> bool {
        self.lookahead
    }

    /// The action index (0..4) of vector `k`.
    ///
    /// # Panics
    /// If `k >= count()`.
    pub fn action(&self, k: usize) -> u8 {
        self.actions[k]
    }

    /// Entry `i` of vector `k`.
    ///
    /// # Panics
    /// If `k >= count()` or `i >= len()`.
    pub fn entry(&self, k: usize, i: usize) -> f32 {
        f32_at(self.vectors, k * self.len + i)
    }

    /// Vector `k`'s little-endian bytes.
    pub(crate) fn vector_bytes(&self, k: usize) -> &'a [u8] {
        &self.vectors[4 * k * self.len..4 * (k + 1) * self.len]
    }

    /// Bytes of actions and vectors.
    pub fn bytes(&self) -> usize {
        self.actions.len() + self.vectors.len()
    }
}
