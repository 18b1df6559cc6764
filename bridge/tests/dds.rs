//! Live DDS: the bridge against the virtual robot (two in-process participants, loopback only),
//! against an independent peer (Cyclone DDS from Python, in its own network namespace), and a
//! check that no DDS traffic leaves loopback.
//!
//! Network safety: every participant here is loopback-only (RustDDS `with_only_networks`
//! 127.0.0.1; Cyclone configured for `lo` without multicast) and runs inside its own network
//! namespace (`unshare --net`; the in-process test re-runs itself in one), so nothing can
//! reach or be reached from another interface or another test. Each is bounded in time and in
//! messages.

mod common;

use common::{in_namespace, python};
use plume_runtime::case::Preset;
use std::process::Command;
use std::time::Duration;

use plume_bridge::logic::{Bridge, BridgeConfig, End, PositionSource, resolve_policy};
use plume_bridge::mcap_io::{Session, Topics};
use plume_bridge::replay::replay;
use plume_bridge::sim::{Faults, RobotOptions, run_closed_loop};

/// Runs the test `name` of this binary again inside a private network namespace (loopback up)
/// and checks that it passed; `true` in that inner run, which does the work.
fn in_private_namespace(name: &str) -> bool {
    if std::env::var_os("PLUME_TEST_IN_NETNS").is_some() {
        return true;
    }
    let exe = std::env::current_exe().unwrap();
    let out = Command::new("timeout")
        .args(["180", "unshare", "--map-root-user", "--net", "sh", "-c"])
        .arg("ip link set lo up && exec \"$0\" --exact \"$1\" --nocapture --test-threads=1")
        .arg(&exe)
        .arg(name)
        .env("PLUME_TEST_IN_NETNS", "1")
        .output()
        .expect("unshare (util-linux; root, or unprivileged user namespaces)");
    let log = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{name} in its namespace:\n{log}");
    assert!(log.contains("1 passed"), "{name} did not run:\n{log}");
    false
}

/// A closed-loop search over DDS: it finds the hidden source, every move reached the robot,
/// and its recording replays with the same commands.
fn live_search(position: PositionSource) {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("live.mcap");
    let config = BridgeConfig {
        position,
        ..BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 3)
    };
    let policy = resolve_policy(&config, None).unwrap();
    let bridge = Bridge::new(config.clone(), policy, None).unwrap();
    let robot = RobotOptions {
        domain: 101,
        ..RobotOptions::for_bridge(&config, 100.0, Faults::default()).unwrap()
    };
    let report = run_closed_loop(
        bridge,
        None,
        robot,
        Topics::default(),
        Some(record.clone()),
        Duration::from_secs(60),
        false,
    )
    .unwrap();
    match &report.bridge.end {
        Some(End::Found { cell, .. }) => assert_eq!(*cell, report.robot.source),
        other => panic!("{other:?} (source at {})", report.robot.source),
    }
    assert_eq!(report.robot.final_cell, Some(report.robot.source));
    assert!(report.bridge.counters.accepted > 0);
    assert_eq!(report.bridge.counters.pose_rejected, 0);
    // Every move the bridge commanded reached the robot, and each was stopped.
    let moves = report.bridge.history.len() as u64;
    assert!(
        report.robot.twists >= 2 * (moves - 1),
        "{} twists for {moves} sniffs",
        report.robot.twists
    );

    let session = Session::read_file(&record).unwrap();
    let replayed = replay(&session, None).unwrap();
    assert_eq!(replayed.end, report.bridge.end);
    assert!(replayed.commands_compared >= 2);
}

#[test]
fn a_live_search_over_loopback_finds_the_source_and_its_recording_replays() {
    if in_private_namespace(
        "a_live_search_over_loopback_finds_the_source_and_its_recording_replays",
    ) {
        live_search(PositionSource::DeadReckoning);
    }
}

#[test]
fn a_live_search_positioned_by_poses_finds_the_source_and_replays() {
    if in_private_namespace("a_live_search_positioned_by_poses_finds_the_source_and_replays") {
        live_search(PositionSource::Pose);
    }
}

