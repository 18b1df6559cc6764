//! `plume-bridge`: run plume's search as a ROS 2 node, replay recordings, simulate searches.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use clap::{Args, Parser, Subcommand};
use plume_bridge::geometry::GridFrame;
use plume_bridge::hits::{HitConfig, HitRule};
use plume_bridge::logic::{
    self, Bridge, BridgeConfig, End, PositionSource, SavedState, SensorInput, StateFile,
    resolve_policy,
};
use plume_bridge::mcap_io::{Session, Topics};
use plume_bridge::node::{LiveOptions, LiveReport, Network, domain_from_env, run_live};
use plume_bridge::replay::{Fallback, replay_recording};
use plume_bridge::sim::{ClosedLoopReport, Faults, RobotOptions, run_closed_loop};
use plume_host::cli::{HeuristicParser, NamedCaseParser};
use plume_runtime::case::NamedCase;
use plume_runtime::policy::Heuristic;

/// `println!` that tolerates a closed stdout (`plume-bridge replay F | head` must not panic).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

#[derive(Parser)]
#[command(
    name = "plume-bridge",
    version,
    about = "plume's ROS 2 bridge: odor sensor messages to hits, the runtime's policy to move commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the search as a ROS 2 node.
    Run(RunArgs),
    /// Replay a recording without DDS; exits non-zero at the first divergent command.
    Replay(ReplayArgs),
    /// Closed-loop simulation: a virtual robot and the bridge over DDS on loopback.
    Sim(SimArgs),
    /// Print latency and replay-speed figures.
    Bench(BenchArgs),
}

/// The search: case, policy and the bridge's parameters.
#[derive(Args, Clone)]
struct SearchArgs {
    /// Case (as in `plume eval`).
    #[arg(long, default_value = "isotropic-small", value_parser = NamedCaseParser)]
    case: NamedCase,
    /// Heuristic policy.
    #[arg(
        long,
        default_value = "infotaxis",
        conflicts_with = "policy_file",
        value_parser = HeuristicParser
    )]
    policy: Heuristic,
    /// Policy file (value network, alpha vectors or feature network).
    #[arg(long)]
    policy_file: Option<PathBuf>,
    /// Decide by a two-step lookahead over the policy's own scores (infotaxis, space-aware
    /// infotaxis or a feature network; about `4·H + 1` times a decision's cost).
    #[arg(long)]
    two_step: bool,
    /// Seed of randomised policies and of the simulation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which readings feed the sniff windows.
    #[arg(long, value_enum, default_value = "gas-sensor")]
    sensor: SensorInput,
    /// Sniff window, s (default 2; `sim`: 0.2; 0: one reading per sniff).
    #[arg(long)]
    window_s: Option<f64>,
    /// Fewest readings per window.
    #[arg(long, default_value_t = 1)]
    min_readings: u32,
    /// How readings become hits.
    #[arg(long, value_enum, default_value = "count")]
    hit_rule: HitRule,
    /// `count`: a reading above this is a hit, ppm.
    #[arg(long, default_value_t = 0.1)]
    threshold_ppm: f64,
    /// `mean`: ppm per hit.
    #[arg(long, default_value_t = 0.1)]
    quantum_ppm: f64,
    /// A window mean at or above this means the source is here, ppm.
    #[arg(long, default_value_t = 100.0)]
    found_ppm: f64,
    /// Required GasSensor frame_id (default: any; `sim`: pid_link).
    #[arg(long)]
    sensor_frame: Option<String>,
    /// Readings down to this far below zero count as 0 ppm; lower ones are rejected.
    #[arg(long, default_value_t = 0.05)]
    negative_tolerance_ppm: f64,
    /// Cell side, m.
    #[arg(long, default_value_t = 1.0)]
    cell_size_m: f64,
    /// Map x of cell (0, 0)'s centre, m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    origin_x_m: f64,
    /// Map y of cell (0, 0)'s centre, m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    origin_y_m: f64,
    /// Grid x axis angle in the map, rad.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    grid_yaw_rad: f64,
    /// Map frame id.
    #[arg(long, default_value = "map")]
    map_frame: String,
    /// Where the robot's cell comes from.
    #[arg(long, value_enum, default_value = "dead-reckoning")]
    position: PositionSource,
    /// Move speed, m/s (default 0.5; `sim`: 10).
    #[arg(long)]
    speed_m_s: Option<f64>,
    /// Stop the robot after this long without a valid reading, s (default 5; `sim`: 0.5).
    #[arg(long)]
    stall_timeout_s: Option<f64>,
    /// Re-send the current twist this often, s.
    #[arg(long, default_value_t = 0.1)]
    command_period_s: f64,
    /// With poses: stop a move's twist after this many nominal move durations.
    #[arg(long, default_value_t = 1.5)]
    coast_factor: f64,
    /// With poses: declare a move blocked after this many nominal move durations.
    #[arg(long, default_value_t = 4.0)]
    move_timeout_factor: f64,
    /// Do not publish twists (a navigation stack follows the goal poses).
    #[arg(long)]
    no_twist: bool,
    /// Status heartbeat period, s.
    #[arg(long, default_value_t = 1.0)]
    status_period_s: f64,
    /// Do not publish goal poses.
    #[arg(long)]
    no_goal: bool,
    #[command(flatten)]
    topics: TopicArgs,
}

