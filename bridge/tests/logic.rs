//! The bridge's state machine without DDS: searches against the offline virtual robot,
//! recordings and their replay, faults, restarts, poses.

use plume_bridge::hits::HitConfig;
use plume_bridge::logic::{
    Bridge, BridgeConfig, End, Input, Output, PositionSource, STOP_RESENDS, SavedState,
    resolve_policy,
};
use plume_bridge::mcap_io::{Session, SessionInfo, Topics};
use plume_bridge::msgs::{
    DiagnosticStatus, GasSensor, Header, Point, Pose, PoseStamped, Time, Twist, units,
};
use plume_bridge::replay::{Fallback, replay, replay_recording};
use plume_bridge::sim::{Faults, Logged, OfflineRun, RobotOptions, run_offline};
use plume_runtime::case::Preset;
use plume_runtime::grid::Cell;

/// An arbitrary epoch time (2025-12) for the simulated clock.
const T0: u64 = 1_765_000_000_000_000_000;
const RATE_HZ: f64 = 100.0;

fn bridge(config: &BridgeConfig, resume: Option<SavedState>) -> Bridge {
    let policy = resolve_policy(config, None).unwrap();
    Bridge::new(config.clone(), policy, resume).unwrap()
}

fn offline(config: &BridgeConfig, faults: Faults, max_s: f64) -> (Bridge, OfflineRun) {
    let mut b = bridge(config, None);
    let robot = RobotOptions::for_bridge(config, RATE_HZ, faults).unwrap();
    let run = run_offline(&mut b, &robot, None, T0, max_s).unwrap();
    (b, run)
}

fn info(config: &BridgeConfig) -> SessionInfo {
    SessionInfo {
        config: config.clone(),
        topics: Topics::default(),
        start_ns: T0,
        recorder: "test".into(),
    }
}

fn statuses(run: &OfflineRun) -> Vec<DiagnosticStatus> {
    run.outputs()
        .filter_map(|e| match &e.output {
            Output::Status(s) => Some(s.clone()),
            _ => None,
        })
        .collect()
}

fn moves(run: &OfflineRun) -> Vec<Twist> {
    run.outputs()
        .filter_map(|e| match &e.output {
            Output::Cmd(t) if !t.is_stop() => Some(*t),
            _ => None,
        })
        .collect()
}

#[test]
fn offline_searches_find_the_hidden_source() {
    let mut steps = Vec::new();
    for seed in 0..6 {
        let c =
            BridgeConfig::simulated(Preset::IsotropicSmall.into(), "space-aware-infotaxis", seed);
        let (b, run) = offline(&c, Faults::default(), 120.0);
        match b.end() {
            Some(End::Found { cell, steps: n }) => {
                assert_eq!(*cell, run.source, "seed {seed}");
                steps.push(*n);
            }
            other => panic!("seed {seed}: {other:?}"),
        }
        // Every move is one axis at the configured speed, and each is followed by a stop.
        for t in moves(&run) {
            let speed = t.linear.x.abs() + t.linear.y.abs();
            assert!(
                (speed - 10.0).abs() < 1e-9 && t.linear.x * t.linear.y == 0.0,
                "{t:?}"
            );
        }
        let belief = b.belief().unwrap();
        assert!(belief.iter().all(|p| p.is_finite() && *p >= 0.0));
        assert_eq!(b.counters().rejected_readings(), 0);
    }
    assert!(steps.iter().all(|&n| n >= 1), "{steps:?}");
}

