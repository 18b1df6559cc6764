//! Where a file's payload sections go, computed from the header alone, and the writer that
//! lays a file out.

use super::*;

/// Where one dense layer's sections are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct LayerLayout {
    pub(super) inputs: usize,
    pub(super) outputs: usize,
    pub(super) kernel: usize,
    /// 0 for `f32` weights.
    pub(super) scales: usize,
    pub(super) bias: usize,
}

/// Where every payload section is, computed from the header alone.
// No heap to box the large variant into; one layout exists per loaded file.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Sections {
    Network {
        layers: [LayerLayout; MAX_LAYERS],
        count: usize,
        weights: WeightType,
    },
    /// Dense (`rank` 0: `vectors` holds `count` vectors) or low-rank (`vectors` holds the
    /// `rank` basis vectors, `coefficients` the `count · rank` coefficients). A low-rank set
    /// in `i8` also has the basis' block scales and the coefficients' column scales (`f32`),
    /// and from format version 2 the coefficients' column offsets (`f32`; 0 where absent).
    Alpha {
        count: usize,
        len: usize,
        rank: usize,
        weights: WeightType,
        actions: usize,
        vectors: usize,
        coefficients: usize,
        basis_scales: usize,
        coefficient_scales: usize,
        coefficient_offsets: usize,
    },
}

/// The byte layout of a file: where its sections go and its total length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileLayout {
    pub(super) version: u16,
    pub(super) sections: Sections,
    pub(super) payload_start: usize,
    pub(super) total_len: usize,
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
    let header_len = header.encode(layout.version, &mut out[PREFIX_LEN..])?.len();
    out[..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&layout.version.to_le_bytes());
    out[12..16].copy_from_slice(&(header_len as u32).to_le_bytes());
    out[16..20].copy_from_slice(&(total as u32).to_le_bytes());
    const ALPHA: usize = 7;
    let mut sections = [Section::Actions; ALPHA + 3 * MAX_LAYERS];
    sections[1] = Section::Vectors;
    sections[2] = Section::Basis;
    sections[3] = Section::Coefficients;
    sections[4] = Section::BasisScales;
    sections[5] = Section::CoefficientScales;
    sections[6] = Section::CoefficientOffsets;
    for l in 0..MAX_LAYERS {
        sections[ALPHA + 3 * l] = Section::Kernel(l);
        sections[ALPHA + 1 + 3 * l] = Section::Scales(l);
        sections[ALPHA + 2 + 3 * l] = Section::Bias(l);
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
    /// The alpha vectors (a dense set).
    Vectors,
    /// The basis vectors of a low-rank set.
    Basis,
    /// The coefficients of a low-rank set, row-major `(count, rank)`.
    Coefficients,
    /// An `i8` low-rank set's basis scales, row-major `(rank, blocks)`: one per
    /// [`LOW_RANK_BLOCK`] entries of each basis vector.
    BasisScales,
    /// An `i8` low-rank set's coefficient scales, one per basis vector (column).
    CoefficientScales,
    /// An `i8` low-rank set's coefficient offsets, one per basis vector (column; format
    /// version 2).
    CoefficientOffsets,
}

fn align_up(n: usize) -> Option<usize> {
    n.checked_add(ALIGN - 1).map(|m| m / ALIGN * ALIGN)
}

/// `base + count * size`, `None` on overflow.
fn extent(base: usize, count: usize, size: usize) -> Option<usize> {
    count.checked_mul(size).and_then(|n| base.checked_add(n))
}

