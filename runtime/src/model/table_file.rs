//! Likelihood tables as a file: computed once on a host (in `f64`, then stored at the
//! precision the robot runs), placed in a microcontroller's flash, and read back at boot
//! instead of building them there, which on a Cortex-M4F (a single-precision FPU) takes about
//! 140 M instructions of software double precision.
//!
//! Layout (little-endian):
//!
//! | bytes | what |
//! |---|---|
//! | 8 | magic `PLUMELIK` |
//! | 4 | the file's length `L` |
//! | 2 | the header's length `H` |
//! | 1 | bytes per element: 4 (`f32`) or 8 (`f64`) |
//! | 1 | flags: bit 0, the `ln Pr` table follows the `Pr` one |
//! | `H` | the case ([`CaseSpec`], postcard) |
//! | `n` elements | `Pr(h | r)`, in [`Likelihood`]'s layout (`n` = [`Likelihood::table_len`]) |
//! | `n` elements | `ln Pr(h | r)`, if flagged |
//! | 4 | CRC-32 of bytes `0..L-4` |
//!
//! Reading checks the magic, the length, the CRC, the precision, the case (the one the robot
//! runs must match, as for a policy file), then copies the elements into the caller's tables
//! and validates them as [`Likelihood::from_filled`] does (every `Pr` a probability, every
//! offset's distribution summing to 1, the found offset all zero).

use core::fmt;

use super::{Likelihood, ModelError};
use crate::case::Case;
use crate::file::{CaseSpec, crc32};
use crate::real::Real;

/// The file's first bytes.
pub const TABLE_FILE_MAGIC: [u8; 8] = *b"PLUMELIK";
/// Bytes before the header: magic, length, header length, element size, flags.
const PREFIX: usize = 16;
/// The CRC at the end.
const CRC: usize = 4;
/// The longest header written or read (a [`CaseSpec`] takes about 40 bytes).
const MAX_HEADER: usize = 128;

/// Why a table file was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum TableFileError {
    /// Not a table file (no magic).
    BadMagic,
    /// The length field disagrees with the bytes, or a section overruns it.
    BadLength,
    /// The CRC does not match: a damaged file.
    BadCrc,
    /// The header is not a case.
    BadHeader,
    /// Made for another case.
    CaseMismatch,
    /// Stored at another precision than the tables asked for.
    WrongPrecision {
        /// Bytes per element in the file.
        stored: u8,
        /// Bytes per element asked for.
        wanted: u8,
    },
    /// A log table was asked for and the file has none.
    NoLogTable,
    /// The output buffer is too small to write the file.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// The tables are not a valid likelihood (or the storage is too small).
    Model(ModelError),
}

impl fmt::Display for TableFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TableFileError::BadMagic => f.write_str("not a likelihood table file (no PLUMELIK)"),
            TableFileError::BadLength => f.write_str("table file truncated or its length corrupt"),
            TableFileError::BadCrc => f.write_str("table file damaged (CRC mismatch)"),
            TableFileError::BadHeader => f.write_str("table file header is not a case"),
            TableFileError::CaseMismatch => f.write_str("table file made for another case"),
            TableFileError::WrongPrecision { stored, wanted } => write!(
                f,
                "table file holds {stored}-byte elements, {wanted}-byte ones asked for"
            ),
            TableFileError::NoLogTable => f.write_str("table file has no ln Pr table"),
            TableFileError::BufferTooSmall { needed } => {
                write!(f, "writing a table file needs {needed} bytes")
            }
            TableFileError::Model(e) => write!(f, "table file: {e}"),
        }
    }
}

impl core::error::Error for TableFileError {}

impl From<ModelError> for TableFileError {
    fn from(e: ModelError) -> Self {
        TableFileError::Model(e)
    }
}

fn element_bytes<T: Real>() -> usize {
    core::mem::size_of::<T>()
}

fn header(case: &Case, buffer: &mut [u8; MAX_HEADER]) -> Result<usize, TableFileError> {
    postcard::to_slice(&CaseSpec::of(case), buffer)
        .map(|used| used.len())
        .map_err(|_| TableFileError::BadHeader)
}

/// Bytes of the table file of `lik` (with its log table if it has one).
pub fn table_file_len<T: Real>(lik: &Likelihood<'_, T>, case: &Case) -> usize {
    let mut buffer = [0; MAX_HEADER];
    let header = header(case, &mut buffer).unwrap_or(MAX_HEADER);
    let (table, log) = lik.tables();
    PREFIX + header + (table.len() + log.len()) * element_bytes::<T>() + CRC
}

/// Writes the table file of `lik`, built for `case`, into `out`; returns its length.
pub fn write_table_file<T: Real>(
    lik: &Likelihood<'_, T>,
    case: &Case,
    out: &mut [u8],
) -> Result<usize, TableFileError> {
    let needed = table_file_len(lik, case);
    if out.len() < needed {
        return Err(TableFileError::BufferTooSmall { needed });
    }
    let mut spec = [0; MAX_HEADER];
    let header_len = header(case, &mut spec)?;
    let (table, log) = lik.tables();
    let out = &mut out[..needed];
    out[..8].copy_from_slice(&TABLE_FILE_MAGIC);
    out[8..12].copy_from_slice(&(needed as u32).to_le_bytes());
    out[12..14].copy_from_slice(&(header_len as u16).to_le_bytes());
    out[14] = element_bytes::<T>() as u8;
    out[15] = u8::from(!log.is_empty());
    out[PREFIX..PREFIX + header_len].copy_from_slice(&spec[..header_len]);
    let mut at = PREFIX + header_len;
    for &v in table.iter().chain(log) {
        let n = element_bytes::<T>();
        if n == 4 {
            out[at..at + 4].copy_from_slice(&v.to_f32().to_le_bytes());
        } else {
            out[at..at + 8].copy_from_slice(&v.to_f64().to_le_bytes());
        }
        at += n;
    }
    let crc = crc32(&out[..at]);
    out[at..at + CRC].copy_from_slice(&crc.to_le_bytes());
    Ok(needed)
}