#[test]
fn recordings_replay_identically_and_a_changed_command_is_a_divergence() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 5);
    let (b, run) = offline(&c, Faults::default(), 120.0);
    let path = dir.path().join("run.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    let session = Session::read_file(&path).unwrap();
    assert!(session.damage.is_none());
    // Every status is recorded as published: on the status topic and on /diagnostics.
    let on = |topic: &str| session.messages.iter().filter(|m| m.topic == topic).count();
    assert!(on("/plume/status") > 0);
    assert_eq!(on("/diagnostics"), on("/plume/status"));
    let report = replay(&session, None).unwrap();
    let commands = run.outputs().filter(|e| e.output.is_command()).count();
    assert_eq!(report.commands_compared, commands);
    assert_eq!(report.end.as_ref(), b.end());
    assert_eq!(report.steps, b.step());

    // The same run with the fourth move reversed: the replay stops there and says so (the
    // index counts the twists on cmd_vel).
    let mut changed = run.clone();
    let mut seen = 0;
    let mut index = None;
    let mut k = 0;
    for l in &mut changed.log {
        if let Logged::Output(e) = l {
            if matches!(e.output, Output::Cmd(_)) {
                k += 1;
            }
            if let Output::Cmd(t) = &mut e.output
                && !t.is_stop()
            {
                seen += 1;
                if seen == 4 {
                    t.linear.x = -t.linear.x;
                    t.linear.y = -t.linear.y;
                    index = Some(k - 1);
                }
            }
        }
    }
    let path = dir.path().join("changed.mcap");
    changed.record(&path, &info(&c), None, None).unwrap();
    // Recorded as it is replayed: the divergence is the verdict, and the recording of what was
    // replayed up to it is written, whole.
    let replayed = dir.path().join("replayed.mcap");
    let err =
        replay_recording(&Session::read_file(&path).unwrap(), None, Some(&replayed)).unwrap_err();
    let up_to = Session::read_file(&replayed).unwrap();
    assert!(up_to.damage.is_none(), "{:?}", up_to.damage);
    assert!(up_to.messages.iter().any(|m| m.topic == "/cmd_vel"));
    let plume_bridge::error::Error::Divergence(divergence) = &err else {
        panic!("{err:?}")
    };
    assert_eq!(Some(divergence.index), index, "{err}");
    assert_eq!(divergence.topic, "/cmd_vel");
    assert!(err.to_string().contains("divergence at command"), "{err}");
}

/// A two-step search is recorded with its configuration and replays with the same decisions;
/// a policy without one-step scores is refused a two-step lookahead.
#[test]
fn a_two_step_search_replays_as_a_two_step_search() {
    let dir = tempfile::tempdir().unwrap();
    let mut differ = 0;
    for seed in 0..4 {
        let one_step =
            BridgeConfig::simulated(Preset::IsotropicSmall.into(), "space-aware-infotaxis", seed);
        let two_step = BridgeConfig {
            two_step: true,
            ..one_step.clone()
        };
        let (b, run) = offline(&two_step, Faults::default(), 120.0);
        assert!(matches!(b.end(), Some(End::Found { .. })), "{:?}", b.end());
        let path = dir.path().join(format!("two-step-{seed}.mcap"));
        run.record(&path, &info(&two_step), None, None).unwrap();
        let report = replay(&Session::read_file(&path).unwrap(), None).unwrap();
        assert_eq!(report.end.as_ref(), b.end());
        assert_eq!(report.steps, b.step());
        let (_, other) = offline(&one_step, Faults::default(), 120.0);
        differ += usize::from(moves(&run) != moves(&other));
    }
    // The one-step policy decides otherwise somewhere along some of the same searches.
    assert!(differ > 0);
    let greedy = BridgeConfig {
        two_step: true,
        ..BridgeConfig::simulated(Preset::IsotropicSmall.into(), "greedy", 0)
    };
    let err = resolve_policy(&greedy, None).unwrap_err();
    assert!(
        err.report().to_string().contains("no two-step lookahead"),
        "{}",
        err.report()
    );
}

#[test]
fn a_flipped_bit_or_a_corrupt_length_in_a_recording_is_damage_not_a_replay() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 2);
    let (_, run) = offline(&c, Faults::default(), 120.0);
    let path = dir.path().join("run.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let whole = Session::read(&bytes).unwrap();
    assert!(whole.damage.is_none(), "{:?}", whole.damage);
    // Any flipped bit in the data section (the first half of the file is all data) is caught
    // by its CRC: the recording is reported damaged, never replayed as if whole.
    for at in (8..bytes.len() / 2).step_by(97) {
        let mut bad = bytes.clone();
        bad[at] ^= 0x10;
        let damaged = match Session::read(&bad) {
            Err(_) => true,
            Ok(s) => s.damage.is_some() || replay(&s, None).is_err(),
        };
        assert!(
            damaged,
            "a flipped bit at byte {at} of {} went unnoticed",
            bytes.len()
        );
    }
    // A record whose length says 250 MB in a file of a few hundred KB: damage, no allocation.
    let mut huge = bytes.clone();
    // The first record after the magic is the header: opcode at 8, its u64 length at 9.
    huge[9..17].copy_from_slice(&(250u64 << 20).to_le_bytes());
    let s = Session::read(&huge).unwrap();
    let damage = s.damage.unwrap_or_default();
    assert!(
        damage.contains("claims") || damage.contains("unreadable"),
        "{damage}"
    );
}

