//! The bridge's recordings as other tools and a crash see them: read through their indexes by
//! an independent reader (Python's `mcap`, the way a viewer reads a file), and cut short by
//! `kill -9` in the middle of a search.
//!
//! Network safety: each `plume-bridge sim` here runs in its own network namespace with only
//! loopback up (and its participants are loopback-only anyway), bounded by its own
//! `--max-seconds` and by `timeout`.

mod common;

use std::collections::BTreeMap;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::{in_namespace, namespaced, python};
use plume_bridge::error::Error;
use plume_bridge::mcap_io::Session;
use plume_bridge::replay::replay;

const BRIDGE: &str = env!("CARGO_BIN_EXE_plume-bridge");

#[test]
fn a_recording_reads_through_its_indexes_in_an_independent_reader() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("search.mcap");
    let out = in_namespace(&format!(
        "{BRIDGE} sim --seed 5 --max-seconds 60 --record {}",
        record.display()
    ));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let session = Session::read_file(&record).unwrap();
    assert!(session.damage.is_none(), "{:?}", session.damage);
    let mut by_topic: BTreeMap<String, u64> = BTreeMap::new();
    for m in &session.messages {
        *by_topic.entry(m.topic.clone()).or_default() += 1;
    }
    let total = session.messages.len() as u64;
    // A time window in the middle of the search, which an indexed reader finds from the
    // chunk indexes' time ranges.
    let (first, last) = session.log_times.unwrap();
    let (start, end) = (first + (last - first) / 3, first + 2 * (last - first) / 3);
    let in_window = session
        .messages
        .iter()
        .filter(|m| (start..end).contains(&m.log_time))
        .count() as u64;

    let out = std::process::Command::new(python())
        .arg(common::workspace().join("bridge/peers/read_indexed.py"))
        .arg(&record)
        .args(["--window", &start.to_string(), &end.to_string()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let chunks = report["chunk_indexes"].as_u64().unwrap();
    assert!(chunks >= 2, "{report}");
    assert_eq!(report["indexed_chunks"].as_u64(), Some(chunks), "{report}");
    assert_eq!(report["statistics"].as_u64(), Some(total), "{report}");
    let indexed: BTreeMap<String, u64> =
        serde_json::from_value(report["by_topic"].clone()).unwrap();
    assert_eq!(indexed, by_topic);
    assert_eq!(report["window"].as_u64(), Some(in_window), "{report}");
    assert!(in_window > 0);
    assert_eq!(report["decoded"].as_u64(), Some(total), "{report}");
}

#[test]
fn a_search_killed_mid_run_leaves_a_recording_readable_up_to_its_last_step() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("killed.mcap");
    // A windy search of about a hundred steps; killed once its recording has grown past a few
    // steps, so in the middle of the search whatever the machine's speed.
    let mut child = namespaced(&format!(
        "exec {BRIDGE} sim --case windy-detections --seed 4 --rate-hz 50 --max-seconds 90 --record {}",
        record.display()
    ))
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let until = Instant::now() + Duration::from_secs(90);
    while std::fs::metadata(&record).map_or(0, |m| m.len()) < 60_000 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the search ended before it could be killed"
        );
        assert!(Instant::now() < until, "the recording did not grow");
        std::thread::sleep(Duration::from_millis(20));
    }
    // `timeout` forwards no SIGKILL: kill the bridge itself, the namespace's only process
    // besides it (`exec`), found through timeout's child.
    let timeout_pid = child.id();
    let bridge_pid =
        std::fs::read_to_string(format!("/proc/{timeout_pid}/task/{timeout_pid}/children"))
            .unwrap()
            .split_whitespace()
            .next()
            .expect("timeout's child")
            .to_owned();
    let status = std::process::Command::new("kill")
        .args(["-KILL", &bridge_pid])
        .status()
        .unwrap();
    assert!(status.success());
    let _ = child.wait();

    let session = Session::read_file(&record).unwrap();
    let damage = session
        .damage
        .clone()
        .expect("a killed run's file has no end");
    let beliefs = session
        .messages
        .iter()
        .filter(|m| m.topic == "/plume/belief")
        .count();
    assert!(beliefs >= 3, "{beliefs} steps readable ({damage})");
    // It ends where a step ended (the bridge's outputs for the sniff just completed), not
    // part-way through the readings of the next one.
    let last = session.messages.last().unwrap();
    assert_ne!(last.topic, "/PID/Sensor_reading", "{damage}");
    // Everything readable replays: every recorded command up to the cut is reproduced.
    let commands = session
        .messages
        .iter()
        .filter(|m| m.topic == "/cmd_vel" || m.topic == "/plume/goal")
        .count();
    match replay(&session, None) {
        Err(Error::Damaged(d)) => assert_eq!(d.commands, commands, "{d}"),
        other => panic!("{other:?}"),
    }
}