#[derive(Args, Clone)]
struct TopicArgs {
    /// GasSensor topic.
    #[arg(long, default_value = "/PID/Sensor_reading")]
    gas_topic: String,
    /// Float32 concentration topic (ppm).
    #[arg(long, default_value = "/odor")]
    concentration_topic: String,
    /// PoseStamped topic.
    #[arg(long, default_value = "/pose")]
    pose_topic: String,
    /// Odometry topic.
    #[arg(long, default_value = "/odom")]
    odom_topic: String,
    /// Twist command topic.
    #[arg(long, default_value = "/cmd_vel")]
    cmd_vel_topic: String,
    /// Goal pose topic.
    #[arg(long, default_value = "/plume/goal")]
    goal_topic: String,
    /// Status topic.
    #[arg(long, default_value = "/plume/status")]
    status_topic: String,
    /// Belief (OccupancyGrid) topic.
    #[arg(long, default_value = "/plume/belief")]
    belief_topic: String,
}

impl TopicArgs {
    fn topics(&self) -> Topics {
        Topics {
            gas: self.gas_topic.clone(),
            concentration: self.concentration_topic.clone(),
            pose: self.pose_topic.clone(),
            odometry: self.odom_topic.clone(),
            cmd_vel: self.cmd_vel_topic.clone(),
            goal: self.goal_topic.clone(),
            status: self.status_topic.clone(),
            belief: self.belief_topic.clone(),
        }
    }
}

/// Defaults that differ between a real robot and the (faster than real time) simulation.
struct Pace {
    window_s: f64,
    speed_m_s: f64,
    stall_timeout_s: f64,
    sensor_frame: &'static str,
}

const ROBOT_PACE: Pace = Pace {
    window_s: 2.0,
    speed_m_s: 0.5,
    stall_timeout_s: 5.0,
    sensor_frame: "",
};

const SIM_PACE: Pace = Pace {
    window_s: logic::SIM_WINDOW_S,
    speed_m_s: logic::SIM_SPEED_M_S,
    stall_timeout_s: logic::SIM_STALL_TIMEOUT_S,
    sensor_frame: logic::SIM_SENSOR_FRAME,
};