#[test]
fn truncated_recordings_replay_what_is_readable_then_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 1);
    let (_, run) = offline(&c, Faults::default(), 120.0);
    let path = dir.path().join("run.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut cuts: Vec<usize> = (0..40).map(|i| bytes.len() * i / 40).collect();
    cuts.extend([0, 7, 8, 9, bytes.len() - 1]);
    for cut in cuts {
        let result = Session::read(&bytes[..cut]).and_then(|s| replay(&s, None).map(|_| s));
        let err = match result {
            Ok(_) => panic!("a file cut at {cut} of {} replayed as whole", bytes.len()),
            Err(e) => e.report().to_string(),
        };
        assert!(
            err.contains("not an MCAP file")
                || err.contains("damaged")
                || err.contains("plume.session")
                || err.contains("unreadable"),
            "cut {cut}: {err}"
        );
    }
    // A damaged middle (flipped bytes) is also an error, never a panic.
    // (A flipped log time once made the heartbeat catch up one period at a time, forever.)
    for at in (8..bytes.len()).step_by(bytes.len() / 400) {
        let mut bad = bytes.clone();
        bad[at] ^= 0xA5;
        if let Ok(s) = Session::read(&bad) {
            let _ = replay(&s, None);
        }
    }
}

/// The chunks of a finished recording, from its summary (the `mcap` crate's indexed reading,
/// not the bridge's linear reader): for each, where its record ends in the file and how many
/// messages its message indexes list.
fn chunk_ends(bytes: &[u8]) -> Vec<(usize, usize)> {
    let summary = mcap::Summary::read(bytes).unwrap().expect("a summary");
    summary
        .chunk_indexes
        .iter()
        .map(|index| {
            let listed: usize = summary
                .read_message_indexes(bytes, index)
                .unwrap()
                .values()
                .map(Vec::len)
                .sum();
            let end = (index.chunk_start_offset + index.chunk_length) as usize;
            (end, listed)
        })
        .collect()
}

#[test]
fn a_recording_is_chunked_by_step_and_any_cut_reads_up_to_its_last_whole_step() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 1);
    let (b, run) = offline(&c, Faults::default(), 120.0);
    let path = dir.path().join("run.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let whole = Session::read(&bytes).unwrap();
    assert!(whole.damage.is_none(), "{:?}", whole.damage);

    // Indexed: every message is in a chunk its message indexes list, and a chunk closes at
    // every step (one per belief published, plus the one the search ends in).
    let chunks = chunk_ends(&bytes);
    let listed: usize = chunks.iter().map(|&(_, n)| n).sum();
    assert_eq!(listed, whole.messages.len());
    let sniffs = run
        .outputs()
        .filter(|e| matches!(e.output, Output::Belief(_)))
        .count();
    assert!(b.step() >= 3, "{} steps", b.step());
    assert_eq!(chunks.len(), sniffs + 1, "{chunks:?}");

    // A crash leaves a prefix of the file (the writer only appends, a chunk in one piece). At
    // any cut, the messages of every whole chunk before it are read, exactly and in order,
    // nothing of the chunk it cuts, and the rest is reported as damage; the readable part
    // replays without a divergence.
    let data_end = chunks.last().unwrap().0;
    let mut cuts: Vec<usize> = (8..data_end).step_by(53).collect();
    for &(end, _) in &chunks {
        cuts.extend([end - 1, end, end + 1]);
    }
    for cut in cuts {
        let s = Session::read(&bytes[..cut]).unwrap();
        let expected: usize = chunks
            .iter()
            .take_while(|&&(end, _)| end <= cut)
            .map(|&(_, n)| n)
            .sum();
        assert_eq!(s.messages.len(), expected, "cut at {cut}");
        assert!(s.damage.is_some(), "cut at {cut}");
        for (m, w) in s.messages.iter().zip(&whole.messages) {
            assert_eq!(
                (&m.topic, m.log_time, &m.payload),
                (&w.topic, w.log_time, &w.payload)
            );
        }
        if s.info.is_some() {
            match replay(&s, None) {
                Err(plume_bridge::error::Error::Damaged(d)) => {
                    let recorded = s
                        .messages
                        .iter()
                        .filter(|m| m.topic == "/cmd_vel" || m.topic == "/plume/goal")
                        .count();
                    assert_eq!(d.commands, recorded, "cut at {cut}");
                }
                other => panic!("cut at {cut}: {other:?}"),
            }
        }
    }
}