impl FileLayout {
    /// The layout of a file of format `version` with `header`, whose postcard encoding is
    /// `header_len` bytes.
    pub fn new(header: &Header, header_len: usize, version: u16) -> Result<FileLayout, FileError> {
        if !(OLDEST_VERSION..=VERSION).contains(&version) {
            return Err(FileError::UnsupportedVersion(version));
        }
        const OVERFLOW: FileError = FileError::InconsistentShapes("sizes overflow");
        let case = header.case.to_case().map_err(FileError::BadCase)?;
        check_alpha_symmetry(header.alpha_symmetry(), version)?;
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
                if net.widths.first().map(|&w| w as usize) != Some(offsets) {
                    return Err(FileError::InconsistentShapes(
                        "input width is not (2nx-1)(2ny-1)",
                    ));
                }
                check_symmetry(net.symmetry, &case)?;
                network_sections(net, &mut place)?
            }
            PolicySpec::FeatureNetwork(spec) => {
                let net = &spec.network;
                if net.widths.first().map(|&w| w as usize) != Some(spec.features.len()) {
                    return Err(FileError::InconsistentShapes(
                        "input width is not the feature set's length",
                    ));
                }
                if net.symmetry != Symmetry::None {
                    return Err(FileError::InconsistentShapes(
                        "a feature network is not averaged",
                    ));
                }
                spec.features.check().map_err(FileError::BadFeatures)?;
                network_sections(net, &mut place)?
            }
            PolicySpec::AlphaVectors(alpha) => {
                alpha_sections(alpha.count as usize, None, offsets, &mut place)?
            }
            PolicySpec::LowRankAlphaVectors(alpha) => alpha_sections(
                alpha.count as usize,
                Some((alpha.rank as usize, WeightType::F32, false)),
                offsets,
                &mut place,
            )?,
            PolicySpec::LowRankAlphaVectorsI8(alpha) => alpha_sections(
                alpha.count as usize,
                Some((alpha.rank as usize, WeightType::I8, version >= 2)),
                offsets,
                &mut place,
            )?,
        };
        let total_len = at.checked_add(CRC_LEN).ok_or(OVERFLOW)?;
        if total_len > u32::MAX as usize {
            return Err(OVERFLOW);
        }
        Ok(FileLayout {
            version,
            sections,
            payload_start,
            total_len,
        })
    }

    /// The layout of the file a writer makes for `header`: its postcard encoding computed
    /// here, in [`Header::format_version`].
    pub fn for_header(header: &Header) -> Result<FileLayout, FileError> {
        let version = header.format_version();
        let mut encoded = [0u8; MAX_HEADER_LEN];
        let header_len = header.encode(version, &mut encoded)?.len();
        FileLayout::new(header, header_len, version)
    }

    /// The file's format version.
    pub const fn version(&self) -> u16 {
        self.version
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
                    len,
                    rank,
                    weights,
                    actions,
                    vectors,
                    coefficients,
                    basis_scales,
                    coefficient_scales,
                    coefficient_offsets,
                },
                Section::Actions
                | Section::Vectors
                | Section::Basis
                | Section::Coefficients
                | Section::BasisScales
                | Section::CoefficientScales
                | Section::CoefficientOffsets,
            ) => {
                let size = weights.bytes();
                let quantized = weights == WeightType::I8;
                match section {
                    Section::Actions => Some(actions..actions + count),
                    Section::Vectors if rank == 0 => Some(vectors..vectors + 4 * count * len),
                    Section::Basis if rank > 0 => Some(vectors..vectors + size * rank * len),
                    Section::Coefficients if rank > 0 => {
                        Some(coefficients..coefficients + size * count * rank)
                    }
                    Section::BasisScales if quantized => {
                        Some(basis_scales..basis_scales + 4 * rank * low_rank_blocks(len))
                    }
                    Section::CoefficientScales if quantized => {
                        Some(coefficient_scales..coefficient_scales + 4 * rank)
                    }
                    Section::CoefficientOffsets if coefficient_offsets > 0 => {
                        Some(coefficient_offsets..coefficient_offsets + 4 * rank)
                    }
                    _ => None,
                }
            }
            _ => None,
        }
    }
}

/// Blocks of [`LOW_RANK_BLOCK`] entries in a basis vector of `len` entries (the last one
/// possibly shorter).
pub(crate) const fn low_rank_blocks(len: usize) -> usize {
    len.div_ceil(LOW_RANK_BLOCK)
}