impl SearchArgs {
    fn config(&self, pace: &Pace) -> Result<(BridgeConfig, Option<Vec<u8>>)> {
        let (policy, bytes) = match &self.policy_file {
            Some(path) => {
                let bytes = plume_host::fs::read_bounded(path)?;
                let name = path.file_name().map_or_else(
                    || path.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                );
                (name, Some(bytes))
            }
            None => (self.policy.name().to_owned(), None),
        };
        let config = BridgeConfig {
            case: self.case,
            policy,
            two_step: self.two_step,
            seed: self.seed,
            sensor: self.sensor,
            hits: HitConfig {
                window_s: self.window_s.unwrap_or(pace.window_s),
                min_readings: self.min_readings,
                rule: self.hit_rule,
                threshold_ppm: self.threshold_ppm,
                quantum_ppm: self.quantum_ppm,
                found_ppm: self.found_ppm,
                sensor_frame: self
                    .sensor_frame
                    .clone()
                    .unwrap_or_else(|| pace.sensor_frame.to_owned()),
                negative_tolerance_ppm: self.negative_tolerance_ppm,
            },
            frame: GridFrame {
                cell_size_m: self.cell_size_m,
                origin_x_m: self.origin_x_m,
                origin_y_m: self.origin_y_m,
                yaw_rad: self.grid_yaw_rad,
            },
            map_frame: self.map_frame.clone(),
            position: self.position,
            speed_m_s: self.speed_m_s.unwrap_or(pace.speed_m_s),
            coast_factor: self.coast_factor,
            move_timeout_factor: self.move_timeout_factor,
            stall_timeout_s: self.stall_timeout_s.unwrap_or(pace.stall_timeout_s),
            command_period_s: self.command_period_s,
            status_period_s: self.status_period_s,
            publish_twist: !self.no_twist,
            publish_goal: !self.no_goal,
        };
        config.validate()?;
        Ok((config, bytes))
    }
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    search: SearchArgs,
    /// DDS interfaces: ROS 2's default (all) or loopback only.
    #[arg(long, value_enum, default_value = "default")]
    network: Network,
    /// ROS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
    domain: Option<u16>,
    /// Record every message in and out.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Persist the search here after every step.
    #[arg(long)]
    state: Option<PathBuf>,
    /// Continue the search saved in `--state`.
    #[arg(long, requires = "state")]
    resume: bool,
    /// Stop after this many seconds.
    #[arg(long)]
    max_seconds: Option<f64>,
    /// Stop after this many input messages.
    #[arg(long)]
    max_inputs: Option<u64>,
    /// Print each step.
    #[arg(long, short)]
    verbose: bool,
}

#[derive(Args)]
struct ReplayArgs {
    /// The recording.
    file: PathBuf,
    /// For a recording without plume's metadata: the search to run it with (a plume recording
    /// replays with its own recorded parameters, and these are ignored).
    #[command(flatten)]
    search: SearchArgs,
    /// Print the report as JSON (with every command the replay emitted).
    #[arg(long)]
    json: bool,
    /// Record the replayed search, as a live run would have: every input fed and every output
    /// (a bag from another tool becomes a plume recording, with its commands).
    #[arg(long)]
    record: Option<PathBuf>,
}

#[derive(Args)]
struct SimArgs {
    #[command(flatten)]
    search: SearchArgs,
    /// Record the bridge's messages in and out.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Virtual sensor rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    rate_hz: f64,
    /// Faults to inject: nan, negative, out-of-order, wrong-frame, dropout, all.
    #[arg(long, default_value = "")]
    faults: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    max_seconds: f64,
    /// ROS domain (the simulation is loopback-only whatever the domain).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u16).range(0..=232))]
    domain: u16,
}