/// `bytes` with every chunk claiming 0 bytes (its compressed and uncompressed sizes set to 0,
/// the records left in place as padding, which the format allows); with `defeat_crcs`, the
/// chunk and data-section CRCs zeroed too (0 means "not computed", as in a file written
/// without them), so that only the counts can tell. The `mcap` crate reads such a chunk as an
/// empty one.
fn chunks_claiming_no_bytes(bytes: &[u8], defeat_crcs: bool) -> Vec<u8> {
    let summary = mcap::Summary::read(bytes).unwrap().expect("a summary");
    let mut bad = bytes.to_vec();
    for index in &summary.chunk_indexes {
        // opcode, record length, start and end times, uncompressed size: then the CRC, the
        // compression name (u32 length, bytes) and the compressed size.
        let crc_at = index.chunk_start_offset as usize + 1 + 8 + 8 + 8 + 8;
        let name_len = u32::from_le_bytes(bad[crc_at + 4..crc_at + 8].try_into().unwrap());
        let size_at = crc_at + 8 + name_len as usize;
        let uncompressed_at = crc_at - 8;
        bad[size_at..size_at + 8].copy_from_slice(&0u64.to_le_bytes());
        bad[uncompressed_at..uncompressed_at + 8].copy_from_slice(&0u64.to_le_bytes());
        if defeat_crcs {
            bad[crc_at..crc_at + 4].copy_from_slice(&[0; 4]);
        }
    }
    if defeat_crcs {
        // The data-end record (opcode 0x0F, length 4, CRC) ends the data section, where the
        // footer (29 bytes before the closing magic) says the summary starts.
        let footer = bytes.len() - 8 - 29;
        let summary_start = u64::from_le_bytes(bad[footer + 9..footer + 17].try_into().unwrap());
        let data_end = summary_start as usize - 13;
        assert_eq!(bad[data_end], 0x0F);
        bad[data_end + 9..data_end + 13].copy_from_slice(&[0; 4]);
    }
    bad
}

#[test]
fn a_chunk_claiming_no_bytes_is_damage_not_an_empty_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 2);
    let (_, run) = offline(&c, Faults::default(), 120.0);
    let path = dir.path().join("run.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    let ours = std::fs::read(&path).unwrap();
    // A foreign bag too: rosbags' zstd chunks, 600 GasSensor readings among other messages.
    let bag = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/sessions/rosbags-gaden-like/rosbags-gaden-like.mcap"),
    )
    .unwrap();
    for (name, bytes) in [("a plume recording", &ours), ("the rosbags bag", &bag)] {
        let whole = Session::read(bytes).unwrap();
        assert!(whole.damage.is_none(), "{name}: {:?}", whole.damage);
        assert!(!whole.messages.is_empty());
        for defeat_crcs in [false, true] {
            let bad = chunks_claiming_no_bytes(bytes, defeat_crcs);
            let s = Session::read(&bad).unwrap();
            let damage = s.damage.unwrap_or_else(|| {
                panic!(
                    "{name} (CRCs defeated: {defeat_crcs}): read {} of {} messages, no damage",
                    s.messages.len(),
                    whole.messages.len()
                )
            });
            assert!(s.messages.is_empty(), "{name}: {damage}");
        }
    }
}

#[test]
fn faulty_readings_are_rejected_counted_and_a_dropout_stops_the_robot() {
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 6);
    let all = Faults::parse("all").unwrap();
    let (b, run) = offline(&c, all, 120.0);
    let counters = *b.counters();
    assert!(counters.non_finite > 0, "{counters:?}");
    assert!(counters.negative > 0, "{counters:?}");
    assert!(counters.stamp_backwards > 0, "{counters:?}");
    assert!(counters.wrong_frame > 0, "{counters:?}");
    assert!(counters.stalls >= 1, "{counters:?}");
    assert!(
        matches!(b.end(), Some(End::Found { cell, .. }) if *cell == run.source),
        "{:?}",
        b.end()
    );
    assert!(b.belief().unwrap().iter().all(|p| p.is_finite()));

    // The stall: a stop command and a WARN status "stalled", then data back and a status
    // saying so; no move is commanded while stalled.
    let mut stalled_at = None;
    let mut resumed = false;
    for l in &run.log {
        let Logged::Output(e) = l else { continue };
        match &e.output {
            Output::Status(s) if s.get("state") == Some("stalled") && stalled_at.is_none() => {
                assert_eq!(s.level, DiagnosticStatus::WARN);
                stalled_at = Some(e.time_ns);
            }
            Output::Status(s) if stalled_at.is_some() && s.message.contains("sensor data back") => {
                resumed = true;
                break;
            }
            Output::Cmd(t) if stalled_at.is_some() => {
                assert!(t.is_stop() || resumed, "a move while stalled: {t:?}");
            }
            _ => {}
        }
    }
    assert!(stalled_at.is_some() && resumed);
    // Same faults without the dropout: no stall.
    let (b, _) = offline(
        &c,
        Faults {
            dropout: false,
            ..all
        },
        120.0,
    );
    assert_eq!(b.counters().stalls, 0);
}

