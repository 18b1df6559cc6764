//! Closed-loop simulation over real DDS on loopback: a virtual robot and the bridge, each its
//! own domain participant, in one process.
//!
//! The robot hides a true source drawn from `b0` (as `plume eval --mode physical` does), moves
//! as the bridge's `cmd_vel` says (integrating the twist between messages, and settling on the
//! nearest cell centre when told to stop, like a robot's position controller), and publishes
//! `GasSensor` readings at `rate_hz`. A reading is a hit (1 ppm, above the bridge's 0.1 ppm
//! threshold) when at least one odor packet arrived during it: with `n` readings per sniff
//! window and the model's mean `mu(r)` hits per window, each reading is a hit with
//! probability `1 - exp(-mu/n)`, so a window counts `Binomial(n, 1 - e^{-mu/n})` hits, close
//! to the model's Poisson law for `mu << n`. Other readings are background (below 0.05 ppm).
//! At the source the robot reads 1000 ppm, which the bridge takes as "found".
//!
//! Faults can be injected to exercise the bridge's defences: NaN, negative and wrong-frame
//! readings, stamps going backwards, and a dropout longer than the stall timeout.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::error::{Context as _, Error, Result};
use plume_host::policy::Tables;
use plume_host::rng::{SimRng, Stream, pick, stream, uniform};
use plume_runtime::case::Case;
use plume_runtime::grid::Cell;
use plume_runtime::prior::{InitialHits, initial_belief};
use ros2_client::qos::{History, QosProfile};
use smol::LocalExecutor;

use crate::geometry::GridFrame;
use crate::logic::{Bridge, BridgeConfig, Emitted, Input, Output, PositionSource};
use crate::msgs::{GasSensor, Header, Odometry, PoseStamped, Time, Twist, technology, units};
use crate::node::{Network, advertise_with, new_node, subscribe_with};

/// Faults the virtual sensor injects.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Every 13th reading is NaN.
    pub nan: bool,
    /// Every 23rd reading is negative.
    pub negative: bool,
    /// Every 17th reading is stamped 2 s in the past.
    pub out_of_order: bool,
    /// Every 19th reading comes from another frame.
    pub wrong_frame: bool,
    /// No readings for `3 x stall timeout`, starting 1 s into the search.
    pub dropout: bool,
}

impl Faults {
    /// Parses a comma-separated list (`nan,negative,out-of-order,wrong-frame,dropout`, or
    /// `all`).
    pub fn parse(list: &str) -> Result<Faults> {
        let mut f = Faults::default();
        for name in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match name {
                "nan" => f.nan = true,
                "negative" => f.negative = true,
                "out-of-order" => f.out_of_order = true,
                "wrong-frame" => f.wrong_frame = true,
                "dropout" => f.dropout = true,
                "all" => {
                    f = Faults {
                        nan: true,
                        negative: true,
                        out_of_order: true,
                        wrong_frame: true,
                        dropout: true,
                    }
                }
                other => crate::error::bail!(
                    "unknown fault {other:?}; known: nan, negative, out-of-order, wrong-frame, dropout, all"
                ),
            }
        }
        Ok(f)
    }
}

/// The virtual robot's parameters.
#[derive(Clone, Debug)]
pub struct RobotOptions {
    /// The case (the true source and the hit model).
    pub case: Case,
    /// Seed of the source and the readings.
    pub seed: u64,
    /// Where the grid is.
    pub frame: GridFrame,
    /// Readings per second.
    pub rate_hz: f64,
    /// Readings per sniff window (the bridge's window times the rate).
    pub readings_per_window: f64,
    /// The sensor frame stamped on readings.
    pub sensor_frame: String,
    /// DDS topics (sensor in, twist out, from the bridge's side).
    pub gas_topic: String,
    /// The command topic.
    pub cmd_topic: String,
    /// ROS domain.
    pub domain: u16,
    /// Faults to inject.
    pub faults: Faults,
    /// The bridge's stall timeout (for the dropout's length), s.
    pub stall_timeout_s: f64,
    /// Also publish the robot's pose with every reading: `PoseStamped` or `Odometry` (for a
    /// bridge that positions the robot from them), on this topic, in this frame.
    pub pose: Option<(crate::logic::PositionSource, String, String)>,
}

