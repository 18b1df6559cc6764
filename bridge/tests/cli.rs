//! The `plume-bridge` command line on bad input: every refusal is a clear message and a
//! non-zero exit, and nothing is lost. None of these start a DDS participant.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plume-bridge"))
        .args(args)
        .current_dir(workspace())
        .output()
        .unwrap()
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fails_with(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "succeeded: {stderr}");
    assert!(stderr.contains(needle), "expected {needle:?} in: {stderr}");
}

const SESSION: &str = "fixtures/sessions/sim-isotropic-small.mcap";

#[test]
fn replay_of_a_fixture_succeeds_and_reports_json() {
    let out = bridge(&["replay", SESSION, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["compared"], true);
    assert!(report["commands_compared"].as_u64().unwrap() > 0);
    assert!(report["speed_x_real_time"].as_f64().unwrap() > 1.0);
    assert!(report["end"].as_str().unwrap().starts_with("source found"));
}

#[test]
fn replay_of_a_truncated_file_says_so_after_replaying_it() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(workspace().join(SESSION)).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = bridge(&["replay", cut.to_str().unwrap()]);
    fails_with(&out, "recording damaged");
    fails_with(&out, "without divergence");
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file at all").unwrap();
    fails_with(
        &bridge(&["replay", garbage.to_str().unwrap()]),
        "not an MCAP file",
    );
    fails_with(
        &bridge(&["replay", "/nonexistent.mcap"]),
        "reading /nonexistent.mcap",
    );
}

#[test]
fn replay_takes_a_bag_directory_and_says_what_it_did_not_use() {
    // A rosbag2 directory (metadata.yaml beside its .mcap), replayed with the wrong sensor.
    let bag = "fixtures/sessions/rosbags-gaden-like";
    let out = bridge(&["replay", bag, "--sensor", "float32", "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("600 inputs on /PID/Sensor_reading are of a kind this search does not use"),
        "{stderr}"
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["unused"]["/PID/Sensor_reading"], 600);
    assert_eq!(report["counters"]["accepted"], 0);
    // A recording with plume's metadata says that it runs with its own parameters.
    let out = bridge(&["replay", SESSION, "--case", "windy-rare"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("replaying with the recording's own parameters (case isotropic-small"),
        "{stderr}"
    );
}

#[test]
fn a_foreign_bags_replayed_commands_are_listed_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let out_file = dir.path().join("replayed.mcap");
    let bag = "fixtures/sessions/rosbags-gaden-like";
    let out = bridge(&[
        "replay",
        bag,
        "--json",
        "--record",
        out_file.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Every command the search emitted, with its time, topic and numbers.
    let commands = report["commands"].as_array().unwrap();
    assert_eq!(
        commands.len() as u64,
        report["commands_emitted"].as_u64().unwrap()
    );
    assert!(!commands.is_empty());
    let mut last = 0;
    for c in commands {
        let t = c["time_ns"].as_u64().unwrap();
        assert!(t >= last, "{c}");
        last = t;
        match c["topic"].as_str().unwrap() {
            "/cmd_vel" => assert!(c["twist"]["linear"][1].is_f64(), "{c}"),
            "/plume/goal" => assert!(c["goal"]["frame"].is_string(), "{c}"),
            other => panic!("{other}"),
        }
    }
    // The recording of the replay is a plume recording: it replays with its own parameters
    // and reproduces every one of those commands.
    let again = bridge(&["replay", out_file.to_str().unwrap(), "--json"]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    let replayed: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(replayed["compared"], true);
    assert_eq!(replayed["commands_compared"], report["commands_emitted"]);
    assert_eq!(replayed["inputs"], report["inputs"]);
    assert_eq!(replayed["commands"], report["commands"]);
    // A replay that fails outright (here: nothing to replay it with) writes nothing.
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file at all").unwrap();
    let none = dir.path().join("none.mcap");
    fails_with(
        &bridge(&[
            "replay",
            garbage.to_str().unwrap(),
            "--record",
            none.to_str().unwrap(),
        ]),
        "not an MCAP file",
    );
    assert!(!none.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        2,
        "a temporary file was left"
    );
}

#[test]
fn a_corrupt_state_file_is_refused_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("search.state");
    std::fs::write(&state, b"PLUMEST3 and then garbage").unwrap();
    let out = bridge(&[
        "run",
        "--network",
        "loopback",
        "--state",
        state.to_str().unwrap(),
        "--resume",
    ]);
    fails_with(&out, "corrupt plume-bridge state file");
    assert_eq!(std::fs::read(&state).unwrap(), b"PLUMEST3 and then garbage");
    // Without --resume an existing state is not overwritten either.
    let out = bridge(&[
        "run",
        "--network",
        "loopback",
        "--state",
        state.to_str().unwrap(),
    ]);
    fails_with(&out, "pass --resume");
    assert_eq!(std::fs::read(&state).unwrap(), b"PLUMEST3 and then garbage");
    // A state of the previous format is refused as such, and kept.
    std::fs::write(&state, b"PLUMEST2 of an older bridge").unwrap();
    let out = bridge(&[
        "run",
        "--network",
        "loopback",
        "--state",
        state.to_str().unwrap(),
        "--resume",
    ]);
    fails_with(&out, "older plume-bridge (format 2");
    assert_eq!(
        std::fs::read(&state).unwrap(),
        b"PLUMEST2 of an older bridge"
    );
}

#[test]
fn a_state_file_in_use_or_unwritable_is_refused_before_the_robot_moves() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("search.state");
    // Another bridge holds the search (this test, standing in for it).
    let held = plume_bridge::logic::StateFile::hold(&state).unwrap();
    // Bounded anyway (loopback, 2 s) should a check fail and the node start.
    let run = |state: &std::path::Path| {
        bridge(&[
            "run",
            "--network",
            "loopback",
            "--max-seconds",
            "2",
            "--state",
            state.to_str().unwrap(),
        ])
    };
    fails_with(
        &run(&state),
        &format!(
            "in use by another plume-bridge (PID {})",
            std::process::id()
        ),
    );
    drop(held);
    // A state path whose directory does not exist: refused at start, not at the first save.
    let nowhere = dir.path().join("missing").join("search.state");
    fails_with(&run(&nowhere), "cannot be written here");
    assert!(!nowhere.parent().unwrap().exists());
}

#[test]
fn bad_parameters_are_refused_before_anything_starts() {
    fails_with(&bridge(&["sim", "--window-s=-1"]), "sniff window");
    fails_with(
        &bridge(&["sim", "--found-ppm", "0.01"]),
        "must exceed the hit threshold",
    );
    fails_with(&bridge(&["sim", "--cell-size-m", "0"]), "cell size");
    fails_with(&bridge(&["sim", "--case", "nowhere"]), "unknown case");
    fails_with(&bridge(&["sim", "--policy", "oracle"]), "unknown policy");
    fails_with(&bridge(&["sim", "--faults", "gremlins"]), "unknown fault");
    fails_with(
        &bridge(&[
            "run",
            "--case",
            "windy-detections",
            "--policy-file",
            "fixtures/policies/zoo_model_2_1_4-i8.plume",
        ]),
        "another case",
    );
}