#[test]
fn a_saved_search_resumes_where_it_stopped() {
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 5);
    let (mut first, run) = offline(&c, Faults::default(), 1.2);
    assert!(
        first.end().is_none() && first.step() >= 2,
        "step {}",
        first.step()
    );
    let saved = first.take_saved_state().expect("state after the steps");
    assert!(first.take_saved_state().is_none(), "taken once per change");
    let bytes = saved.encode().unwrap();
    let restored = SavedState::decode(&bytes).unwrap();
    assert_eq!(restored, saved);

    let mut second = bridge(&c, Some(restored.clone()));
    assert_eq!(second.step(), saved.step);
    // The same belief (renormalised once on restore: equal to rounding).
    for (a, b) in second.belief().unwrap().iter().zip(&saved.belief) {
        assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300), "{a} vs {b}");
    }
    let robot = RobotOptions::for_bridge(&c, RATE_HZ, Faults::default()).unwrap();
    let cont = run_offline(
        &mut second,
        &robot,
        Some(saved.agent),
        T0 + 10_000_000_000,
        120.0,
    )
    .unwrap();
    // It moves on only once the sensor is heard from: at the first reading if the state
    // already holds the last cell's sniff, after a window there otherwise.
    let first_move = cont
        .outputs()
        .find(|e| matches!(&e.output, Output::Cmd(t) if !t.is_stop()))
        .map(|e| e.time_ns)
        .unwrap();
    let first_reading = T0 + 10_000_000_000 + 10_000_000;
    if saved.sniff_pending {
        assert!(first_move >= first_reading + 200_000_000, "{first_move}");
    } else {
        assert_eq!(first_move, first_reading);
    }
    assert!(matches!(second.end(), Some(End::Found { cell, .. }) if *cell == run.source));
    assert!(second.step() > saved.step);

    // A recording of the continued run carries the state and replays identically.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("resumed.mcap");
    let mut i = info(&c);
    i.start_ns = T0 + 10_000_000_000;
    cont.record(&path, &i, None, Some(&bytes)).unwrap();
    let report = replay(&Session::read_file(&path).unwrap(), None).unwrap();
    assert!(report.commands_compared > 0);

    // Bad saved states are refused with a reason, never used.
    assert!(SavedState::decode(b"garbage").is_err());
    assert!(SavedState::decode(&bytes[..bytes.len() / 2]).is_err());
    let mut late = restored.clone();
    late.step = u32::MAX;
    let policy = resolve_policy(&c, None).unwrap();
    let err = Bridge::new(c.clone(), policy, Some(late)).err().unwrap();
    assert!(
        err.report().to_string().contains("past the case's Tmax"),
        "{}",
        err.report()
    );
    let mut nan = restored.clone();
    nan.belief[3] = f64::NAN;
    let policy = resolve_policy(&c, None).unwrap();
    let err = Bridge::new(c.clone(), policy, Some(nan)).err().unwrap();
    assert!(
        err.report().to_string().contains("invalid"),
        "{}",
        err.report()
    );
    let other = BridgeConfig::simulated(Preset::WindyDetections.into(), "infotaxis", 0);
    let policy = resolve_policy(&other, None).unwrap();
    let err = Bridge::new(other, policy, Some(restored)).err().unwrap();
    assert!(
        err.report().to_string().contains("another case"),
        "{}",
        err.report()
    );
}

