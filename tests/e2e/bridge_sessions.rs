//! Every recorded session in `fixtures/sessions/` replays through the bridge with the very
//! commands it recorded (fixtures/README.md says where each comes from).

use plume_bridge::logic::End;
use plume_bridge::mcap_io::Session;
use plume_bridge::replay::{ReplayReport, replay};
use plume_runtime::case::Preset;
use plume_tests::fixtures_dir;

fn replayed(name: &str) -> (Session, ReplayReport) {
    let path = fixtures_dir().join("sessions").join(name);
    let session = Session::read_file(&path).unwrap();
    assert!(session.damage.is_none(), "{name}: {:?}", session.damage);
    let report = replay(&session, None).unwrap_or_else(|e| panic!("{name}: {}", e.report()));
    assert!(report.compared, "{name} has no plume metadata");
    assert!(report.commands_compared >= 3, "{name}: {report:?}");
    assert!(
        matches!(report.end, Some(End::Found { .. })),
        "{name}: {:?}",
        report.end
    );
    (session, report)
}

#[test]
fn every_fixture_session_is_covered_here() {
    let mut names: Vec<String> = std::fs::read_dir(fixtures_dir().join("sessions"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "reencoded-isotropic-small.mcap",
            "rosbags-gaden-like",
            "sim-faults-isotropic-small.mcap",
            "sim-isotropic-small.mcap",
            "sim-pose-isotropic-small.mcap",
            "sim-search-windy-detections.mcap",
            "sim-search-windy-rare.mcap",
            "sim-windy-detections.mcap",
            "sim-zoo-network.mcap",
        ]
    );
}

#[test]
fn the_isotropic_simulation_replays_identically() {
    let (session, report) = replayed("sim-isotropic-small.mcap");
    assert_eq!(
        session.info.as_ref().unwrap().config.case.name(),
        "isotropic-small"
    );
    assert_eq!(report.counters.rejected_readings(), 0);
}

#[test]
fn the_simulation_positioned_by_poses_replays_identically() {
    use plume_bridge::logic::PositionSource;
    let (session, report) = replayed("sim-pose-isotropic-small.mcap");
    assert_eq!(
        session.info.as_ref().unwrap().config.position,
        PositionSource::Pose
    );
    assert!(session.messages.iter().any(|m| m.topic == "/pose"));
    assert_eq!(report.counters.pose_rejected, 0);
}

#[test]
fn the_windy_simulation_replays_identically() {
    let (session, report) = replayed("sim-windy-detections.mcap");
    assert_eq!(
        session.info.as_ref().unwrap().config.case.name(),
        "windy-detections"
    );
    assert!(report.steps > 10);
}

#[test]
fn the_value_network_simulation_replays_with_its_attached_policy_file() {
    let (session, _) = replayed("sim-zoo-network.mcap");
    let attached = &session.attachments["policy.plume"];
    let bundled = std::fs::read(fixtures_dir().join("policies/zoo_model_2_1_4-i8.plume")).unwrap();
    assert_eq!(attached, &bundled);
}

/// The bundled windy feature networks run on the robot (issue 14): each session carries the
/// bundled file, and replays its case's search to the source.
#[test]
fn the_bundled_windy_policies_replay_with_their_attached_files() {
    for (session, case, policy) in [
        (
            "sim-search-windy-detections.mcap",
            "windy-detections",
            "search-windy-detections.plume",
        ),
        (
            "sim-search-windy-rare.mcap",
            "windy-rare",
            "search-windy-rare.plume",
        ),
    ] {
        let (recorded, _) = replayed(session);
        assert_eq!(recorded.info.as_ref().unwrap().config.case.name(), case);
        let attached = &recorded.attachments["policy.plume"];
        let bundled = std::fs::read(fixtures_dir().join("policies").join(policy)).unwrap();
        assert_eq!(attached, &bundled, "{session}");
    }
}