#[test]
fn interop_with_a_cyclone_dds_peer_gas_sensor_in_twist_out() {
    let bridge = env!("CARGO_BIN_EXE_plume-bridge");
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("search.state");
    // Both outputs go to the test's own directory: whatever ends the script, nothing is left
    // in the workspace (a failed run once left them at its root).
    let (peer_out, bridge_log) = (dir.path().join("peer.out"), dir.path().join("bridge.out"));
    let out = in_namespace(&format!(
        "timeout 60 {py} bridge/peers/cyclone_peer.py --domain 7 --timeout 40 --max-twists 400 --max-moves 3 --hit-probability 0.1 > {peer_out} &
         peer=$!
         timeout 60 {bridge} run --network loopback --domain 7 --case isotropic-small \
             --window-s 0.2 --speed-m-s 10 --sensor-frame pid_link --max-seconds 45 \
             --state {state} > {bridge_log} 2>&1 &
         node=$!
         status=0; wait $peer || status=$?
         kill -INT $node || true; wait $node || true
         cat {peer_out}; echo ---; cat {bridge_log}
         exit $status",
        py = py.display(),
        state = state.display(),
        peer_out = peer_out.display(),
        bridge_log = bridge_log.display()
    ));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "peer failed\n{stdout}\n{stderr}");
    let (peer, bridge_out) = stdout.split_once("---").unwrap();
    let summary: serde_json::Value = serde_json::from_str(peer.trim()).unwrap();
    assert!(
        summary["nonzero_twists"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    // Cyclone's GasSensor samples decoded and were accepted, none rejected.
    let counters = bridge_out
        .lines()
        .find(|l| l.starts_with("readings:"))
        .unwrap_or_else(|| panic!("{bridge_out}"));
    let accepted: u64 = counters
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(accepted > 0, "{counters}");
    assert!(
        counters.contains("0 non-finite, 0 negative, 0 units"),
        "{counters}"
    );
    // The search was persisted after its updates, atomically (no temporary file left).
    let saved = plume_bridge::logic::SavedState::decode(&std::fs::read(&state).unwrap()).unwrap();
    assert_eq!(saved.belief.len(), 19 * 19);
    assert!(!state.with_extension("tmp").exists());
    // Every twist the peer saw is a one-cell move at 10 m/s along one axis, or a stop.
    for t in summary["twists_list"].as_array().unwrap() {
        let (x, y) = (t[0].as_f64().unwrap(), t[1].as_f64().unwrap());
        assert!(
            (x.abs() + y.abs() == 10.0 && x * y == 0.0) || (x == 0.0 && y == 0.0),
            "{t}"
        );
    }
}

#[test]
fn no_dds_traffic_leaves_loopback() {
    // A namespace with a second interface (a veth pair, with a multicast route, IPv6 off so
    // that only what the programs send is counted): the loopback-only simulation sends
    // nothing on it; a participant on ROS 2's default interfaces does, which shows the check
    // can see traffic.
    let bridge = env!("CARGO_BIN_EXE_plume-bridge");
    let out = in_namespace(&format!(
        "ip link add v0 type veth peer name v1
         sysctl -qw net.ipv6.conf.v0.disable_ipv6=1; sysctl -qw net.ipv6.conf.v1.disable_ipv6=1
         ip addr add 10.9.9.1/24 dev v0; ip link set v0 up; ip link set v1 up
         ip route add 224.0.0.0/4 dev v0
         tx() {{ awk -F'[: ]+' '/v0:/ {{ print $12 }}' /proc/net/dev; }}
         before=$(tx)
         timeout 60 {bridge} sim --case isotropic-small --seed 2 --domain 9 --max-seconds 8 > /dev/null
         after=$(tx)
         timeout 30 {bridge} run --network default --domain 9 --max-seconds 2 --max-inputs 100 > /dev/null 2>&1 || true
         control=$(tx)
         echo $before $after $control"
    ));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let n: Vec<u64> = stdout
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(
        n[1],
        n[0],
        "the loopback-only simulation sent {} packets off loopback",
        n[1] - n[0]
    );
    assert!(
        n[2] > n[1],
        "the control participant sent nothing: the check is blind"
    );
}