#[test]
fn an_impossible_observation_is_reported_and_the_search_goes_on() {
    // A belief certain that the source is at (9, 10), next to the robot; the source is not
    // there, so the robot reaches (9, 10) and reads nothing like a source.
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "greedy", 5);
    let mut belief = vec![0.0; 19 * 19];
    belief[9 * 19 + 10] = 1.0;
    let saved = SavedState {
        case: plume_runtime::file::CaseSpec::of(
            &plume_runtime::case::Preset::IsotropicSmall.case(),
        ),
        policy: "greedy".into(),
        step: 3,
        agent: Cell::new(9, 9),
        sniff_pending: false,
        belief_cell: Cell::new(9, 9),
        belief,
        total_hits: 0,
        counters: Default::default(),
        end: None,
    };
    let mut b = bridge(&c, Some(saved));
    let robot = RobotOptions::for_bridge(&c, RATE_HZ, Faults::default()).unwrap();
    assert_ne!(robot_source(&robot), Cell::new(9, 10));
    let run = run_offline(&mut b, &robot, Some(Cell::new(9, 9)), T0, 120.0).unwrap();
    assert_eq!(b.counters().impossible, 1);
    let warned = statuses(&run)
        .into_iter()
        .any(|s| s.level == DiagnosticStatus::WARN && s.message.contains("impossible"));
    assert!(warned);
    assert!(matches!(b.end(), Some(End::Found { .. })), "{:?}", b.end());
    assert!(b.belief().unwrap().iter().all(|p| p.is_finite()));
}

fn robot_source(robot: &RobotOptions) -> Cell {
    plume_bridge::sim::draw_source(&robot.case, robot.seed).unwrap()
}

fn reading(t_ns: u64, ppm: f64) -> Input {
    Input::Gas(GasSensor {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "pid_link".into(),
        },
        raw: ppm,
        raw_units: units::PPM,
        ..Default::default()
    })
}

fn pose(t_ns: u64, x: f64, y: f64, frame: &str) -> Input {
    Input::Pose(PoseStamped {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: frame.into(),
        },
        pose: Pose {
            position: Point { x, y, z: 0.0 },
            ..Default::default()
        },
    })
}

#[test]
fn with_poses_the_robot_sniffs_only_once_it_has_arrived() {
    let c = BridgeConfig {
        position: PositionSource::Pose,
        ..BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0)
    };
    let mut b = bridge(&c, None);
    let ms = 1_000_000;
    let mut t = T0;
    let mut out = b.start(t);
    // No pose yet: readings are not used.
    out.extend(b.handle(t + ms, reading(t + ms, 1.0)));
    assert_eq!(b.counters().accepted, 0);
    // Poses in another frame or off the grid are rejected.
    out.extend(b.handle(t + 2 * ms, pose(t + 2 * ms, 9.0, 9.0, "odom")));
    out.extend(b.handle(t + 3 * ms, pose(t + 3 * ms, -5.0, 9.0, "map")));
    assert_eq!(b.counters().pose_rejected, 2);
    out.extend(b.handle(t + 4 * ms, pose(t + 4 * ms, 9.1, 8.9, "map")));
    // One window of readings with hits: b0 and a first move.
    for k in 0..25u64 {
        t = T0 + 5 * ms + k * 10 * ms;
        out.extend(b.handle(t, reading(t, if k % 4 == 0 { 1.0 } else { 0.0 })));
    }
    let target = out.iter().find_map(|e| match &e.output {
        Output::Goal(g) => Some(g.pose.position),
        _ => None,
    });
    let target = target.expect("a goal after the first window");
    assert_eq!(b.step(), 0);
    // Until the pose reaches the goal's cell, readings are ignored and no step is counted.
    let ignored = b.counters().ignored;
    t += 10 * ms;
    b.handle(t, pose(t, 9.0, 9.0, "map"));
    b.handle(t + ms, reading(t + ms, 0.0));
    assert_eq!(b.counters().ignored, ignored + 1);
    assert_eq!(b.step(), 0);
    let arrived = b.handle(
        t + 2 * ms,
        pose(t + 2 * ms, target.x + 0.2, target.y, "map"),
    );
    assert!(
        arrived
            .iter()
            .any(|e| matches!(&e.output, Output::Cmd(t) if t.is_stop()))
    );
    assert_eq!(b.step(), 1);
}

