//! `plume-bridge bench`: the bridge's own cost, as figures (not timed tests).
//!
//! - **Latency from sensor message to command, excluding the policy**: for every input that
//!   produced a move command in a replay of a recording, the wall time of decoding its CDR
//!   payload, handling it (hit mapping, Bayes update, status and belief grid) and encoding the
//!   outputs, minus the policy's own decision time measured inside the same call. Reported
//!   with the policy's time beside it, as a ratio.
//! - **Replay speed**: recorded duration over replay wall time (a multiple of real time).

use std::path::Path;
use std::time::Instant;

use anyhow::{Context as _, Result};

use crate::logic::{Bridge, Input, Output, resolve_policy};
use crate::mcap_io::{POLICY_ATTACHMENT, Session};
use crate::msgs;

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Runs the benchmark on the recording at `path`, `repeat` times.
pub fn run(path: &Path, repeat: u32) -> Result<std::process::ExitCode> {
    let session = Session::read_file(path)?;
    let info = session
        .info
        .clone()
        .context("the benchmark needs a plume recording (with plume.session metadata)")?;
    let mut logic_us = Vec::new();
    let mut policy_us = Vec::new();
    let mut replay_s = Vec::new();
    for _ in 0..repeat.max(1) {
        let policy = resolve_policy(
            &info.config.case,
            &info.config.policy,
            session.attachments.get(POLICY_ATTACHMENT).cloned(),
        )?;
        let mut bridge = Bridge::new(info.config.clone(), policy, None)?;
        let replay_clock = Instant::now();
        let mut emitted = bridge.start(info.start_ns);
        for m in &session.messages {
            if m.topic != info.topics.gas {
                continue;
            }
            let clock = Instant::now();
            let Ok(gas) = msgs::decode::<msgs::GasSensor>(&m.payload) else {
                continue;
            };
            emitted.clear();
            emitted.extend(bridge.handle(m.log_time, Input::Gas(gas)));
            let mut moved = false;
            for e in &emitted {
                moved |= matches!(&e.output, Output::Cmd(t) if !t.is_stop());
                let bytes = match &e.output {
                    Output::Cmd(t) => msgs::encode(t),
                    Output::Goal(g) => msgs::encode(g),
                    Output::Status(s) => msgs::encode(s),
                    Output::Belief(b) => msgs::encode(b),
                }?;
                std::hint::black_box(bytes);
            }
            let total = clock.elapsed();
            if moved {
                let policy = bridge.last_decision_time();
                logic_us.push((total.saturating_sub(policy)).as_secs_f64() * 1e6);
                policy_us.push(policy.as_secs_f64() * 1e6);
            }
        }
        replay_s.push(replay_clock.elapsed().as_secs_f64());
    }
    for v in [&mut logic_us, &mut policy_us, &mut replay_s] {
        v.sort_by(f64::total_cmp);
    }
    let recorded = session.span_ns() as f64 * 1e-9;
    let median_replay = quantile(&replay_s, 0.5);
    println!(
        "recording {}: {} ({} messages, {:.2} s), {} runs",
        path.display(),
        info.config.case,
        session.messages.len(),
        recorded,
        replay_s.len()
    );
    println!(
        "sensor message -> command, excluding the policy: median {:.1} us, p99 {:.1} us over {} decisions",
        quantile(&logic_us, 0.5),
        quantile(&logic_us, 0.99),
        logic_us.len()
    );
    println!(
        "the policy ({}) alone: median {:.1} us; bridge overhead / policy = {:.3}",
        info.config.policy,
        quantile(&policy_us, 0.5),
        quantile(&logic_us, 0.5) / quantile(&policy_us, 0.5)
    );
    println!(
        "replay: {:.4} s wall per run (median) for {:.2} s recorded = {:.0}x real time",
        median_replay,
        recorded,
        recorded / median_replay
    );
    Ok(std::process::ExitCode::SUCCESS)
}