impl RobotOptions {
    /// The robot for a bridge configured with `config`: same case, seed, grid frame, sensor
    /// frame and stall timeout; `rate_hz` readings per second; default topics, domain 0.
    pub fn for_bridge(config: &BridgeConfig, rate_hz: f64, faults: Faults) -> Result<RobotOptions> {
        let topics = crate::mcap_io::Topics::default();
        Ok(RobotOptions {
            case: config.case.case(),
            seed: config.seed,
            frame: config.frame,
            rate_hz,
            readings_per_window: config.hits.window_s * rate_hz,
            sensor_frame: if config.hits.sensor_frame.is_empty() {
                "pid_link".to_owned()
            } else {
                config.hits.sensor_frame.clone()
            },
            gas_topic: topics.gas,
            cmd_topic: topics.cmd_vel,
            domain: 0,
            faults,
            stall_timeout_s: config.stall_timeout_s,
            pose: match config.position {
                PositionSource::DeadReckoning => None,
                PositionSource::Pose => {
                    Some((config.position, topics.pose, config.map_frame.clone()))
                }
                PositionSource::Odometry => {
                    Some((config.position, topics.odometry, config.map_frame.clone()))
                }
            },
        })
    }
}

/// What the virtual robot did.
#[derive(Clone, Debug)]
pub struct RobotReport {
    /// The hidden source.
    pub source: Cell,
    /// The cell it stood in at the end.
    pub final_cell: Option<Cell>,
    /// Readings published.
    pub published: u64,
    /// Twists received.
    pub twists: u64,
}

/// The source the robot hides for `case` and `seed`: `h0` from its law, then a cell from
/// `b0(h0)` (the evaluator's physical mode draws it the same way).
pub fn draw_source(case: &Case, seed: u64) -> Result<Cell> {
    let tables = Tables::<f64>::new(case)?;
    let lik = tables.likelihood();
    let mut env = stream(seed, 0, Stream::Environment);
    let h0 = InitialHits::of(case).sample(uniform(&mut env));
    let mut storage = vec![0.0; case.grid().cells()];
    let belief = initial_belief(case, &lik, h0, &mut storage)
        .map_err(|e| crate::error::invalid!("b0: {e}"))?;
    let weights = belief.probabilities().iter().copied();
    Ok(case.grid().cell(pick(weights, uniform(&mut env))))
}

/// The robot's body: integrates the commanded velocity and settles on the nearest cell
/// centre when told to stop.
#[derive(Clone, Debug)]
pub struct Kinematics {
    frame: GridFrame,
    grid: plume_runtime::grid::Grid,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    since_ns: u64,
    /// Twists applied.
    pub twists: u64,
}

impl Kinematics {
    /// At rest at `cell`'s centre at time `t_ns`.
    pub fn at(frame: GridFrame, grid: plume_runtime::grid::Grid, cell: Cell, t_ns: u64) -> Self {
        let (x, y) = frame.centre(cell);
        Kinematics {
            frame,
            grid,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            since_ns: t_ns,
            twists: 0,
        }
    }

    /// Moves on to `t_ns` at the current velocity.
    pub fn integrate(&mut self, t_ns: u64) {
        let dt = t_ns.saturating_sub(self.since_ns) as f64 * 1e-9;
        self.x += self.vx * dt;
        self.y += self.vy * dt;
        self.since_ns = self.since_ns.max(t_ns);
    }

    /// Applies `twist` received at `t_ns`.
    pub fn apply(&mut self, t_ns: u64, twist: &Twist) {
        self.integrate(t_ns);
        self.twists += 1;
        // The twist is in the body frame, which faces along the grid's x axis.
        (self.vx, self.vy) = self.frame.to_map(&twist.linear);
        if twist.is_stop()
            && let Some(cell) = self.cell()
        {
            (self.x, self.y) = self.frame.centre(cell);
        }
    }

    /// The map position, m.
    pub fn position(&self) -> (f64, f64) {
        (self.x, self.y)
    }

    /// The cell the robot is in (`None` off the grid).
    pub fn cell(&self) -> Option<Cell> {
        self.frame.cell_of(self.grid, self.x, self.y)
    }
}