#[test]
fn a_recording_from_another_tool_replays_with_the_parameters_given() {
    // Only sensor readings, on the gaden topic, no plume metadata: what a rosbag of a real
    // robot holds.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 5);
    let (_, run) = offline(&c, Faults::default(), 120.0);
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .create(file)
            .unwrap();
        use plume_bridge::msgs::RosMessage;
        let schema = w
            .add_schema(
                &GasSensor::schema_name(),
                "ros2msg",
                GasSensor::definition().as_bytes(),
            )
            .unwrap();
        let channel = w
            .add_channel(schema, "/PID/Sensor_reading", "cdr", &Default::default())
            .unwrap();
        // A camera a real robot records too: its payloads are counted, not kept.
        let image_schema = w
            .add_schema("sensor_msgs/msg/Image", "ros2msg", b"uint8[] data\n")
            .unwrap();
        let camera = w
            .add_channel(image_schema, "/camera/image", "cdr", &Default::default())
            .unwrap();
        for k in 0..3u32 {
            let header = mcap::records::MessageHeader {
                channel_id: camera,
                sequence: k,
                log_time: T0 + u64::from(k),
                publish_time: T0,
            };
            w.write_to_known_channel(&header, &vec![0u8; 1 << 20])
                .unwrap();
        }
        for (i, l) in run.log.iter().enumerate() {
            if let Logged::Input(t, Input::Gas(g)) = l {
                let header = mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: i as u32,
                    log_time: *t,
                    publish_time: *t,
                };
                w.write_to_known_channel(&header, &plume_bridge::msgs::encode(g).unwrap())
                    .unwrap();
            }
        }
        w.finish().unwrap();
    }
    let session = Session::read_file(&path).unwrap();
    assert!(session.info.is_none());
    assert_eq!(session.dropped, 3);
    assert!(session.messages.iter().all(|m| m.topic != "/camera/image"));
    let err = replay(&session, None).unwrap_err();
    assert!(err.to_string().contains("no plume.session"), "{err}");
    let fallback = Fallback {
        config: c.clone(),
        topics: Topics::default(),
        policy_file: None,
    };
    let report = replay(&session, Some(&fallback)).unwrap();
    assert!(!report.compared);
    // Fed the same readings at the same times, the search is the same one.
    let expected = run.outputs().filter(|e| e.output.is_command()).count();
    assert_eq!(
        report.end.as_ref().map(|e| e.to_string()),
        Some(format!(
            "source found at {} after {} steps",
            run.source, report.steps
        ))
    );
    assert!(report.outputs >= expected);
}

#[test]
fn moves_are_re_sent_every_period_and_stops_a_bounded_number_of_times() {
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 5);
    let (b, run) = offline(&c, Faults::default(), 120.0);
    assert!(matches!(b.end(), Some(End::Found { .. })));
    let cmds: Vec<(u64, Twist)> = run
        .outputs()
        .filter_map(|e| match &e.output {
            Output::Cmd(t) => Some((e.time_ns, *t)),
            _ => None,
        })
        .collect();
    let period = (c.command_period_s * 1e9) as u64;
    let mut stops_in_a_row = 0;
    for pair in cmds.windows(2) {
        let ((t0, a), (t1, b)) = (pair[0], pair[1]);
        if !a.is_stop() {
            // A move is re-sent (or ended) within a period.
            assert!(t1 - t0 <= period, "{} ns after a move twist", t1 - t0);
        }
        stops_in_a_row = if a.is_stop() && b.is_stop() {
            stops_in_a_row + 1
        } else {
            0
        };
        assert!(
            stops_in_a_row <= STOP_RESENDS,
            "{stops_in_a_row} stops re-sent"
        );
    }
    assert!(
        cmds.last().unwrap().1.is_stop(),
        "the last command is the final stop"
    );
}

#[test]
fn a_run_halted_before_its_end_replays_with_exactly_its_halt_commands() {
    let dir = tempfile::tempdir().unwrap();
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 5);
    let (mut b, mut run) = offline(&c, Faults::default(), 1.0);
    assert!(b.end().is_none());
    // What the node does when a bound stops it: the bridge's halt commands, recorded last.
    let halt = b.halt();
    assert!(matches!(halt.as_slice(), [e] if matches!(&e.output, Output::Cmd(t) if t.is_stop())));
    run.log.extend(halt.iter().cloned().map(Logged::Output));
    let path = dir.path().join("halted.mcap");
    run.record(&path, &info(&c), None, None).unwrap();
    assert!(replay(&Session::read_file(&path).unwrap(), None).is_ok());
    // One stop more than the halt: a divergence, not tolerated.
    run.log.extend(halt.into_iter().map(Logged::Output));
    run.record(&path, &info(&c), None, None).unwrap();
    let err = replay(&Session::read_file(&path).unwrap(), None).unwrap_err();
    assert!(err.to_string().contains("replayed nothing more"), "{err}");
}

