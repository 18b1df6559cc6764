//! The state persisted after every step, to continue a search after a restart.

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
    /// The postcard encoding, with a format tag.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let mut out = SAVED_STATE_MAGIC.to_vec();
        out.extend(postcard::to_stdvec(self)?);
        Ok(out)
    }

    /// Decodes [`Self::encode`]'s bytes.
    pub fn decode(bytes: &[u8]) -> Result<SavedState> {
        if bytes.starts_with(b"PLUMEST2") {
            return Err(crate::error::format_error!(
                "a state file of an older plume-bridge (format 2, before the implausible-reading counter): finish that search with it, or start a new one"
            ));
        }
        let body = bytes
            .strip_prefix(SAVED_STATE_MAGIC.as_slice())
            .context("not a plume-bridge state file (bad magic)")?;
        postcard::from_bytes(body).context("corrupt plume-bridge state file")
    }
}

/// Format 3: the rejection counters count implausible readings.
const SAVED_STATE_MAGIC: [u8; 8] = *b"PLUMEST3";