#[test]
fn the_faulty_session_replays_with_every_fault_rejected_and_the_stall() {
    let (_, report) = replayed("sim-faults-isotropic-small.mcap");
    let c = report.counters;
    assert!(
        c.non_finite > 0 && c.negative > 0 && c.stamp_backwards > 0 && c.wrong_frame > 0,
        "{c:?}"
    );
    assert!(c.stalls >= 1, "{c:?}");
}

#[test]
fn the_session_re_encoded_by_mcap_ros2_support_replays_like_the_original() {
    let (copy, report) = replayed("reencoded-isotropic-small.mcap");
    let (original, original_report) = replayed("sim-isotropic-small.mcap");
    // An independent writer: its own file layout (zstd chunks), the same messages.
    let dir = fixtures_dir().join("sessions");
    assert_ne!(
        std::fs::read(dir.join("reencoded-isotropic-small.mcap")).unwrap(),
        std::fs::read(dir.join("sim-isotropic-small.mcap")).unwrap()
    );
    assert_eq!(copy.messages.len(), original.messages.len());
    assert_eq!(report.commands_compared, original_report.commands_compared);
    assert_eq!(report.end, original_report.end);
    // mcap-ros2-support decoded every message from the recorded ros2msg schemas and encoded
    // it again: byte for byte what the bridge's CDR writes.
    for (a, b) in copy.messages.iter().zip(&original.messages) {
        assert_eq!(
            (&a.topic, &a.schema, a.log_time),
            (&b.topic, &b.schema, b.log_time)
        );
        assert_eq!(a.payload, b.payload, "{} at {}", a.topic, a.log_time);
    }
}

#[test]
fn a_rosbag2_bag_written_by_rosbags_replays_with_the_parameters_given() {
    use plume_bridge::hits::HitConfig;
    use plume_bridge::logic::BridgeConfig;
    use plume_bridge::mcap_io::Topics;
    use plume_bridge::replay::Fallback;

    // A gaden-like bag from another tool (bridge/peers/make_foreign_bag.py): 600 GasSensor
    // readings at 100 Hz, a third of them metal-oxide in ohms, 99 above 0.1 ppm; /rosout,
    // /tf and a Float64 on the bridge's Float32 topic name, which must all be skipped.
    let path = fixtures_dir().join("sessions/rosbags-gaden-like/rosbags-gaden-like.mcap");
    let session = Session::read_file(&path).unwrap();
    assert!(session.damage.is_none(), "{:?}", session.damage);
    assert!(session.info.is_none());
    let fallback = Fallback {
        config: BridgeConfig {
            hits: HitConfig {
                window_s: 0.2,
                sensor_frame: "pid_link".into(),
                ..HitConfig::default()
            },
            speed_m_s: 10.0,
            ..BridgeConfig::new(Preset::IsotropicSmall.into(), "infotaxis")
        },
        topics: Topics::default(),
        policy_file: None,
    };
    let report = replay(&session, Some(&fallback)).unwrap();
    assert!(!report.compared);
    assert_eq!(report.inputs, 600);
    assert_eq!(report.skipped, 15, "/rosout 3, /tf 6, /odor (Float64) 6");
    let c = report.counters;
    assert_eq!(c.rejected_readings(), 0, "{c:?}");
    assert_eq!(c.accepted + c.ignored, 600, "{c:?}");
    // The readings (position-independent: a bag, not a closed loop) start a search that moves.
    assert!(report.steps >= 5, "{report:?}");
    assert!(report.commands_emitted > 10);
    assert!(report.unused.is_empty(), "{:?}", report.unused);

    // With the wrong sensor every reading is of a kind the search does not use: counted by
    // topic (and warned about by `plume-bridge replay`), not silently nothing.
    let mut wrong = fallback.clone();
    wrong.config.sensor = plume_bridge::logic::SensorInput::Float32;
    let report = replay(&session, Some(&wrong)).unwrap();
    assert_eq!(report.counters.accepted, 0);
    assert_eq!(
        report.unused.get("/PID/Sensor_reading"),
        Some(&600),
        "{:?}",
        report.unused
    );
}
