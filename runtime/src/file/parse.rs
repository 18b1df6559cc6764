//! [`PolicyFile::parse`]: everything a file says checked once, so that its views never fail.

use super::*;

/// Reads `f32` `i` of a little-endian section (callers index within the section).
#[inline(always)]
pub(crate) fn f32_at(bytes: &[u8], i: usize) -> f32 {
    let b = &bytes[4 * i..4 * i + 4];
    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

pub(super) fn u16_at(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

pub(super) fn u32_at(bytes: &[u8], at: usize) -> u32 {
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
        if !(OLDEST_VERSION..=VERSION).contains(&version) {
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
        let (header, rest) = Header::decode(&bytes[PREFIX_LEN..PREFIX_LEN + header_len], version)?;
        if !rest.is_empty() {
            return Err(FileError::BadHeader);
        }
        // One file, one byte string: the header must be postcard's own encoding of itself
        // (no overlong varints), so that a file read and written back is the same bytes.
        let mut canonical = [0u8; MAX_HEADER_LEN];
        match header.encode(version, &mut canonical) {
            Ok(encoded) if *encoded == bytes[PREFIX_LEN..PREFIX_LEN + header_len] => {}
            _ => return Err(FileError::BadHeader),
        }
        let layout = FileLayout::new(&header, header_len, version)?;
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
    ///
    /// ```
    /// use plume_runtime::case::NamedCase;
    /// use plume_runtime::grid::Symmetry;
    /// use plume_runtime::file::{
    ///     AlphaSpec, CaseSpec, FileError, FileLayout, Header, PolicyFile, PolicySpec, Section,
    ///     write_file,
    /// };
    /// // One alpha vector on the 7x7 case, written as a trainer would write it.
    /// let case = NamedCase::Isotropic7x7.case();
    /// let header = Header {
    ///     case: CaseSpec::of(&case),
    ///     policy: PolicySpec::AlphaVectors(AlphaSpec {
    ///         count: 1,
    ///         lookahead: false,
    ///         symmetry: Symmetry::None,
    ///     }),
    /// };
    /// let mut bytes = vec![0u8; FileLayout::for_header(&header).unwrap().total_len()];
    /// write_file(&header, &mut bytes, |section, out| match section {
    ///     Section::Actions => out[0] = 2,
    ///     _ => out.fill(0), // every entry 0.0
    /// })
    /// .unwrap();
    /// let file = PolicyFile::load(&bytes, &case).unwrap();
    /// assert_eq!(file.alpha_vectors().unwrap().action(0), 2);
    /// // A file is refused for another case, and when a byte is changed.
    /// let other = NamedCase::Windy21x11.case();
    /// assert_eq!(PolicyFile::load(&bytes, &other).unwrap_err(), FileError::CaseMismatch);
    /// bytes[30] ^= 1;
    /// assert!(PolicyFile::load(&bytes, &case).is_err());
    /// ```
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
        let mut sections = [Section::Actions; 3 * MAX_LAYERS];
        let count = match self.layout.sections {
            Sections::Network { count, .. } => {
                for l in 0..count {
                    sections[3 * l] = Section::Kernel(l);
                    sections[3 * l + 1] = Section::Scales(l);
                    sections[3 * l + 2] = Section::Bias(l);
                }
                3 * count
            }
            Sections::Alpha { rank: 0, .. } => {
                sections[1] = Section::Vectors;
                2
            }
            Sections::Alpha { .. } => {
                sections[1] = Section::Basis;
                sections[2] = Section::Coefficients;
                // Absent (skipped below) in an `f32` set, the offsets in format version 1.
                sections[3] = Section::BasisScales;
                sections[4] = Section::CoefficientScales;
                sections[5] = Section::CoefficientOffsets;
                6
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
            Sections::Alpha { weights, .. } => {
                for (vector, &action) in self.section(Section::Actions).iter().enumerate() {
                    if action >= 4 {
                        return Err(FileError::BadAction { vector, action });
                    }
                }
                finite("vectors", 0, self.section(Section::Vectors), false)?;
                if weights == WeightType::F32 {
                    finite("basis", 0, self.section(Section::Basis), false)?;
                    finite(
                        "coefficients",
                        0,
                        self.section(Section::Coefficients),
                        false,
                    )?;
                } else {
                    finite("basis scales", 0, self.section(Section::BasisScales), true)?;
                    finite(
                        "coefficient scales",
                        0,
                        self.section(Section::CoefficientScales),
                        true,
                    )?;
                    finite(
                        "coefficient offsets",
                        0,
                        self.section(Section::CoefficientOffsets),
                        false,
                    )?;
                }
                self.check_low_rank_bound()?;
            }
        }
        Ok(())
    }

    /// A low-rank set's vectors `Σ_j c_kj β_j` must be finite in `f32` too (and in an `i8` set
    /// each `q · scale` first), and so must their dot products with a belief (whose
    /// probabilities sum to at most 1): both are bounded by `max |β| · Σ_j |c_kj|`, which must
    /// stay below half of `f32::MAX`. One pass over the basis and one over the coefficients
    /// (the vectors themselves are never formed: `count · len · rank` work), in
    /// `f32` (the Cortex-M4F has no double-precision unit): a sum or product that overflows
    /// to infinity is above the limit too, and the bound's rounding is far below the factor 2.
    fn check_low_rank_bound(&self) -> Result<(), FileError> {
        let Sections::Alpha { rank, .. } = self.layout.sections else {
            return Ok(());
        };
        if rank == 0 {
            return Ok(());
        }
        let Ok(view) = self.alpha_vectors() else {
            return Ok(());
        };
        // The largest basis entry, then each vector's bound, as the runtime reads them
        // (dequantized in an `i8` set).
        let overflow = |index| FileError::NonFinite {
            section: "low-rank vectors (their scaled numbers overflow f32)",
            layer: 0,
            index,
        };
        let mut largest = 0.0f32;
        for j in 0..rank {
            for i in 0..view.len() {
                // Finite in an `f32` set; `q · scale` can overflow in an `i8` one.
                let v = view.basis_entry(j, i).abs();
                if !v.is_finite() {
                    return Err(overflow(j));
                }
                largest = largest.max(v);
            }
        }
        let limit = f32::MAX / 2.0;
        // An `i8` set with offsets is computed as `Σ_j o_j p_j + Σ_j q_kj (s_j p_j)`: each part
        // must stay finite too, whatever the vectors' sum.
        if view.weights() == WeightType::I8 {
            let parts = (0..rank).fold(0.0f32, |sum, j| {
                sum + view.coefficient_offset(j).abs() + 127.0 * view.coefficient_scale(j)
            });
            if largest * parts > limit {
                return Err(FileError::NonFinite {
                    section: "low-rank vectors (their offsets and scales overflow f32)",
                    layer: 0,
                    index: 0,
                });
            }
        }
        for vector in 0..view.count() {
            let mut sum = 0.0f32;
            for j in 0..rank {
                let c = view.coefficient(vector, j);
                if !c.is_finite() {
                    return Err(overflow(vector));
                }
                sum += c.abs();
            }
            let bound = largest * sum;
            // NaN only as 0 · inf: a zero basis makes every vector zero, whatever its sum.
            if bound > limit {
                return Err(FileError::NonFinite {
                    section: "low-rank vectors (their combination overflows f32)",
                    layer: 0,
                    index: vector,
                });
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

    /// The file's format version ([`OLDEST_VERSION`] to [`VERSION`]).
    pub const fn version(&self) -> u16 {
        self.layout.version
    }

    /// Where each section of the file lies ([`FileLayout::section`]).
    pub const fn layout(&self) -> &FileLayout {
        &self.layout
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
        match &self.header.policy {
            PolicySpec::ValueNetwork(spec) => self.layers(spec),
            _ => Err(FileError::WrongKind),
        }
    }

    /// The feature network and the features it reads, if the file holds one.
    pub fn feature_network(&self) -> Result<(FeatureSet, NetworkView<'a>), FileError> {
        match &self.header.policy {
            PolicySpec::FeatureNetwork(spec) => Ok((spec.features, self.layers(&spec.network)?)),
            _ => Err(FileError::WrongKind),
        }
    }

    fn layers(&self, spec: &NetworkSpec) -> Result<NetworkView<'a>, FileError> {
        let Sections::Network { count, weights, .. } = self.layout.sections else {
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

    /// The alpha vectors, if the file holds them, dense or in low rank.
    pub fn alpha_vectors(&self) -> Result<AlphaView<'a>, FileError> {
        let (lookahead, symmetry) = match &self.header.policy {
            PolicySpec::AlphaVectors(spec) => (spec.lookahead, spec.symmetry),
            PolicySpec::LowRankAlphaVectors(spec) | PolicySpec::LowRankAlphaVectorsI8(spec) => {
                (spec.lookahead, spec.symmetry)
            }
            _ => return Err(FileError::WrongKind),
        };
        let Sections::Alpha {
            count,
            len,
            rank,
            weights,
            ..
        } = self.layout.sections
        else {
            return Err(FileError::WrongKind);
        };
        Ok(AlphaView {
            count,
            len,
            rank,
            weights,
            lookahead,
            symmetry,
            actions: self.section(Section::Actions),
            vectors: if rank == 0 {
                self.section(Section::Vectors)
            } else {
                self.section(Section::Basis)
            },
            coefficients: self.section(Section::Coefficients),
            basis_scales: self.section(Section::BasisScales),
            coefficient_scales: self.section(Section::CoefficientScales),
            coefficient_offsets: self.section(Section::CoefficientOffsets),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::NamedCase;

    /// The file of `policy` on the 7x7 case, each section filled by `fill`.
    fn file_7x7(policy: PolicySpec, fill: impl FnMut(Section, &mut [u8])) -> std::vec::Vec<u8> {
        let header = Header {
            case: CaseSpec::of(&NamedCase::Isotropic7x7.case()),
            policy,
        };
        let mut bytes = std::vec![0u8; FileLayout::for_header(&header).unwrap().total_len()];
        write_file(&header, &mut bytes, fill).unwrap();
        bytes
    }

    /// An alpha-vector file on the 7x7 case whose vector `k` has entries `k + i / 1000`.
    fn alpha_file(count: u32) -> (Case, std::vec::Vec<u8>) {
        let case = NamedCase::Isotropic7x7.case();
        let len = case.grid().offsets();
        let policy = PolicySpec::AlphaVectors(AlphaSpec {
            count,
            lookahead: true,
            symmetry: Symmetry::None,
        });
        let bytes = file_7x7(policy, |section, out| match section {
            Section::Actions => {
                for (k, a) in out.iter_mut().enumerate() {
                    *a = (k % 4) as u8;
                }
            }
            Section::Vectors => {
                for (j, v) in out.chunks_exact_mut(4).enumerate() {
                    let value = (j / len) as f32 + (j % len) as f32 / 1000.0;
                    v.copy_from_slice(&value.to_le_bytes());
                }
            }
            _ => unreachable!("an alpha-vector file has no layers"),
        });
        (case, bytes)
    }

    #[test]
    fn a_written_file_reads_back_in_place() {
        let (case, bytes) = alpha_file(3);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(file.bytes().len(), bytes.len());
        let set = file.alpha_vectors().unwrap();
        assert_eq!((set.count(), set.len()), (3, case.grid().offsets()));
        assert!(set.lookahead());
        assert_eq!(set.action(2), 2);
        assert_eq!(set.entry(1, 5), 1.005);
        assert!(file.network().is_err());
        // Bytes past the file's length (an erased flash partition) are ignored.
        let mut padded = bytes.clone();
        padded.extend_from_slice(&[0xff; 100]);
        assert!(PolicyFile::load(&padded, &case).is_ok());
    }

    #[test]
    fn every_truncation_and_every_flipped_bit_is_refused() {
        let (case, dense) = alpha_file(2);
        for bytes in [dense, low_rank_file(3, 2, 0.5)] {
            for len in 0..bytes.len() {
                assert!(PolicyFile::parse(&bytes[..len]).is_err(), "{len} bytes");
            }
            let mut flipped = bytes.clone();
            for at in 0..bytes.len() {
                for bit in 0..8 {
                    flipped[at] ^= 1 << bit;
                    assert!(
                        PolicyFile::load(&flipped, &case).is_err(),
                        "bit {bit} of byte {at}"
                    );
                    flipped[at] ^= 1 << bit;
                }
            }
        }
    }

    /// A low-rank file on the 7x7 case: `count` vectors, basis vector `j` with entries
    /// `j + 1 + i / 1000`, coefficients `c_kj = k - j / 2`.
    fn low_rank_file(count: u32, rank: u32, coefficient: f32) -> std::vec::Vec<u8> {
        let len = NamedCase::Isotropic7x7.case().grid().offsets();
        let policy = PolicySpec::LowRankAlphaVectors(LowRankAlphaSpec {
            count,
            rank,
            lookahead: false,
            symmetry: Symmetry::None,
        });
        file_7x7(policy, |section, out| match section {
            Section::Actions => out.fill(3),
            Section::Basis => {
                for (at, v) in out.chunks_exact_mut(4).enumerate() {
                    let value = (at / len + 1) as f32 + (at % len) as f32 / 1000.0;
                    v.copy_from_slice(&value.to_le_bytes());
                }
            }
            Section::Coefficients => {
                for (at, v) in out.chunks_exact_mut(4).enumerate() {
                    let (k, j) = (at / rank as usize, at % rank as usize);
                    let value = if at == 1 {
                        coefficient
                    } else {
                        k as f32 - j as f32 / 2.0
                    };
                    v.copy_from_slice(&value.to_le_bytes());
                }
            }
            _ => unreachable!("a low-rank set has no {section:?} section"),
        })
    }

    #[test]
    fn a_low_rank_set_reads_back_as_the_vectors_it_combines() {
        let case = NamedCase::Isotropic7x7.case();
        let bytes = low_rank_file(4, 2, -0.5);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(file.header().policy.kind_name(), "low-rank-alpha-vectors");
        let set = file.alpha_vectors().unwrap();
        let len = case.grid().offsets();
        assert_eq!((set.count(), set.len(), set.rank()), (4, len, 2));
        assert_eq!(set.numbers(), 2 * len + 4 * 2);
        assert_eq!(set.action(3), 3);
        assert_eq!(set.coefficient(2, 1), 1.5);
        assert_eq!(set.basis_entry(1, 7), 2.007);
        // α_2[7] = 2 · 1.007 + 1.5 · 2.007.
        assert!((set.entry(2, 7) - (2.0 * 1.007 + 1.5 * 2.007)).abs() < 1e-5);
        // A dense set reports rank 0 and its own numbers.
        let (_, dense) = alpha_file(3);
        let dense = PolicyFile::load(&dense, &case).unwrap();
        let dense = dense.alpha_vectors().unwrap();
        assert_eq!((dense.rank(), dense.numbers()), (0, 3 * len));
    }

    #[test]
    fn a_low_rank_set_of_rank_0_above_its_count_or_with_a_nan_is_refused() {
        let case = NamedCase::Isotropic7x7.case();
        for (count, rank) in [(3, 0), (3, 4), (0, 1)] {
            let header = Header {
                case: CaseSpec::of(&case),
                policy: PolicySpec::LowRankAlphaVectors(LowRankAlphaSpec {
                    count,
                    rank,
                    lookahead: true,
                    symmetry: Symmetry::None,
                }),
            };
            assert!(
                matches!(
                    FileLayout::for_header(&header),
                    Err(FileError::InconsistentShapes(_))
                ),
                "count {count} rank {rank}"
            );
        }
        let bytes = low_rank_file(3, 3, f32::NAN);
        assert_eq!(
            PolicyFile::parse(&bytes).unwrap_err(),
            FileError::NonFinite {
                section: "coefficients",
                layer: 0,
                index: 1
            }
        );
        // Finite parts whose combination overflows f32 are refused too.
        let bytes = low_rank_file(3, 3, 1.0e38);
        assert_eq!(
            PolicyFile::parse(&bytes).unwrap_err(),
            FileError::NonFinite {
                section: "low-rank vectors (their combination overflows f32)",
                layer: 0,
                index: 0
            }
        );
        // A network's accessor does not read it.
        let bytes = low_rank_file(3, 3, 0.25);
        assert_eq!(
            PolicyFile::parse(&bytes).unwrap().network().unwrap_err(),
            FileError::WrongKind
        );
    }

    /// An `i8` low-rank file on the 7x7 case (169 entries: blocks of 64, 64 and 41): basis
    /// `q = (i % 7) - 3 + j` with block scale `(j + 1) · 0.01 · (block + 1)`, coefficients
    /// `q = k - j` with column scale `coefficient_scale` and offset `offset` for `j = 0`, 0.5
    /// and -1.5 otherwise.
    fn i8_low_rank_file(
        count: u32,
        rank: u32,
        coefficient_scale: f32,
        offset: f32,
    ) -> std::vec::Vec<u8> {
        let len = NamedCase::Isotropic7x7.case().grid().offsets();
        let blocks = len.div_ceil(LOW_RANK_BLOCK);
        let policy = PolicySpec::LowRankAlphaVectorsI8(LowRankAlphaSpec {
            count,
            rank,
            lookahead: false,
            symmetry: Symmetry::None,
        });
        file_7x7(policy, |section, out| match section {
            Section::Actions => out.fill(1),
            Section::Basis => {
                for (at, q) in out.iter_mut().enumerate() {
                    *q = (((at % len) % 7) as i8 - 3 + (at / len) as i8) as u8;
                }
            }
            Section::BasisScales => {
                for (at, v) in out.chunks_exact_mut(4).enumerate() {
                    let (j, block) = (at / blocks, at % blocks);
                    let scale = (j + 1) as f32 * 0.01 * (block + 1) as f32;
                    v.copy_from_slice(&scale.to_le_bytes());
                }
            }
            Section::Coefficients => {
                for (at, q) in out.iter_mut().enumerate() {
                    let (k, j) = (at / rank as usize, at % rank as usize);
                    *q = (k as i8 - j as i8) as u8;
                }
            }
            Section::CoefficientScales => {
                for (j, v) in out.chunks_exact_mut(4).enumerate() {
                    let scale = if j == 0 { coefficient_scale } else { 0.5 };
                    v.copy_from_slice(&scale.to_le_bytes());
                }
            }
            Section::CoefficientOffsets => {
                for (j, v) in out.chunks_exact_mut(4).enumerate() {
                    let o = if j == 0 { offset } else { -1.5 };
                    v.copy_from_slice(&o.to_le_bytes());
                }
            }
            _ => unreachable!("an i8 low-rank set has no {section:?} section"),
        })
    }

    #[test]
    fn an_i8_low_rank_set_reads_back_dequantized_by_block_and_by_column() {
        let case = NamedCase::Isotropic7x7.case();
        let bytes = i8_low_rank_file(4, 2, 0.25, 40.0);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(file.version(), 2);
        assert_eq!(
            file.header().policy.kind_name(),
            "low-rank-alpha-vectors-i8"
        );
        let set = file.alpha_vectors().unwrap();
        let len = case.grid().offsets();
        assert_eq!((set.count(), set.len(), set.rank()), (4, len, 2));
        assert_eq!(set.weights(), WeightType::I8);
        // The same numbers as the f32 kind; a quarter of their bytes, plus the scales.
        assert_eq!(set.numbers(), 2 * len + 4 * 2);
        assert_eq!(set.bytes(), 4 + 2 * len + 4 * 2 + 4 * (2 * 3 + 2 + 2));
        // Entry 130 of basis vector 1 is in block 2: q = 130 % 7 - 3 + 1 = 2, scale 0.06.
        assert_eq!(set.basis_entry(1, 130), 2.0 * (2.0 * 0.01 * 3.0));
        // Entry 5 of basis vector 0: q = 2, scale 0.01.
        assert_eq!(set.basis_entry(0, 5), 2.0 * 0.01);
        assert_eq!(set.coefficient(3, 0), 40.0 + 3.0 * 0.25);
        assert_eq!(set.coefficient(3, 1), -1.5 + 2.0 * 0.5);
        let expected = set.coefficient(3, 0) * set.basis_entry(0, 5)
            + set.coefficient(3, 1) * set.basis_entry(1, 5);
        assert!((set.entry(3, 5) - expected).abs() < 1e-6);
        assert_eq!(set.action(0), 1);
    }

    #[test]
    fn an_i8_low_rank_set_with_a_bad_scale_or_any_damage_is_refused() {
        let case = NamedCase::Isotropic7x7.case();
        for (scale, what) in [
            (-0.25, "a negative scale"),
            (f32::NAN, "a NaN scale"),
            (f32::INFINITY, "an infinite scale"),
            // Finite, but vector 2's q = 2 times it overflows f32.
            (f32::MAX, "a scale whose products overflow"),
        ] {
            let bytes = i8_low_rank_file(3, 2, scale, 0.0);
            assert!(
                matches!(
                    PolicyFile::load(&bytes, &case),
                    Err(FileError::NonFinite { .. })
                ),
                "{what}"
            );
        }
        for (offset, what) in [
            (f32::NAN, "a NaN offset"),
            (f32::NEG_INFINITY, "an infinite offset"),
        ] {
            let bytes = i8_low_rank_file(3, 2, 0.25, offset);
            assert!(
                matches!(
                    PolicyFile::load(&bytes, &case),
                    Err(FileError::NonFinite { .. })
                ),
                "{what}"
            );
        }
        // One vector whose only coefficient is its offset (q = 0), 0.5: finite and small, but
        // the runtime's `q · (s · p)` may overflow at that scale.
        let bytes = i8_low_rank_file(1, 1, f32::MAX / 10.0, 0.5);
        assert_eq!(
            PolicyFile::load(&bytes, &case).unwrap_err(),
            FileError::NonFinite {
                section: "low-rank vectors (their offsets and scales overflow f32)",
                layer: 0,
                index: 0
            }
        );
        // A zero column is valid: those coefficients are all its offset.
        let file_bytes = i8_low_rank_file(3, 2, 0.0, 2.0);
        let file = PolicyFile::load(&file_bytes, &case).unwrap();
        assert_eq!(file.alpha_vectors().unwrap().coefficient(2, 0), 2.0);
        let bytes = i8_low_rank_file(3, 2, 0.25, 40.0);
        for len in 0..bytes.len() {
            assert!(PolicyFile::parse(&bytes[..len]).is_err(), "{len} bytes");
        }
        let mut flipped = bytes.clone();
        for at in 0..bytes.len() {
            for bit in 0..8 {
                flipped[at] ^= 1 << bit;
                assert!(
                    PolicyFile::load(&flipped, &case).is_err(),
                    "bit {bit} of byte {at}"
                );
                flipped[at] ^= 1 << bit;
            }
        }
    }

    /// Writes the CRC of `bytes` (a whole file) into its last 4 bytes.
    fn fix_crc(bytes: &mut [u8]) {
        let end = bytes.len() - CRC_LEN;
        let crc = crc32(&bytes[..end]);
        bytes[end..].copy_from_slice(&crc.to_le_bytes());
    }

    /// `bytes` (an `i8` low-rank file of version 2) as version 1 wrote it: without the
    /// coefficient offsets, the last section.
    fn as_version_1(bytes: &[u8]) -> std::vec::Vec<u8> {
        let file = PolicyFile::parse(bytes).unwrap();
        let scales = file.layout.section(Section::CoefficientScales).unwrap();
        let mut old = bytes[..scales.end].to_vec();
        old.extend_from_slice(&[0; CRC_LEN]);
        old[8..10].copy_from_slice(&1u16.to_le_bytes());
        let total = old.len() as u32;
        old[16..20].copy_from_slice(&total.to_le_bytes());
        fix_crc(&mut old);
        old
    }

    #[test]
    fn a_version_1_i8_low_rank_set_reads_with_offsets_0() {
        let case = NamedCase::Isotropic7x7.case();
        let new = i8_low_rank_file(4, 2, 0.25, 40.0);
        let old = as_version_1(&new);
        assert!(old.len() < new.len());
        let file = PolicyFile::load(&old, &case).unwrap();
        assert_eq!(file.version(), 1);
        let set = file.alpha_vectors().unwrap();
        assert_eq!(set.coefficient(3, 0), 3.0 * 0.25);
        assert_eq!(set.coefficient(3, 1), 2.0 * 0.5);
        assert_eq!(set.bytes(), 4 + 2 * 169 + 4 * 2 + 4 * (2 * 3 + 2));
        // Version 2 must have the offsets, version 1 must not; no other version is read.
        let mut short = old.clone();
        short[8..10].copy_from_slice(&2u16.to_le_bytes());
        fix_crc(&mut short);
        assert!(matches!(
            PolicyFile::parse(&short),
            Err(FileError::InconsistentShapes(_))
        ));
        let mut later = new.clone();
        later[8..10].copy_from_slice(&4u16.to_le_bytes());
        assert_eq!(
            PolicyFile::parse(&later).unwrap_err(),
            FileError::UnsupportedVersion(4)
        );
    }

    /// A set closed under the flip is written in version 3, whose header carries the group;
    /// its header is not a version-2 one, and only the flip is a group of an alpha-vector set.
    #[test]
    fn a_symmetric_set_is_version_3_and_refused_as_anything_else() {
        let case = NamedCase::Isotropic7x7.case();
        let spec = |symmetry| {
            PolicySpec::LowRankAlphaVectors(LowRankAlphaSpec {
                count: 3,
                rank: 2,
                lookahead: false,
                symmetry,
            })
        };
        let fill = |section: Section, out: &mut [u8]| {
            if section == Section::Actions {
                out.copy_from_slice(&[0, 2, 3]);
            }
        };
        let plain = file_7x7(spec(Symmetry::None), fill);
        let bytes = file_7x7(spec(Symmetry::YFlip), fill);
        // One byte more of header (the group), the same payload.
        assert_eq!(u32_at(&bytes, 12), u32_at(&plain, 12) + 1);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(file.version(), 3);
        assert_eq!(PolicyFile::parse(&plain).unwrap().version(), 1);
        assert_eq!(file.alpha_vectors().unwrap().symmetry(), Symmetry::YFlip);
        assert_eq!(file.header().alpha_symmetry(), Symmetry::YFlip);
        let mut older = bytes.clone();
        older[8..10].copy_from_slice(&2u16.to_le_bytes());
        fix_crc(&mut older);
        assert_eq!(PolicyFile::parse(&older).unwrap_err(), FileError::BadHeader);
        // A writer cannot put the group in an older version, nor another group anywhere.
        let header = Header {
            case: CaseSpec::of(&case),
            policy: spec(Symmetry::YFlip),
        };
        assert!(matches!(
            FileLayout::new(&header, 40, 2),
            Err(FileError::InconsistentShapes(_))
        ));
        let square = Header {
            case: CaseSpec::of(&case),
            policy: spec(Symmetry::D4),
        };
        assert!(matches!(
            FileLayout::for_header(&square),
            Err(FileError::InconsistentShapes(_))
        ));
        let mut scratch = [0u8; MAX_HEADER_LEN];
        assert!(header.encode(2, &mut scratch).is_err());
    }

    #[test]
    fn a_non_finite_entry_is_refused_even_with_a_valid_crc() {
        let policy = PolicySpec::AlphaVectors(AlphaSpec {
            count: 1,
            lookahead: false,
            symmetry: Symmetry::None,
        });
        let bytes = file_7x7(policy, |section, out| {
            if section == Section::Vectors {
                out[..4].copy_from_slice(&f32::NAN.to_le_bytes());
            }
        });
        assert!(PolicyFile::parse(&bytes).is_err());
    }
}
