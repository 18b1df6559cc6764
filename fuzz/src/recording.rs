//! The body of the `recording` target: arbitrary bytes read as an MCAP recording and, when
//! any of it reads, replayed through the bridge.
//!
//! Promises checked (a broken one panics, which libFuzzer reports as a crash):
//! - `Session::read` returns `Ok` or `Err`, never panics, never loops, and never allocates
//!   more than the input's length for a record (outside compressed chunks);
//! - a session that reads is replayed, with its own parameters when it has plume's metadata
//!   and with a fixed search otherwise, to `Ok` or an error (a divergence, damage), never a
//!   panic or a hang (libFuzzer's `-timeout` catches a replay whose clock runs away).

use plume_bridge::logic::BridgeConfig;
use plume_bridge::mcap_io::{Session, Topics};
use plume_bridge::replay::{Fallback, replay};
use plume_runtime::case::Preset;

/// Reads `data` as a recording and replays what reads.
pub fn exercise_recording(data: &[u8]) {
    let Ok(session) = Session::read(data) else {
        return;
    };
    if let Some(damage) = &session.damage {
        assert!(!damage.is_empty());
    }
    let fallback = Fallback {
        config: BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0),
        topics: Topics::default(),
        policy_file: None,
    };
    let _ = replay(&session, Some(&fallback));
}
