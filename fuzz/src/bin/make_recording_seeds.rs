//! Writes the `recording` target's seeds: a short recording made by the bridge itself (an
//! offline search, recorded as `plume-bridge run --record` would), the rosbags bag from
//! `fixtures/sessions/`, and the corruptions outside testers found the reader let through,
//! each of which must now read as damage:
//!
//! - `flipped-bit`: one bit of the first chunk's compressed records flipped;
//! - `record-length-250mb`: the header record's length set to 250 MB;
//! - `chunks-claiming-no-bytes`, `rosbags-chunks-claiming-no-bytes`: every chunk's sizes set to
//!   0 and its CRC (and the data section's) to "not computed";
//! - `cut-mid-chunk`: the file cut in the middle of its third chunk.
//!
//! `cargo run --release --bin make_recording_seeds -- corpus/recording` (from `fuzz/`). The
//! offline search is seeded and its clock simulated, so the output is reproducible byte for
//! byte; the program checks each corruption is reported before writing it.

use std::path::PathBuf;

use plume_bridge::logic::{Bridge, BridgeConfig, resolve_policy};
use plume_bridge::mcap_io::{Session, SessionInfo, Topics};
use plume_bridge::sim::{Faults, RobotOptions, run_offline};
use plume_runtime::case::Preset;

/// The fixed start of the simulated clock (2025-12), ns.
const T0: u64 = 1_765_000_000_000_000_000;

fn recording(dir: &std::path::Path) -> Vec<u8> {
    let config = BridgeConfig::simulated(Preset::IsotropicSmall.into(), "infotaxis", 3);
    let policy = resolve_policy(&config, None).unwrap();
    let mut bridge = Bridge::new(config.clone(), policy, None).unwrap();
    let robot = RobotOptions::for_bridge(&config, 50.0, Faults::default()).unwrap();
    let run = run_offline(&mut bridge, &robot, None, T0, 8.0).unwrap();
    let info = SessionInfo {
        config,
        topics: Topics::default(),
        start_ns: T0,
        recorder: "make_recording_seeds".into(),
    };
    let path = dir.join("recording.mcap");
    run.record(&path, &info, None, None).unwrap();
    std::fs::read(&path).unwrap()
}

/// Where each chunk record starts and ends, from the summary.
fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
    let summary = mcap::Summary::read(bytes).unwrap().expect("a summary");
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let start = c.chunk_start_offset as usize;
            (start, start + c.chunk_length as usize)
        })
        .collect()
}

/// Every chunk claiming 0 bytes, with the CRCs that would tell set to 0 ("not computed").
fn chunks_claiming_no_bytes(bytes: &[u8]) -> Vec<u8> {
    let mut bad = bytes.to_vec();
    for (start, _) in chunks(bytes) {
        // After the opcode, the record length and the start and end times: the uncompressed
        // size, its CRC, the compression name (u32 length, bytes), the compressed size.
        let uncompressed_at = start + 1 + 8 + 16;
        let crc_at = uncompressed_at + 8;
        let name_len = u32::from_le_bytes(bad[crc_at + 4..crc_at + 8].try_into().unwrap());
        let compressed_at = crc_at + 8 + name_len as usize;
        bad[uncompressed_at..uncompressed_at + 8].fill(0);
        bad[crc_at..crc_at + 4].fill(0);
        bad[compressed_at..compressed_at + 8].fill(0);
    }
    // The data-end record's CRC, just before the summary the footer points at.
    let footer = bytes.len() - 8 - 29;
    let summary_start = u64::from_le_bytes(bad[footer + 9..footer + 17].try_into().unwrap());
    let data_end = summary_start as usize - 13;
    assert_eq!(bad[data_end], 0x0F, "a data-end record before the summary");
    bad[data_end + 9..data_end + 13].fill(0);
    bad
}

fn main() {
    let dirs: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    assert!(!dirs.is_empty(), "usage: make_recording_seeds DIR...");
    let scratch = std::env::temp_dir().join(format!("plume-seeds-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let ours = recording(&scratch);
    std::fs::remove_dir_all(&scratch).unwrap();
    let bag = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/sessions/rosbags-gaden-like/rosbags-gaden-like.mcap"),
    )
    .unwrap();
    let spans = chunks(&ours);
    assert!(spans.len() >= 3, "{} chunks", spans.len());

    let mut flipped = ours.clone();
    let (start, end) = spans[0];
    flipped[(start + end) / 2 + 20] ^= 0x10;
    let mut huge = ours.clone();
    // The header record follows the magic: opcode at 8, its u64 length at 9.
    huge[9..17].copy_from_slice(&(250u64 << 20).to_le_bytes());
    let cut = ours[..(spans[2].0 + spans[2].1) / 2].to_vec();

    let whole = [("recording", &ours), ("rosbags-gaden-like", &bag)];
    let damaged = [
        ("flipped-bit", flipped),
        ("record-length-250mb", huge),
        ("chunks-claiming-no-bytes", chunks_claiming_no_bytes(&ours)),
        (
            "rosbags-chunks-claiming-no-bytes",
            chunks_claiming_no_bytes(&bag),
        ),
        ("cut-mid-chunk", cut),
    ];
    for (name, bytes) in whole {
        let s = Session::read(bytes).unwrap();
        assert!(s.damage.is_none(), "{name}: {:?}", s.damage);
    }
    for (name, bytes) in &damaged {
        let s = Session::read(bytes).unwrap();
        assert!(s.damage.is_some(), "{name} reads as whole");
    }
    let seeds = whole
        .iter()
        .map(|&(n, b)| (n, b.as_slice()))
        .chain(damaged.iter().map(|(n, b)| (*n, b.as_slice())));
    for (name, bytes) in seeds {
        plume_fuzz::recording::exercise_recording(bytes);
        for dir in &dirs {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(name), bytes).unwrap();
        }
    }
}