/// Reads the table file `bytes` for `case` into `table` (and `log_table`, which the file must
/// then have), and validates them: the likelihood a robot decides with, without building it.
pub fn read_table_file<'a, T: Real>(
    case: &Case,
    bytes: &[u8],
    table: &'a mut [T],
    log_table: Option<&'a mut [T]>,
) -> Result<Likelihood<'a, T>, TableFileError> {
    if bytes.len() < PREFIX + CRC || bytes[..8] != TABLE_FILE_MAGIC {
        return Err(TableFileError::BadMagic);
    }
    let len = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    if len != bytes.len() {
        return Err(TableFileError::BadLength);
    }
    let stored_crc = u32::from_le_bytes([
        bytes[len - 4],
        bytes[len - 3],
        bytes[len - 2],
        bytes[len - 1],
    ]);
    if crc32(&bytes[..len - CRC]) != stored_crc {
        return Err(TableFileError::BadCrc);
    }
    let header_len = usize::from(u16::from_le_bytes([bytes[12], bytes[13]]));
    let (size, has_log) = (bytes[14], bytes[15] & 1 == 1);
    let wanted = element_bytes::<T>() as u8;
    if size != wanted {
        return Err(TableFileError::WrongPrecision {
            stored: size,
            wanted,
        });
    }
    let body = PREFIX.checked_add(header_len).filter(|&b| b <= len - CRC);
    let body = body.ok_or(TableFileError::BadLength)?;
    let (spec, _) = postcard::take_from_bytes::<CaseSpec>(&bytes[PREFIX..body])
        .map_err(|_| TableFileError::BadHeader)?;
    if !spec.matches(case) {
        return Err(TableFileError::CaseMismatch);
    }
    if log_table.is_some() && !has_log {
        return Err(TableFileError::NoLogTable);
    }
    let n = Likelihood::<T>::table_len(case);
    let planes = if has_log { 2 } else { 1 };
    if len - CRC - body != planes * n * usize::from(size) {
        return Err(TableFileError::BadLength);
    }
    let read = |plane: usize, out: &mut [T]| -> Result<(), TableFileError> {
        if out.len() < n {
            return Err(ModelError::StorageTooSmall {
                needed: n,
                given: out.len(),
            }
            .into());
        }
        let start = body + plane * n * usize::from(size);
        let elements = bytes[start..start + n * usize::from(size)].chunks_exact(usize::from(size));
        for (slot, b) in out.iter_mut().zip(elements) {
            *slot = if size == 4 {
                T::from_f32(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            } else {
                T::from_f64(f64::from_le_bytes([
                    b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7],
                ]))
            };
        }
        Ok(())
    };
    read(0, table)?;
    let log_table = match log_table {
        Some(log) => {
            read(1, log)?;
            let log: &'a [T] = log;
            Some(log)
        }
        None => None,
    };
    Ok(Likelihood::from_filled(case, table, log_table)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{NamedCase, Preset};

    const N: usize = Likelihood::<f32>::table_len_for(21, 11, 2);

    #[test]
    fn a_table_file_reads_back_as_the_built_tables_and_refuses_damage() {
        let case = NamedCase::Windy21x11.case();
        let (mut table, mut log) = ([0.0f32; N], [0.0f32; N]);
        let built = Likelihood::build_with_log(&case, &mut table, &mut log).unwrap();
        let mut file = [0u8; 2 * 4 * N + 256];
        let len = write_table_file(&built, &case, &mut file).unwrap();
        assert_eq!(len, table_file_len(&built, &case));
        let file = &file[..len];
        let (mut t2, mut l2) = ([0.0f32; N], [0.0f32; N]);
        let read = read_table_file(&case, file, &mut t2, Some(&mut l2)).unwrap();
        assert_eq!(read.tables().0, built.tables().0);
        assert_eq!(read.tables().1, built.tables().1);
        // Without the log table too.
        let mut t3 = [0.0f32; N];
        assert!(read_table_file(&case, file, &mut t3, None).is_ok());

        let mut t4 = [0.0f32; N];
        let mut damaged = [0u8; 2 * 4 * N + 256];
        damaged[..len].copy_from_slice(file);
        damaged[len / 2] ^= 1;
        assert_eq!(
            read_table_file(&case, &damaged[..len], &mut t4, None).unwrap_err(),
            TableFileError::BadCrc
        );
        assert_eq!(
            read_table_file(&case, &file[..len - 1], &mut t4, None).unwrap_err(),
            TableFileError::BadLength
        );
        let other = Preset::IsotropicSmall.case();
        let mut big = [0.0f32; Likelihood::<f32>::table_len_for(19, 19, 3)];
        assert_eq!(
            read_table_file(&other, file, &mut big, None).unwrap_err(),
            TableFileError::CaseMismatch
        );
        let mut wide = [0.0f64; N];
        assert_eq!(
            read_table_file(&case, file, &mut wide, None).unwrap_err(),
            TableFileError::WrongPrecision {
                stored: 4,
                wanted: 8
            }
        );
        assert_eq!(
            read_table_file(&case, b"PLUMEPOL", &mut t4, None).unwrap_err(),
            TableFileError::BadMagic
        );
    }
}