#[derive(Args)]
struct BenchArgs {
    /// Recording to replay for the replay-speed figure.
    #[arg(long, default_value = "fixtures/sessions/sim-isotropic-small.mcap")]
    session: PathBuf,
    /// Repetitions.
    #[arg(long, default_value_t = 20)]
    repeat: u32,
    /// Also measure over DDS on loopback, with this many samples (0: skip).
    #[arg(long, default_value_t = 200)]
    dds_samples: u32,
    /// ROS domain of the DDS measurement (loopback only).
    #[arg(long, default_value_t = 42, value_parser = clap::value_parser!(u16).range(0..=232))]
    domain: u16,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => cmd_run(args),
        Command::Replay(args) => cmd_replay(args),
        Command::Sim(args) => cmd_sim(args),
        Command::Bench(args) => plume_bridge::bench::run(&args.session, args.repeat)
            .and_then(|code| {
                if args.dds_samples > 0 {
                    plume_bridge::bench::run_dds(args.dds_samples, args.domain)?;
                }
                Ok(code)
            })
            .map_err(anyhow::Error::from),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("plume-bridge: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn print_end(report: &LiveReport) -> ExitCode {
    match &report.end {
        Some(end @ End::Found { .. }) => {
            out!("{end}");
            ExitCode::SUCCESS
        }
        Some(end @ End::GaveUp { .. }) => {
            out!("{end}");
            ExitCode::from(1)
        }
        None => {
            out!("stopped after {} steps, source not found", report.steps);
            ExitCode::from(1)
        }
    }
}

fn print_counters(c: &plume_bridge::hits::Counters) {
    out!(
        "readings: {} accepted, {} ignored while moving; rejected: {} non-finite, {} negative, {} units, {} calibration, {} stamp backwards, {} wrong frame, {} implausible; {} poses rejected; {} malformed; {} impossible observations; {} stalls",
        c.accepted,
        c.ignored,
        c.non_finite,
        c.negative,
        c.units,
        c.calibration,
        c.stamp_backwards,
        c.wrong_frame,
        c.implausible,
        c.pose_rejected,
        c.malformed,
        c.impossible,
        c.stalls
    );
}

/// A duration from seconds given on the command line.
fn seconds(name: &str, s: f64) -> Result<Duration> {
    anyhow::ensure!(
        s.is_finite() && s > 0.0 && s <= 1e9,
        "{name} must be a positive number of seconds, got {s}"
    );
    Ok(Duration::from_secs_f64(s))
}

fn cmd_run(args: RunArgs) -> Result<ExitCode> {
    let (config, policy_bytes) = args.search.config(&ROBOT_PACE)?;
    let policy = resolve_policy(&config, policy_bytes.clone())?;
    let mut resume_bytes = None;
    // Held for the whole run, checked before the robot moves: its directory is writable, and
    // no other bridge drives from it.
    let _state_file = args.state.as_deref().map(StateFile::hold).transpose()?;
    if let Some(path) = &args.state {
        if args.resume {
            let bytes = plume_host::fs::read_bounded(path)?;
            SavedState::decode(&bytes).with_context(|| format!("loading {}", path.display()))?;
            resume_bytes = Some(bytes);
        } else if path.exists() {
            bail!(
                "{} holds a saved search: pass --resume to continue it, or remove it to start anew",
                path.display()
            );
        }
    }
    let resume = resume_bytes
        .as_deref()
        .map(SavedState::decode)
        .transpose()?;
    let bridge = Bridge::new(config, policy, resume)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        // Ctrl-C or SIGTERM: stop the robot, close the recording, then exit.
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("installing the signal handler")?;
    }
    let opts = LiveOptions {
        domain: args.domain.map_or_else(domain_from_env, Ok)?,
        network: args.network,
        topics: args.search.topics.topics(),
        record: args.record,
        state_file: args.state,
        max_duration: args
            .max_seconds
            .map(|s| seconds("--max-seconds", s))
            .transpose()?,
        max_inputs: args.max_inputs,
        wait_for_subscriber: None,
        stop: Some(stop),
        verbose: args.verbose,
    };
    let report = run_live(
        bridge,
        policy_bytes.as_deref(),
        resume_bytes.as_deref(),
        &opts,
    )?;
    print_counters(&report.counters);
    Ok(print_end(&report))
}

