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
//! | 8 | 2 | format version, [`OLDEST_VERSION`] to [`VERSION`] (below) |
//! | 10 | 2 | flags, 0 (reserved) |
//! | 12 | 4 | header length `n` |
//! | 16 | 4 | total length `L`, CRC included |
//! | 20 | `n` | [`Header`], `postcard`-encoded |
//! | … | | payload sections, each starting at a multiple of [`ALIGN`] from the start, zero-padded |
//! | `L - 4` | 4 | [`crc32`] of bytes `0..L-4` |
//!
//! Payload of a value network (over the agent-centred belief, or over belief features),
//! layer after layer: the kernel, row-major `(inputs, outputs)`
//! (Keras' layout), as `f32` or `i8`; for `i8`, one `f32` scale per output (weight =
//! `q · scale[o]`); the bias, `outputs` `f32`. Payload of an alpha-vector set: one action byte
//! per vector, then the vectors, `f32`, each over the agent-centred offsets (below). Payload of a
//! low-rank alpha-vector set: one action byte per vector, the `rank` basis vectors (`f32`, each
//! over the agent-centred offsets), then the coefficients, row-major `(count, rank)`; in an
//! `i8` low-rank set both are `i8`, followed by the basis' scales (`f32`, one per
//! [`LOW_RANK_BLOCK`] entries of each basis vector, row-major `(rank, blocks)`), the
//! coefficients' (`f32`, one per basis vector) and, from version 2, the coefficients' offsets
//! (`f32`, one per basis vector): coefficient `c_kj = o_j + q_kj · s_j`.
//!
//! # Versions
//! Version 2 added the `i8` low-rank set's coefficient offsets (a version-1 one reads with
//! offsets 0); every other file is the same in both. Version 3 added an alpha-vector set's
//! symmetry to its header ([`AlphaSpec::symmetry`]: the set closed under the `y`-flip); versions
//! 1 and 2 encode the header without it. A writer gives each file the oldest version
//! that holds it ([`Header::format_version`]), so that a runtime built before a version still
//! reads every file it can.
//!
//! Network inputs and alpha vectors use the *agent-centred* layout of MODEL.md: for a source
//! `s` and the agent `a`, entry `(nx-1 + sx-ax)·(2ny-1) + (ny-1 + sy-ay)`, `(2nx-1)(2ny-1)`
//! entries in all; the centre is the "found" state.
//!
//! Bytes past `L` are ignored, so a file can sit in a larger, erased flash partition.

mod crc;
mod error;
mod header;
mod layout;
mod parse;
mod view;

pub use crc::crc32;
pub use error::FileError;
pub use header::{
    AlphaSpec, CaseSpec, FeatureNetworkSpec, Header, LOW_RANK_BLOCK, LowRankAlphaSpec, NetworkSpec,
    PolicySpec, WeightType,
};
pub use layout::{FileLayout, Section, write_file};
use layout::{Sections, low_rank_blocks};
pub use parse::PolicyFile;
pub(crate) use parse::f32_at;
pub use view::{AlphaView, DenseView, NetworkView};

use crate::case::Case;
use crate::features::FeatureSet;
use crate::grid::{Cell, Grid, Symmetry};
use crate::model::{HitModel, ModelError};
use core::fmt;
use serde::{Deserialize, Serialize};

/// The first 8 bytes of every policy file.
pub const MAGIC: [u8; 8] = *b"PLUMEPOL";
/// The newest format version this runtime reads and writes (see the module docs).
pub const VERSION: u16 = 3;
/// The oldest format version this runtime reads.
pub const OLDEST_VERSION: u16 = 1;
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
