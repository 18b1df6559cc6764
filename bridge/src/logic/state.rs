//! The state persisted after every step, to continue a search after a restart.
//!
//! The file is the magic `PLUMEST3`, the state `postcard`-encoded, and a CRC-32 (the policy
//! file's, little-endian) of everything before it: a flipped bit or a torn write is refused
//! rather than resumed from. [`StateFile`] holds the file for one run: an exclusive lock, so
//! that two bridges never drive from the same search.

use crate::error::{Context as _, Result};
use plume_runtime::file::CaseSpec;
use plume_runtime::grid::Cell;
use serde::{Deserialize, Serialize};

use super::End;
use crate::hits::Counters;

/// What is persisted after every step, to continue a search after a restart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedState {
    /// The case the belief is over.
    pub case: CaseSpec,
    /// The policy's name.
    pub policy: String,
    /// Moves made.
    pub step: u32,
    /// The robot's cell after them.
    pub agent: Cell,
    /// Whether the robot had arrived at `agent` but not sniffed there yet (a restart sniffs
    /// first); otherwise the belief includes `agent`'s sniff and a restart decides the next
    /// move.
    pub sniff_pending: bool,
    /// The cell of the belief's last update (where it is 0: the robot was there).
    pub belief_cell: Cell,
    /// `b(s)`, x-major (the runtime's order).
    pub belief: Vec<f64>,
    /// Hits counted since the start (not counting `h0`).
    pub total_hits: u64,
    /// Rejection counters.
    pub counters: Counters,
    /// Set once the search ended.
    pub end: Option<End>,
}

impl SavedState {
    /// The postcard encoding, between a format tag and a checksum.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let mut out = SAVED_STATE_MAGIC.to_vec();
        out.extend(postcard::to_stdvec(self)?);
        let crc = plume_runtime::file::crc32(&out);
        out.extend(crc.to_le_bytes());
        Ok(out)
    }

    /// Decodes [`Self::encode`]'s bytes.
    pub fn decode(bytes: &[u8]) -> Result<SavedState> {
        if bytes.starts_with(b"PLUMEST2") {
            return Err(crate::error::format_error!(
                "a state file of an older plume-bridge (format 2, before the implausible-reading counter): finish that search with it, or start a new one"
            ));
        }
        if !bytes.starts_with(&SAVED_STATE_MAGIC) {
            return Err(crate::error::format_error!(
                "not a plume-bridge state file (bad magic)"
            ));
        }
        let Some((covered, crc)) = bytes
            .len()
            .checked_sub(4)
            .filter(|&n| n >= SAVED_STATE_MAGIC.len())
            .map(|n| bytes.split_at(n))
        else {
            return Err(crate::error::format_error!(
                "corrupt plume-bridge state file (truncated)"
            ));
        };
        let expected = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
        if plume_runtime::file::crc32(covered) != expected {
            return Err(crate::error::format_error!(
                "corrupt plume-bridge state file (checksum mismatch)"
            ));
        }
        let (state, rest) = postcard::take_from_bytes(&covered[SAVED_STATE_MAGIC.len()..])
            .context("corrupt plume-bridge state file")?;
        if !rest.is_empty() {
            return Err(crate::error::format_error!(
                "corrupt plume-bridge state file ({} bytes after the state)",
                rest.len()
            ));
        }
        Ok(state)
    }
}

/// Format 3: the rejection counters count implausible readings, and a checksum ends the file.
const SAVED_STATE_MAGIC: [u8; 8] = *b"PLUMEST3";

/// A state file held for one run: its directory checked writable before the robot moves,
/// and an exclusive lock on `FILE.lock` (with the holder's PID in it) for as long as this
/// lives, so that a second bridge on the same search is refused. The lock is the operating
/// system's (released even if the process is killed); the lock file stays, harmless.
#[derive(Debug)]
pub struct StateFile {
    path: std::path::PathBuf,
    _lock: std::fs::File,
}

impl StateFile {
    /// Takes `path` for this run, or says why not: its directory is missing or not writable,
    /// or another process holds it.
    pub fn hold(path: &std::path::Path) -> Result<StateFile> {
        use std::io::{Read as _, Seek as _, Write as _};
        let mut lock_name = path.file_name().unwrap_or_default().to_owned();
        lock_name.push(".lock");
        let lock_path = path.with_file_name(lock_name);
        let mut lock = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .with_context(|| {
                format!(
                    "the state file {} cannot be written here (its lock {} cannot be created)",
                    path.display(),
                    lock_path.display()
                )
            })?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = lock.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(crate::error::invalid!(
                    "{} is in use by another plume-bridge (PID {})",
                    path.display(),
                    if holder.is_empty() { "unknown" } else { holder }
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", lock_path.display()));
            }
        }
        lock.set_len(0)
            .and_then(|()| lock.rewind())
            .and_then(|()| writeln!(lock, "{}", std::process::id()))
            .and_then(|()| lock.sync_all())
            .with_context(|| format!("writing {}", lock_path.display()))?;
        Ok(StateFile {
            path: path.to_owned(),
            _lock: lock,
        })
    }

    /// The state file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> SavedState {
        let case = plume_runtime::case::Preset::IsotropicSmall.case();
        SavedState {
            case: CaseSpec::of(&case),
            policy: "infotaxis".into(),
            step: 3,
            agent: Cell::new(9, 10),
            sniff_pending: false,
            belief_cell: Cell::new(9, 10),
            belief: vec![1.0 / 360.0; 361],
            total_hits: 2,
            counters: Counters::default(),
            end: None,
        }
    }

    #[test]
    fn every_flipped_bit_and_every_truncation_is_refused() {
        let bytes = state().encode().unwrap();
        assert_eq!(SavedState::decode(&bytes).unwrap(), state());
        let mut flipped = bytes.clone();
        for at in 0..bytes.len() {
            for bit in 0..8 {
                flipped[at] ^= 1 << bit;
                assert!(
                    SavedState::decode(&flipped).is_err(),
                    "bit {bit} of byte {at}"
                );
                flipped[at] ^= 1 << bit;
            }
        }
        for len in 0..bytes.len() {
            assert!(SavedState::decode(&bytes[..len]).is_err(), "{len} bytes");
        }
    }

    #[test]
    fn a_held_state_file_is_refused_with_its_holder() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("search.state");
        let held = StateFile::hold(&path).unwrap();
        assert_eq!(held.path(), path);
        // The lock is per open file: a second hold, even in this process, is refused.
        let e = StateFile::hold(&path).unwrap_err().to_string();
        assert!(e.contains(&format!("PID {}", std::process::id())), "{e}");
        drop(held);
        assert!(StateFile::hold(&path).is_ok());
        let missing = dir.path().join("nowhere").join("search.state");
        let e = StateFile::hold(&missing).unwrap_err().report().to_string();
        assert!(e.contains("cannot be written here"), "{e}");
    }
}