/// The virtual sensor: readings at the robot's cell, with the faults it injects.
#[derive(Clone, Debug)]
pub struct VirtualSensor {
    /// The hidden source.
    pub source: Cell,
    hit_model: plume_runtime::model::HitModel,
    readings_per_window: f64,
    faults: Faults,
    dropout_ns: std::ops::Range<u64>,
    rng: SimRng,
    sensor_frame: String,
    count: u64,
}

impl VirtualSensor {
    /// The sensor for `opts` (the source drawn from its seed).
    pub fn new(opts: &RobotOptions) -> Result<VirtualSensor> {
        let second = 1_000_000_000;
        Ok(VirtualSensor {
            source: draw_source(&opts.case, opts.seed)?,
            hit_model: *opts.case.hit_model(),
            readings_per_window: opts.readings_per_window.max(1.0),
            faults: opts.faults,
            dropout_ns: second..second + (3.0 * opts.stall_timeout_s * 1e9) as u64,
            rng: stream(opts.seed, 1, Stream::Environment),
            sensor_frame: opts.sensor_frame.clone(),
            count: 0,
        })
    }

    /// The reading (`None`: dropped out) at `cell`, `elapsed_ns` after the first reading,
    /// stamped `stamp_ns`.
    pub fn reading(
        &mut self,
        cell: Option<Cell>,
        elapsed_ns: u64,
        stamp_ns: u64,
    ) -> Option<GasSensor> {
        self.count += 1;
        let k = self.count;
        let n = self.readings_per_window;
        let ppm = match cell {
            Some(c) if c == self.source => 1000.0,
            Some(c) => {
                let mu = self.hit_model.mean_hits(
                    i32::from(c.x) - i32::from(self.source.x),
                    i32::from(c.y) - i32::from(self.source.y),
                );
                if uniform(&mut self.rng) < 1.0 - (-mu / n).exp() {
                    1.0
                } else {
                    0.05 * uniform(&mut self.rng)
                }
            }
            None => 0.05 * uniform(&mut self.rng),
        };
        if self.faults.dropout && self.dropout_ns.contains(&elapsed_ns) {
            return None;
        }
        let mut msg = GasSensor {
            header: Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: self.sensor_frame.clone(),
            },
            technology: technology::PID,
            raw: ppm,
            raw_units: units::PPM,
            calib_a: 1.0,
            calib_b: 1.0,
            ..Default::default()
        };
        if self.faults.nan && k % 13 == 5 {
            msg.raw = f64::NAN;
        }
        if self.faults.negative && k % 23 == 7 {
            msg.raw = -1.0;
        }
        if self.faults.out_of_order && k % 17 == 3 {
            msg.header.stamp = Time::from_nanos(stamp_ns.saturating_sub(2_000_000_000));
        }
        if self.faults.wrong_frame && k % 19 == 11 {
            msg.header.frame_id = "other_link".to_owned();
        }
        Some(msg)
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Runs the virtual robot until `stop` is set or `limit` passes.
pub fn run_robot(
    opts: &RobotOptions,
    stop: Arc<AtomicBool>,
    limit: Duration,
) -> Result<RobotReport> {
    let case = opts.case;
    let grid = case.grid();
    let mut sensor = VirtualSensor::new(opts)?;
    let source = sensor.source;
    let clock = Instant::now();
    let elapsed_ns = move || clock.elapsed().as_nanos() as u64;

    let (_context, mut node) = new_node(opts.domain, Network::Loopback, "plume_sim_robot")?;
    // The sensor publishes best effort, as drivers do; twists are taken reliably.
    let sensor_qos = QosProfile::subscription_default().history(History::KeepLast { depth: 1 });
    let gas_pub = advertise_with::<GasSensor>(&mut node, &opts.gas_topic, sensor_qos)?;
    let reliable = QosProfile::publisher_default().history(History::KeepLast { depth: 16 });
    let cmd_sub = subscribe_with::<Twist>(&mut node, &opts.cmd_topic, reliable.clone())?;
    let (mut pose_pub, mut odom_pub) = (None, None);
    match &opts.pose {
        Some((PositionSource::Pose, topic, _)) => {
            pose_pub = Some(advertise_with::<PoseStamped>(&mut node, topic, reliable)?);
        }
        Some((PositionSource::Odometry, topic, _)) => {
            odom_pub = Some(advertise_with::<Odometry>(&mut node, topic, reliable)?);
        }
        _ => {}
    }

    let body = Rc::new(RefCell::new(Kinematics::at(
        opts.frame,
        grid,
        case.start(),
        0,
    )));
    let executor = LocalExecutor::new();
    executor.spawn(node.spinner()?.spin()).detach();
    {
        let body = body.clone();
        executor
            .spawn(async move {
                while let Ok((twist, _)) = cmd_sub.async_take().await {
                    body.borrow_mut().apply(elapsed_ns(), &twist);
                }
            })
            .detach();
    }

    let started = Instant::now();
    let mut published = 0u64;
    let period = Duration::from_secs_f64(1.0 / opts.rate_hz);
    let main = async {
        // Publish only once the bridge listens, or the first readings are lost to discovery.
        while gas_pub.get_subscription_count(&node) == 0 {
            crate::error::ensure!(
                started.elapsed() < limit && !stop.load(Ordering::Relaxed),
                "the bridge never subscribed to {}",
                opts.gas_topic
            );
            smol::Timer::after(Duration::from_millis(10)).await;
        }
        let first = elapsed_ns();
        let mut ticker = smol::Timer::interval(period);
        while !stop.load(Ordering::Relaxed) && started.elapsed() < limit {
            futures::StreamExt::next(&mut ticker).await;
            let now = elapsed_ns();
            let (cell, (x, y)) = {
                let mut b = body.borrow_mut();
                b.integrate(now);
                (b.cell(), b.position())
            };
            if let Some((_, _, frame_id)) = &opts.pose {
                let header = Header {
                    stamp: Time::from_nanos(wall_ns()),
                    frame_id: frame_id.clone(),
                };
                let pose = crate::msgs::Pose {
                    position: crate::msgs::Point { x, y, z: 0.0 },
                    orientation: crate::msgs::Quaternion::from_yaw(opts.frame.yaw_rad),
                };
                let sent = match (&pose_pub, &odom_pub) {
                    (Some(p), _) => p.publish(PoseStamped { header, pose }).map_err(Error::dds),
                    (_, Some(p)) => {
                        let mut odom = Odometry {
                            header,
                            child_frame_id: "base_link".to_owned(),
                            ..Default::default()
                        };
                        odom.pose.pose = pose;
                        p.publish(odom).map_err(Error::dds)
                    }
                    _ => Ok(()),
                };
                sent.context("publishing the pose")?;
            }
            let Some(msg) = sensor.reading(cell, now - first, wall_ns()) else {
                continue;
            };
            gas_pub
                .publish(msg)
                .map_err(Error::dds)
                .context("publishing a reading")?;
            published += 1;
        }
        Ok::<(), crate::error::Error>(())
    };
    smol::block_on(executor.run(main)).context("virtual robot")?;
    let b = body.borrow();
    Ok(RobotReport {
        source,
        final_cell: b.cell(),
        published,
        twists: b.twists,
    })
}

/// A search without DDS: the virtual robot and `bridge` in lockstep on a simulated clock
/// (one reading every `1 / rate_hz` s from `start_ns`), for tests and benchmarks. Returns
/// every input handed to the bridge and every output, in order.
///
/// The robot starts at rest at `start_cell` (the case's start if `None`).
pub fn run_offline(
    bridge: &mut Bridge,
    opts: &RobotOptions,
    start_cell: Option<Cell>,
    start_ns: u64,
    max_s: f64,
) -> Result<OfflineRun> {
    let mut sensor = VirtualSensor::new(opts)?;
    let grid = opts.case.grid();
    let start_cell = start_cell.unwrap_or(opts.case.start());
    let mut body = Kinematics::at(opts.frame, grid, start_cell, start_ns);
    let period_ns = (1e9 / opts.rate_hz).round().max(1.0) as u64;
    let end_ns = start_ns + (max_s * 1e9) as u64;
    let mut run = OfflineRun {
        source: sensor.source,
        log: Vec::new(),
    };
    let apply = |out: Vec<Emitted>, body: &mut Kinematics, run: &mut OfflineRun| {
        for e in out {
            if let Output::Cmd(t) = &e.output {
                body.apply(e.time_ns, t);
            }
            run.log.push(Logged::Output(e));
        }
    };
    let out = bridge.start(start_ns);
    apply(out, &mut body, &mut run);
    let mut t = start_ns;
    while bridge.end().is_none() && t < end_ns {
        t += period_ns;
        // Timers before this reading act on the robot first, at their own times.
        let out = bridge.advance(t);
        apply(out, &mut body, &mut run);
        body.integrate(t);
        let Some(msg) = sensor.reading(body.cell(), t - start_ns, t) else {
            continue;
        };
        run.log.push(Logged::Input(t, Input::Gas(msg.clone())));
        let out = bridge.handle(t, Input::Gas(msg));
        apply(out, &mut body, &mut run);
    }
    Ok(run)
}

/// What [`run_offline`] did.
#[derive(Clone, Debug)]
pub struct OfflineRun {
    /// The hidden source.
    pub source: Cell,
    /// Inputs and outputs, in the order the live loop would record them.
    pub log: Vec<Logged>,
}

/// One entry of a run's log.
#[derive(Clone, Debug)]
pub enum Logged {
    /// An input at its receive time.
    Input(u64, Input),
    /// An output.
    Output(Emitted),
}

impl OfflineRun {
    /// The outputs.
    pub fn outputs(&self) -> impl Iterator<Item = &Emitted> {
        self.log.iter().filter_map(|l| match l {
            Logged::Output(e) => Some(e),
            Logged::Input(..) => None,
        })
    }