fn cmd_replay(args: ReplayArgs) -> Result<ExitCode> {
    let file = plume_bridge::mcap_io::bag_file(&args.file)?;
    let session = Session::read_file(&file)?;
    if let Some(info) = &session.info {
        eprintln!(
            "{}: replaying with the recording's own parameters (case {}, policy {}, seed {}); the search flags given here are not used",
            file.display(),
            info.config.case,
            info.config.policy,
            info.config.seed
        );
    }
    let fallback = if session.info.is_none() {
        let (config, policy_file) = args.search.config(&ROBOT_PACE)?;
        eprintln!(
            "{}: no plume metadata; replaying with --case {} --policy {} (no recorded commands to compare)",
            args.file.display(),
            config.case,
            config.policy
        );
        Some(Fallback {
            config,
            topics: args.search.topics.topics(),
            policy_file,
        })
    } else {
        None
    };
    if let Some(out) = &args.record {
        plume_host::fs::check_output(out)?;
    }
    let result = replay_recording(&session, fallback.as_ref(), args.record.as_deref());
    // Written on success and on the replay's own verdicts (up to a divergence or the damage).
    use plume_bridge::error::Error as BridgeError;
    if let Some(out) = &args.record
        && matches!(
            &result,
            Ok(_) | Err(BridgeError::Divergence(_) | BridgeError::Damaged(_))
        )
    {
        eprintln!("recorded the replayed search to {}", out.display());
    }
    let report = result.with_context(|| format!("replaying {}", args.file.display()))?;
    for (topic, n) in &report.unused {
        eprintln!(
            "plume-bridge: warning: {n} inputs on {topic} are of a kind this search does not use (see --sensor and --position)"
        );
    }
    let speed = report.recorded_s / report.wall_s.max(1e-9);
    if args.json {
        let end = report.end.as_ref().map(|e| e.to_string());
        out!(
            "{}",
            serde_json::json!({
                "inputs": report.inputs,
                "commands_compared": report.commands_compared,
                "commands_emitted": report.commands_emitted,
                "compared": report.compared,
                "outputs": report.outputs,
                "steps": report.steps,
                "end": end,
                "recorded_s": report.recorded_s,
                "wall_s": report.wall_s,
                "speed_x_real_time": speed,
                "skipped": report.skipped,
                "unused": report.unused,
                "counters": report.counters,
                "commands": report.commands,
            })
        );
    } else {
        out!(
            "replayed {} inputs: {} commands {}, {} steps; {}",
            report.inputs,
            report.commands_emitted,
            if report.compared {
                "identical to the recording"
            } else {
                "emitted (nothing recorded to compare)"
            },
            report.steps,
            report
                .end
                .as_ref()
                .map_or_else(|| "search not finished".to_owned(), |e| e.to_string())
        );
        out!(
            "{:.2} s recorded replayed in {:.4} s ({:.0}x real time); {} messages skipped",
            report.recorded_s,
            report.wall_s,
            speed,
            report.skipped
        );
        print_counters(&report.counters);
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_sim(args: SimArgs) -> Result<ExitCode> {
    let (config, policy_bytes) = args.search.config(&SIM_PACE)?;
    anyhow::ensure!(
        args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 10_000.0,
        "sensor rate must be in (0, 10000] Hz"
    );
    let policy = resolve_policy(&config, policy_bytes.clone())?;
    let case = config.case.case();
    let topics = args.search.topics.topics();
    let base_robot = RobotOptions::for_bridge(&config, args.rate_hz, Faults::parse(&args.faults)?)?;
    let robot = RobotOptions {
        gas_topic: topics.gas.clone(),
        cmd_topic: topics.cmd_vel.clone(),
        domain: args.domain,
        pose: base_robot.pose.clone().map(|(kind, _, frame)| {
            let topic = match kind {
                PositionSource::Odometry => topics.odometry.clone(),
                _ => topics.pose.clone(),
            };
            (kind, topic, frame)
        }),
        ..base_robot
    };
    let source = plume_bridge::sim::draw_source(&case, config.seed)?;
    out!(
        "sim: {} with {}, seed {}; source hidden at {source}, robot starts at {}",
        config.case,
        config.policy,
        config.seed,
        case.start()
    );
    let bridge = Bridge::new(config, policy, None)?;
    let ClosedLoopReport {
        bridge: report,
        robot,
    } = run_closed_loop(
        bridge,
        policy_bytes.as_deref(),
        robot,
        topics,
        args.record.clone(),
        seconds("--max-seconds", args.max_seconds)?,
        true,
    )?;
    print_counters(&report.counters);
    out!(
        "robot: {} readings published, {} twists received, ends at {}",
        robot.published,
        robot.twists,
        robot
            .final_cell
            .map_or_else(|| "off the grid".to_owned(), |c| c.to_string())
    );
    if let Some(path) = &args.record {
        out!("recorded {}", path.display());
    }
    let code = print_end(&report);
    if let Some(End::Found { cell, .. }) = &report.end
        && *cell != robot.source
    {
        bail!(
            "the bridge says found at {cell} but the source is at {}",
            robot.source
        );
    }
    Ok(code)
}
