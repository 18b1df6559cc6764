//! Why a policy file is refused.

use super::*;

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
    /// A feature set's parameters that cannot make features.
    BadFeatures(&'static str),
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
                    "policy file format version {v}, this runtime reads {OLDEST_VERSION} to {VERSION}"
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
            FileError::BadFeatures(what) => {
                write!(f, "policy file's feature set is invalid: {what}")
            }
        }
    }
}

impl core::error::Error for FileError {}