    /// Writes the run as a recording, as `plume-bridge run --record` would have.
    pub fn record(
        &self,
        path: &std::path::Path,
        info: &crate::mcap_io::SessionInfo,
        policy_file: Option<&[u8]>,
        resume_state: Option<&[u8]>,
    ) -> Result<()> {
        let mut rec = crate::mcap_io::Recorder::create(path, info, policy_file, resume_state)?;
        // Steps end where the live loop ends them: after the outputs of the input that
        // completed a sniff (the one that published a belief), before the next input.
        let mut sniffed = false;
        for l in &self.log {
            match l {
                Logged::Input(t, input) => {
                    if std::mem::take(&mut sniffed) {
                        rec.end_step()?;
                    }
                    rec.record_input(&info.topics, *t, input)?;
                }
                Logged::Output(e) => {
                    sniffed |= matches!(e.output, Output::Belief(_));
                    rec.record_output(&info.topics, e)?;
                }
            }
        }
        rec.finish()
    }
}

/// What a closed-loop simulation did.
#[derive(Clone, Debug)]
pub struct ClosedLoopReport {
    /// The bridge's side.
    pub bridge: crate::node::LiveReport,
    /// The robot's side.
    pub robot: RobotReport,
}

/// Runs `bridge` live against the virtual robot `robot`, both on loopback-only participants of
/// `robot.domain`, for at most `limit`; records the bridge's messages to `record`.
pub fn run_closed_loop(
    bridge: Bridge,
    policy_file: Option<&[u8]>,
    robot: RobotOptions,
    topics: crate::mcap_io::Topics,
    record: Option<std::path::PathBuf>,
    limit: Duration,
    verbose: bool,
) -> Result<ClosedLoopReport> {
    let stop = Arc::new(AtomicBool::new(false));
    let domain = robot.domain;
    // Bounded in messages as well as time: at most twice what the sensor can send.
    let max_inputs = (2.0 * robot.rate_hz * limit.as_secs_f64()).ceil() as u64 + 100;
    let robot_thread = {
        let stop = stop.clone();
        std::thread::spawn(move || run_robot(&robot, stop, limit + Duration::from_secs(5)))
    };
    let opts = crate::node::LiveOptions {
        domain,
        network: Network::Loopback,
        topics,
        record,
        state_file: None,
        max_duration: Some(limit),
        max_inputs: Some(max_inputs),
        wait_for_subscriber: Some(Duration::from_secs(20)),
        stop: None,
        verbose,
    };
    let report = crate::node::run_live(bridge, policy_file, None, &opts);
    stop.store(true, Ordering::Relaxed);
    let robot = robot_thread
        .join()
        .map_err(|_| crate::error::invalid!("the virtual robot panicked"))??;
    Ok(ClosedLoopReport {
        bridge: report?,
        robot,
    })
}