#[test]
fn one_spike_never_ends_a_search_and_an_implausible_reading_is_rejected() {
    let ms = 1_000_000;
    // A 0.2 s window at the start: clean air, one reading of 1e30 ppm (no concentration) and
    // one of 500 ppm (above found_ppm: a spike) among 20.
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0);
    assert!(c.hits.found_ppm < 500.0);
    let mut b = bridge(&c, None);
    b.start(T0);
    for k in 0..20u64 {
        let t = T0 + (1 + k) * 10 * ms;
        let ppm = match k {
            3 => 1e30,
            7 => 500.0,
            _ => 0.0,
        };
        b.handle(t, reading(t, ppm));
    }
    b.advance(T0 + 1000 * ms);
    assert_eq!(b.counters().implausible, 1);
    assert_eq!(b.counters().accepted, 19);
    assert!(b.end().is_none(), "{:?}", b.end());
    // The spike was one hit, the first detection: the search started and the robot moved.
    assert_eq!(b.history().len(), 1);
    assert!(b.step() >= 1);

    // One reading per sniff (window_s = 0): a reading at the source's level keeps the window
    // open; three of them are the source.
    let mut c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0);
    c.hits.window_s = 0.0;
    let mut b = bridge(&c, None);
    b.start(T0);
    for k in 1..=2u64 {
        b.handle(T0 + k * ms, reading(T0 + k * ms, 500.0));
        assert!(b.end().is_none(), "after {k} readings: {:?}", b.end());
    }
    b.handle(T0 + 3 * ms, reading(T0 + 3 * ms, 500.0));
    assert!(matches!(b.end(), Some(End::Found { .. })), "{:?}", b.end());

    // A spike followed by clean air closes as hits once the readings no longer say "source".
    let mut b = bridge(&c, None);
    b.start(T0);
    for (k, ppm) in [(1u64, 500.0), (2, 0.0), (3, 0.0)] {
        b.handle(T0 + k * ms, reading(T0 + k * ms, ppm));
    }
    assert!(b.end().is_none(), "{:?}", b.end());
    assert_eq!(b.history().len(), 1, "one sniff of three readings");
}

#[test]
fn a_sensor_clock_reset_is_followed_after_a_run_of_past_stamps() {
    let c = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0);
    let mut b = bridge(&c, None);
    let ms = 1_000_000;
    b.start(T0);
    // One reading stamped an hour ahead (a driver glitch), then the sensor's real clock.
    let hour = 3_600_000 * ms;
    b.handle(T0 + ms, reading(T0 + hour, 0.0));
    for k in 0..60u64 {
        let t = T0 + (2 + k) * ms;
        b.handle(t, reading(t, 0.0));
    }
    let c = b.counters();
    assert_eq!(c.stamp_backwards, 50, "{c:?}");
    assert_eq!(c.accepted, 1 + 10, "{c:?}");
}

#[test]
fn odometry_places_the_robot_and_poses_are_then_not_used() {
    let c = BridgeConfig {
        position: PositionSource::Odometry,
        map_frame: "odom".into(),
        ..BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 0)
    };
    let mut b = bridge(&c, None);
    let ms = 1_000_000;
    b.start(T0);
    // A PoseStamped is not the configured source: ignored, not counted as rejected.
    b.handle(T0 + ms, pose(T0 + ms, 3.0, 3.0, "odom"));
    assert_eq!(b.counters().pose_rejected, 0);
    b.handle(T0 + 2 * ms, reading(T0 + 2 * ms, 1.0));
    assert_eq!(b.counters().accepted, 0, "no position yet");
    let mut odom = plume_bridge::msgs::Odometry::default();
    odom.header.frame_id = "odom".into();
    odom.header.stamp = Time::from_nanos(T0 + 3 * ms);
    odom.pose.pose.position = Point {
        x: 9.0,
        y: 9.0,
        z: 0.0,
    };
    b.handle(T0 + 3 * ms, Input::Odometry(Box::new(odom)));
    b.handle(T0 + 4 * ms, reading(T0 + 4 * ms, 1.0));
    assert_eq!(b.counters().accepted, 1);
}

#[test]
fn a_recorded_configuration_missing_newer_fields_takes_their_defaults() {
    let c: BridgeConfig =
        serde_json::from_str(r#"{"case": "windy-detections", "hits": {"window_s": 0.5}}"#).unwrap();
    assert_eq!(c.case.name(), "windy-detections");
    assert_eq!(c.hits.window_s, 0.5);
    assert_eq!(c.hits.threshold_ppm, HitConfig::default().threshold_ppm);
    assert_eq!(c.command_period_s, BridgeConfig::default().command_period_s);
    assert!(c.validate().is_ok());
}
