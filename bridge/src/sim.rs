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

use anyhow::{Context as _, Result};
use plume_runtime::case::Case;
use plume_runtime::grid::Cell;
use plume_runtime::prior::{InitialHits, initial_belief};
use plume_trainer::policies::Tables;
use plume_trainer::rng::{SimRng, Stream, pick, stream, uniform};
use ros2_client::{
    Context, MessageTypeName, Name, NodeName, NodeOptions,
    qos::{History, QosProfile},
};
use smol::LocalExecutor;

use crate::geometry::GridFrame;
use crate::msgs::{GasSensor, Header, RosMessage, Time, Twist, technology, units};
use crate::node::{Network, participant};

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
                other => anyhow::bail!(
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
    let lik = tables.likelihood()?;
    let mut env = stream(seed, 0, Stream::Environment);
    let h0 = InitialHits::of(case).sample(uniform(&mut env));
    let mut storage = vec![0.0; case.grid().cells()];
    let belief =
        initial_belief(case, &lik, h0, &mut storage).map_err(|e| anyhow::anyhow!("b0: {e}"))?;
    let weights = belief.probabilities().iter().copied();
    Ok(case.grid().cell(pick(weights, uniform(&mut env))))
}

struct Motion {
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    since: Instant,
    twists: u64,
}

impl Motion {
    fn integrate(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.since).as_secs_f64();
        self.x += self.vx * dt;
        self.y += self.vy * dt;
        self.since = now;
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
    let source = draw_source(&case, opts.seed)?;
    let mut rng: SimRng = stream(opts.seed, 1, Stream::Environment);

    let context = Context::from_domain_participant(participant(opts.domain, Network::Loopback)?)?;
    let mut node = context.new_node(
        NodeName::new("/", "plume_sim_robot").map_err(|e| anyhow::anyhow!("{e:?}"))?,
        NodeOptions::new().enable_rosout(false),
    )?;
    let name = |t: &str| Name::parse(t).map_err(|e| anyhow::anyhow!("bad topic {t:?}: {e:?}"));
    let sensor_qos = QosProfile::subscription_default().history(History::KeepLast { depth: 1 });
    let gas_topic = node.create_topic(
        &name(&opts.gas_topic)?,
        MessageTypeName::new(GasSensor::PACKAGE, GasSensor::NAME),
        &sensor_qos,
    )?;
    let gas_pub = node.create_publisher::<GasSensor>(&gas_topic, None)?;
    let cmd_qos = QosProfile::publisher_default().history(History::KeepLast { depth: 16 });
    let cmd_topic = node.create_topic(
        &name(&opts.cmd_topic)?,
        MessageTypeName::new(Twist::PACKAGE, Twist::NAME),
        &cmd_qos,
    )?;
    let cmd_sub = node.create_subscription::<Twist>(&cmd_topic, None)?;

    let (sx, sy) = opts.frame.centre(case.start());
    let motion = Rc::new(RefCell::new(Motion {
        x: sx,
        y: sy,
        vx: 0.0,
        vy: 0.0,
        since: Instant::now(),
        twists: 0,
    }));
    let executor = LocalExecutor::new();
    executor.spawn(node.spinner()?.spin()).detach();
    let frame = opts.frame;
    {
        let motion = motion.clone();
        executor
            .spawn(async move {
                while let Ok((twist, _)) = cmd_sub.async_take().await {
                    let mut m = motion.borrow_mut();
                    m.integrate(Instant::now());
                    m.twists += 1;
                    m.vx = twist.linear.x;
                    m.vy = twist.linear.y;
                    if twist.is_stop()
                        && let Some(cell) = frame.cell_of(grid, m.x, m.y)
                    {
                        (m.x, m.y) = frame.centre(cell);
                    }
                }
            })
            .detach();
    }

    let started = Instant::now();
    let mut published = 0u64;
    let period = Duration::from_secs_f64(1.0 / opts.rate_hz);
    let faults = opts.faults;
    let n = opts.readings_per_window.max(1.0);
    let hit_model = *case.hit_model();
    let main = async {
        // Publish only once the bridge listens, or the first readings are lost to discovery.
        while gas_pub.get_subscription_count(&node) == 0 {
            anyhow::ensure!(
                started.elapsed() < limit && !stop.load(Ordering::Relaxed),
                "the bridge never subscribed to {}",
                opts.gas_topic
            );
            smol::Timer::after(Duration::from_millis(10)).await;
        }
        let first = Instant::now();
        let dropout = Duration::from_secs(1)
            ..Duration::from_secs(1) + Duration::from_secs_f64(3.0 * opts.stall_timeout_s);
        let mut ticker = smol::Timer::interval(period);
        let mut k: u64 = 0;
        while !stop.load(Ordering::Relaxed) && started.elapsed() < limit {
            futures::StreamExt::next(&mut ticker).await;
            k += 1;
            let now = Instant::now();
            let cell = {
                let mut m = motion.borrow_mut();
                m.integrate(now);
                frame.cell_of(grid, m.x, m.y)
            };
            let ppm = match cell {
                Some(c) if c == source => 1000.0,
                Some(c) => {
                    let mu = hit_model.mean_hits(
                        i32::from(c.x) - i32::from(source.x),
                        i32::from(c.y) - i32::from(source.y),
                    );
                    if uniform(&mut rng) < 1.0 - (-mu / n).exp() {
                        1.0
                    } else {
                        0.05 * uniform(&mut rng)
                    }
                }
                None => 0.05 * uniform(&mut rng),
            };
            if faults.dropout && dropout.contains(&now.duration_since(first)) {
                continue;
            }
            let mut msg = GasSensor {
                header: Header {
                    stamp: Time::from_nanos(wall_ns()),
                    frame_id: opts.sensor_frame.clone(),
                },
                technology: technology::PID,
                raw: ppm,
                raw_units: units::PPM,
                calib_a: 1.0,
                calib_b: 1.0,
                ..Default::default()
            };
            if faults.nan && k % 13 == 5 {
                msg.raw = f64::NAN;
            }
            if faults.negative && k % 23 == 7 {
                msg.raw = -1.0;
            }
            if faults.out_of_order && k % 17 == 3 {
                msg.header.stamp = Time::from_nanos(wall_ns().saturating_sub(2_000_000_000));
            }
            if faults.wrong_frame && k % 19 == 11 {
                msg.header.frame_id = "other_link".to_owned();
            }
            gas_pub
                .publish(msg)
                .map_err(|e| anyhow::anyhow!("publishing a reading: {e:?}"))?;
            published += 1;
        }
        anyhow::Ok(())
    };
    smol::block_on(executor.run(main)).context("virtual robot")?;
    let m = motion.borrow();
    Ok(RobotReport {
        source,
        final_cell: frame.cell_of(grid, m.x, m.y),
        published,
        twists: m.twists,
    })
}
