//! `plume-bridge bench`: the bridge's own cost, as figures (not timed tests).
//!
//! - **Latency from sensor message to command, excluding the policy**: for every input that
//!   produced a move command in a replay of a recording, the wall time of decoding its CDR
//!   payload, handling it (hit mapping, Bayes update, status and belief grid) and encoding the
//!   outputs, minus the policy's own decision time measured inside the same call. Reported
//!   with the policy's time beside it, as a ratio.
//! - **Replay speed**: recorded duration over replay wall time (a multiple of real time).

use plume_runtime::case::Preset;
use std::path::Path;
use std::time::Instant;

use crate::error::{Context as _, Result};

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
            &info.config,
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

/// Latency over DDS on loopback, from a GasSensor sample's publication to the reception of
/// the move it causes, `samples` times. The bridge sniffs one reading per window (`window_s`
/// 0) and uses the `greedy` policy, whose decision (a few microseconds on this case, printed
/// beside) is the only policy time included.
pub fn run_dds(samples: u32, domain: u16) -> Result<()> {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    use crate::logic::BridgeConfig;
    use crate::msgs::{GasSensor, Twist};
    use crate::node::{LiveOptions, Network, advertise_with, new_node, run_live, subscribe_with};

    let mut config = BridgeConfig::new(Preset::IsotropicSmall.into(), "greedy");
    config.hits.window_s = 0.0;
    // Moves take a millisecond: the next sample waits for the stop, not for a robot.
    config.speed_m_s = 1000.0;
    config.stall_timeout_s = 60.0;
    let policy = resolve_policy(&config, None)?;
    let bridge = Bridge::new(config, policy, None)?;
    let stop = Arc::new(AtomicBool::new(false));
    let opts = LiveOptions {
        domain,
        network: Network::Loopback,
        topics: crate::mcap_io::Topics::default(),
        record: None,
        state_file: None,
        max_duration: Some(Duration::from_secs(120)),
        max_inputs: None,
        wait_for_subscriber: None,
        stop: Some(stop.clone()),
        verbose: false,
    };
    let node_thread = std::thread::spawn(move || run_live(bridge, None, None, &opts));

    let (_context, mut node) = new_node(domain, Network::Loopback, "plume_bench")?;
    let qos = ros2_client::qos::QosProfile::publisher_default();
    let gas = advertise_with::<GasSensor>(&mut node, "/PID/Sensor_reading", qos.clone())?;
    let cmd = subscribe_with::<Twist>(&mut node, "/cmd_vel", qos)?;
    let executor = smol::LocalExecutor::new();
    executor.spawn(node.spinner()?.spin()).detach();
    let mut latencies = Vec::new();
    let main = async {
        let deadline = Instant::now() + Duration::from_secs(30);
        while gas.get_subscription_count(&node) == 0 || cmd.get_publisher_count(&node) == 0 {
            crate::error::ensure!(Instant::now() < deadline, "the bridge was not discovered");
            smol::Timer::after(Duration::from_millis(10)).await;
        }
        // Let discovery settle both ways before timing anything.
        smol::Timer::after(Duration::from_millis(300)).await;
        let reading = GasSensor {
            raw: 1.0,
            raw_units: crate::msgs::units::PPM,
            ..Default::default()
        };
        for _ in 0..samples + 1 {
            let sent = Instant::now();
            gas.publish(reading.clone())
                .map_err(|e| crate::error::invalid!("publishing: {e:?}"))?;
            // The move, then its stop.
            let mut moved = None;
            while moved.is_none() {
                let (t, _) = smol::future::or(async { Some(cmd.async_take().await) }, async {
                    smol::Timer::after(Duration::from_secs(5)).await;
                    None
                })
                .await
                .context("no command within 5 s")??;
                if !t.is_stop() {
                    moved = Some(sent.elapsed());
                }
            }
            loop {
                let (t, _) = cmd.async_take().await?;
                if t.is_stop() {
                    break;
                }
            }
            latencies.push(moved.unwrap_or_default().as_secs_f64() * 1e6);
        }
        Ok::<(), crate::error::Error>(())
    };
    let result = smol::block_on(executor.run(main));
    stop.store(true, Ordering::Relaxed);
    let _ = node_thread.join();
    result?;
    // The first sample also carries the initial belief's construction.
    latencies.remove(0);
    latencies.sort_by(f64::total_cmp);
    println!(
        "over DDS on loopback (greedy policy, one reading per sniff): sensor message -> Twist median {:.0} us, p99 {:.0} us over {} samples",
        quantile(&latencies, 0.5),
        quantile(&latencies, 0.99),
        latencies.len()
    );
    Ok(())
}