/// The sections of an alpha-vector set of `count` vectors over `len` offsets, dense (`rank`
/// `None`) or in low rank (with its numbers' type and whether an `i8` set's coefficients have
/// offsets), placed by `place(count, size)` after checking the shapes.
fn alpha_sections(
    count: usize,
    rank: Option<(usize, WeightType, bool)>,
    len: usize,
    place: &mut impl FnMut(usize, usize) -> Result<usize, FileError>,
) -> Result<Sections, FileError> {
    const OVERFLOW: FileError = FileError::InconsistentShapes("sizes overflow");
    if count == 0 {
        return Err(FileError::InconsistentShapes("no alpha vectors"));
    }
    // More basis vectors than vectors only costs: the dense set is smaller.
    if rank.is_some_and(|(rank, _, _)| rank == 0 || rank > count) {
        return Err(FileError::InconsistentShapes(
            "low-rank set's rank is not 1 to its vector count",
        ));
    }
    let weights = rank.map_or(WeightType::F32, |(_, weights, _)| weights);
    let size = weights.bytes();
    let actions = place(count, 1)?;
    // The vectors themselves, or the basis.
    let rows = rank.map_or(count, |(rank, _, _)| rank);
    let vectors = place(rows.checked_mul(len).ok_or(OVERFLOW)?, size)?;
    let (mut coefficients, mut basis_scales, mut coefficient_scales) = (0, 0, 0);
    let mut coefficient_offsets = 0;
    if let Some((rank, _, offset)) = rank {
        coefficients = place(count.checked_mul(rank).ok_or(OVERFLOW)?, size)?;
        if weights == WeightType::I8 {
            let blocks = rank.checked_mul(low_rank_blocks(len)).ok_or(OVERFLOW)?;
            basis_scales = place(blocks, 4)?;
            coefficient_scales = place(rank, 4)?;
            if offset {
                coefficient_offsets = place(rank, 4)?;
            }
        }
    }
    Ok(Sections::Alpha {
        count,
        len,
        rank: rank.map_or(0, |(rank, _, _)| rank),
        weights,
        actions,
        vectors,
        coefficients,
        basis_scales,
        coefficient_scales,
        coefficient_offsets,
    })
}

/// The sections of a network's layers, placed by `place(count, size)`, after checking its
/// widths (the input width is the caller's to check).
fn network_sections(
    net: &NetworkSpec,
    place: &mut impl FnMut(usize, usize) -> Result<usize, FileError>,
) -> Result<Sections, FileError> {
    const OVERFLOW: FileError = FileError::InconsistentShapes("sizes overflow");
    let count = net.layers();
    if count == 0 || count > MAX_LAYERS {
        return Err(FileError::InconsistentShapes("1 to 8 dense layers"));
    }
    if net.widths[1..].iter().any(|&w| w == 0 || w > MAX_WIDTH) {
        return Err(FileError::InconsistentShapes("layer width 0 or too wide"));
    }
    if net.widths[count] != 1 {
        return Err(FileError::InconsistentShapes("output width is not 1"));
    }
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
    Ok(Sections::Network {
        layers,
        count,
        weights: net.weights,
    })
}

/// An alpha-vector set's group: the `y`-flip (a symmetry of every case), from version 3. The
/// square's other elements move a belief's rows, which the runtime's window layout does not.
pub(super) fn check_alpha_symmetry(symmetry: Symmetry, version: u16) -> Result<(), FileError> {
    match symmetry {
        Symmetry::None => Ok(()),
        Symmetry::YFlip if version >= 3 => Ok(()),
        Symmetry::YFlip => Err(FileError::InconsistentShapes(
            "a symmetric alpha-vector set needs format version 3",
        )),
        Symmetry::D4 => Err(FileError::InconsistentShapes(
            "an alpha-vector set is closed under the y-flip or nothing",
        )),
    }
}

pub(super) fn check_symmetry(symmetry: Symmetry, case: &Case) -> Result<(), FileError> {
    if symmetry == Symmetry::D4
        && (!case.hit_model().is_isotropic() || case.grid().nx() != case.grid().ny())
    {
        return Err(FileError::InconsistentShapes(
            "D4 averaging needs an isotropic model on a square grid",
        ));
    }
    Ok(())
}
