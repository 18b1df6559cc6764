//! The live node: DDS (ros2-client over RustDDS) around the [`Bridge`].
//!
//! One single-threaded executor runs the node's spinner, one task per subscription (each
//! forwards decoded messages to a channel) and the main loop. The main loop takes the clock
//! once per event: a message is handled at its receive time, after every deadline before it;
//! a timer wakes the loop for the next deadline, which fires at its own time. That is the order
//! a replay reproduces from the recording.
//!
//! QoS: sensor, pose and odometry subscriptions are best effort with a deep history, which
//! matches both best-effort sensor drivers and reliable publishers; commands, goals, status
//! (also as `/diagnostics`) and the belief are published reliable, the belief latched
//! (transient local, depth 1).

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::error::{Context as _, Error, Result};
use futures::FutureExt as _;
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, Subscription,
    qos::{Durability, History, QosProfile},
};
use rustdds::DomainParticipantBuilder;
use serde::de::DeserializeOwned;
use smol::LocalExecutor;

use crate::inputs::{Input, InputKind, InputMessage, InputVisitor};
use crate::logic::{Bridge, Emitted, End, Output};
use crate::mcap_io::{Recorder, SessionInfo, Topics};
use crate::msgs::{
    DIAGNOSTICS_TOPIC, DiagnosticArray, DiagnosticStatus, OccupancyGrid, PoseStamped, RosMessage,
    Twist,
};

/// Which interfaces DDS uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Network {
    /// Loopback only (127.0.0.1): discovery and data never leave the machine.
    Loopback,
    /// ROS 2's default: every interface (for a real robot's network).
    Default,
}

/// A domain participant for `domain` on `network`.
pub fn participant(domain: u16, network: Network) -> Result<rustdds::DomainParticipant> {
    let builder = DomainParticipantBuilder::new(domain);
    let builder = match network {
        Network::Loopback => builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]),
        Network::Default => builder,
    };
    builder
        .build()
        .context("creating the DDS domain participant")
}

/// The ROS domain from `ROS_DOMAIN_ID` (0 when unset); ros2-client does not read it.
pub fn domain_from_env() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => {
            let d: u16 = v
                .trim()
                .parse()
                .with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a number"))?;
            crate::error::ensure!(d <= 232, "ROS_DOMAIN_ID {d} is out of range (0..=232)");
            Ok(d)
        }
        _ => Ok(0),
    }
}

/// How a live run is bounded and what it writes.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    /// ROS domain.
    pub domain: u16,
    /// Interfaces.
    pub network: Network,
    /// Topics.
    pub topics: Topics,
    /// Record every message in and out here.
    pub record: Option<PathBuf>,
    /// Persist the search here after every step.
    pub state_file: Option<PathBuf>,
    /// Stop after this long.
    pub max_duration: Option<Duration>,
    /// Stop after this many input messages.
    pub max_inputs: Option<u64>,
    /// Wait (up to this long) for a `cmd_vel` subscriber before handling input.
    pub wait_for_subscriber: Option<Duration>,
    /// Set by someone else to stop the run.
    pub stop: Option<Arc<AtomicBool>>,
    /// Print the search as it goes.
    pub verbose: bool,
}

/// What a live run did.
#[derive(Clone, Debug)]
pub struct LiveReport {
    /// How the search ended (`None`: stopped by a bound first).
    pub end: Option<End>,
    /// Moves made.
    pub steps: u32,
    /// Input messages handled.
    pub inputs: u64,
    /// Messages published.
    pub outputs: u64,
    /// Publications that failed (counted, not fatal).
    pub publish_failures: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Rejection counters.
    pub counters: crate::hits::Counters,
    /// The sniffs.
    pub history: Vec<crate::logic::Visit>,
}

/// Nanoseconds since the epoch, as the wall clock read at the start plus the monotonic time
/// since: recorded times look like ROS stamps, and timers are immune to clock steps (NTP).
struct Clock {
    start_wall_ns: u64,
    start: Instant,
}

impl Clock {
    fn new() -> Clock {
        Clock {
            start_wall_ns: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            start: Instant::now(),
        }
    }

    fn now(&self) -> u64 {
        self.start_wall_ns + self.start.elapsed().as_nanos() as u64
    }

    /// The instant at which the clock reads `t_ns`.
    fn instant_of(&self, t_ns: u64) -> Instant {
        self.start + Duration::from_nanos(t_ns.saturating_sub(self.start_wall_ns))
    }
}

/// A ROS node called `name` on its own participant for `domain` on `network` (the context
/// is returned with it: it must outlive the node's use).
pub(crate) fn new_node(domain: u16, network: Network, name: &str) -> Result<(Context, Node)> {
    let context = Context::from_domain_participant(participant(domain, network)?)?;
    let node = context.new_node(
        NodeName::new("/", name).map_err(|e| crate::error::invalid!("{e:?}"))?,
        NodeOptions::new().enable_rosout(false),
    )?;
    Ok((context, node))
}

/// The topic `topic` of message type `M`, with `qos`.
fn topic<M: RosMessage>(node: &mut Node, topic: &str, qos: &QosProfile) -> Result<rustdds::Topic> {
    let name = Name::parse(topic)
        .map_err(|e| crate::error::invalid!("bad topic name {topic:?}: {e:?}"))?;
    Ok(node.create_topic(&name, MessageTypeName::new(M::PACKAGE, M::NAME), qos)?)
}

/// The bridge's input QoS: best effort (matching best-effort and reliable publishers), deep.
fn subscribe<M: RosMessage + 'static>(node: &mut Node, topic: &str) -> Result<Subscription<M>> {
    let qos = QosProfile::subscription_default().history(History::KeepLast { depth: 256 });
    subscribe_with(node, topic, qos)
}

/// A subscription to `topic` with `qos`.
pub(crate) fn subscribe_with<M: RosMessage + 'static>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Subscription<M>> {
    let t = topic::<M>(node, name, &qos)?;
    Ok(node.create_subscription::<M>(&t, None)?)
}

/// The bridge's output QoS: reliable, depth 16.
fn advertise<M: RosMessage>(node: &mut Node, topic: &str) -> Result<Publisher<M>> {
    advertise_with(
        node,
        topic,
        QosProfile::publisher_default().history(History::KeepLast { depth: 16 }),
    )
}

/// A publisher on `topic` with `qos`.
pub(crate) fn advertise_with<M: RosMessage>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Publisher<M>> {
    let t = topic::<M>(node, name, &qos)?;
    Ok(node.create_publisher::<M>(&t, None)?)
}

/// Forwards `sub`'s messages, mapped by `wrap`, to `tx`; decode failures as `Err`.
async fn forward<M: DeserializeOwned + 'static>(
    sub: Subscription<M>,
    wrap: fn(M) -> Input,
    tx: smol::channel::Sender<Result<Input>>,
) {
    loop {
        let item = sub
            .async_take()
            .await
            .map(|(m, _)| wrap(m))
            .map_err(Error::from);
        let failed = item.is_err();
        if tx.send(item).await.is_err() {
            return;
        }
        if failed {
            // A reader that keeps failing must not spin the executor.
            smol::Timer::after(Duration::from_millis(10)).await;
        }
    }
}

struct Outputs {
    cmd: Publisher<Twist>,
    goal: Publisher<PoseStamped>,
    status: Publisher<DiagnosticStatus>,
    diagnostics: Publisher<DiagnosticArray>,
    belief: Publisher<OccupancyGrid>,
}

impl Outputs {
    /// Publishes `e`; a failure (a slow reliable reader, say) is returned, not fatal.
    fn publish(&self, e: &Emitted) -> Result<()> {
        match &e.output {
            Output::Cmd(m) => self.cmd.publish(*m).map_err(Error::dds),
            Output::Goal(m) => self.goal.publish(m.clone()).map_err(Error::dds),
            Output::Status(m) => {
                // Also as the standard diagnostics array, for rqt_robot_monitor and the
                // diagnostic aggregator.
                self.diagnostics
                    .publish(DiagnosticArray::of(m, e.time_ns))
                    .map_err(Error::dds)?;
                self.status.publish(m.clone()).map_err(Error::dds)
            }
            Output::Belief(m) => self.belief.publish(m.clone()).map_err(Error::dds),
        }
    }
}

enum Event {
    Message(Result<Input>),
    Timer,
    Closed,
}

/// Runs `bridge` live until its search ends or a bound is reached. `policy_file` and
/// `resume_state` are the bytes the recording carries for its replay.
pub fn run_live(
    mut bridge: Bridge,
    policy_file: Option<&[u8]>,
    resume_state: Option<&[u8]>,
    opts: &LiveOptions,
) -> Result<LiveReport> {
    let started = Instant::now();
    let (_context, mut node) = new_node(opts.domain, opts.network, "plume_bridge")?;
    let topics = &opts.topics;
    let config = bridge.config().clone();
    let executor = LocalExecutor::new();
    let (tx, rx) = smol::channel::unbounded();
    // Only what the configuration uses is subscribed.
    struct Subscribe<'n, 'e> {
        node: &'n mut Node,
        topics: &'n Topics,
        executor: &'n LocalExecutor<'e>,
        tx: smol::channel::Sender<Result<Input>>,
    }
    impl InputVisitor for Subscribe<'_, '_> {
        type Output = Result<()>;
        fn visit<M: InputMessage>(self, kind: InputKind, wrap: fn(M) -> Input) -> Result<()> {
            let sub = subscribe::<M>(self.node, kind.topic(self.topics))?;
            self.executor.spawn(forward(sub, wrap, self.tx)).detach();
            Ok(())
        }
    }
    for kind in InputKind::ALL.iter().filter(|k| k.is_used(&config)) {
        kind.visit(Subscribe {
            node: &mut node,
            topics,
            executor: &executor,
            tx: tx.clone(),
        })?;
    }
    drop(tx);
    // The belief is latched (transient local, depth 1), as rviz's map display expects.
    let latched = QosProfile::publisher_default()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let outputs = Outputs {
        cmd: advertise(&mut node, &topics.cmd_vel)?,
        goal: advertise(&mut node, &topics.goal)?,
        status: advertise(&mut node, &topics.status)?,
        diagnostics: advertise(&mut node, DIAGNOSTICS_TOPIC)?,
        belief: advertise_with(&mut node, &topics.belief, latched)?,
    };
    executor.spawn(node.spinner()?.spin()).detach();

    let clock = Clock::new();
    let mut recorder: Option<Recorder> = None;
    let mut report = LiveReport {
        end: None,
        steps: 0,
        inputs: 0,
        outputs: 0,
        publish_failures: 0,
        wall_s: 0.0,
        counters: Default::default(),
        history: Vec::new(),
    };
    let stop_requested = || {
        opts.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    };
    let publish = |e: &Emitted, report: &mut LiveReport| {
        report.outputs += 1;
        if let Err(why) = outputs.publish(e) {
            if report.publish_failures == 0 {
                eprintln!(
                    "plume-bridge: warning: publishing failed ({why}); counting further failures"
                );
            }
            report.publish_failures += 1;
        }
    };
    let main = async {
        if let Some(limit) = opts.wait_for_subscriber {
            let until = Instant::now() + limit;
            while outputs.cmd.get_subscription_count(&node) == 0 {
                crate::error::ensure!(
                    Instant::now() < until,
                    "no subscriber on {} within {limit:?}",
                    topics.cmd_vel
                );
                smol::Timer::after(Duration::from_millis(10)).await;
            }
        }
        let start_ns = clock.now();
        if let Some(path) = &opts.record {
            let info = SessionInfo {
                config: config.clone(),
                topics: topics.clone(),
                start_ns,
                recorder: format!("plume-bridge {}", env!("CARGO_PKG_VERSION")),
            };
            recorder = Some(Recorder::create(path, &info, policy_file, resume_state)?);
        }
        let mut pending = bridge.start(start_ns);
        let mut shown = 0;
        loop {
            for e in pending.drain(..) {
                publish(&e, &mut report);
                if let Some(rec) = recorder.as_mut() {
                    rec.record_output(topics, &e)?;
                }
            }
            if let (Some(path), Some(state)) = (&opts.state_file, bridge.take_saved_state()) {
                plume_host::fs::write_atomic(path, &state.encode()?)?;
            }
            // After every sniff: the recording is flushed, so a crash loses at most one step.
            if bridge.history().len() > shown {
                if let Some(rec) = recorder.as_mut() {
                    rec.end_step()?;
                }
                for v in &bridge.history()[shown..] {
                    if opts.verbose {
                        eprintln!("step {:>4}  cell {}  {}", v.step, v.cell, v.outcome);
                    }
                }
                shown = bridge.history().len();
            }
            if bridge.end().is_some()
                || stop_requested()
                || opts.max_duration.is_some_and(|d| started.elapsed() >= d)
                || opts.max_inputs.is_some_and(|n| report.inputs >= n)
            {
                break;
            }
            // Wake for the next deadline, and at least every 50 ms to check the bounds.
            let poll = Instant::now() + Duration::from_millis(50);
            let wake = bridge
                .next_deadline()
                .map_or(poll, |d| clock.instant_of(d).min(poll));
            let event = smol::future::or(
                rx.recv().map(|r| r.map_or(Event::Closed, Event::Message)),
                async {
                    smol::Timer::at(wake).await;
                    Event::Timer
                },
            )
            .await;
            let now = clock.now();
            match event {
                Event::Message(Ok(input)) => {
                    report.inputs += 1;
                    if let Some(rec) = recorder.as_mut() {
                        rec.record_input(topics, now, &input)?;
                    }
                    pending = bridge.handle(now, input);
                }
                Event::Message(Err(_)) => bridge.malformed(),
                Event::Timer => pending = bridge.advance(now),
                Event::Closed => break,
            }
        }
        Ok::<(), crate::error::Error>(())
    };
    // A panic in the loop must not skip the stop below: it is caught, and re-raised after.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        smol::block_on(executor.run(main))
    }));
    // However the loop ended (a bound, a signal, an error, a panic) before the search did, the
    // robot is stopped, at the last logical time: a replay, which runs to the last recorded
    // time, then fires no timer the live run did not, and expects exactly these commands.
    if bridge.end().is_none() {
        for e in bridge.halt() {
            publish(&e, &mut report);
            if let Some(rec) = recorder.as_mut() {
                // Best effort: the recorder may be what failed.
                let _ = rec.record_output(topics, &e);
            }
        }
    }
    // Let the reliable writers deliver the final stop before the participant goes.
    smol::block_on(executor.run(smol::Timer::after(Duration::from_millis(200))));
    let finished = recorder.map(Recorder::finish);
    let result = match result {
        Ok(r) => r,
        Err(panic) => std::panic::resume_unwind(panic),
    };
    result?;
    if let Some(f) = finished {
        f?;
    }
    report.end = bridge.end().cloned();
    report.steps = bridge.step();
    report.counters = *bridge.counters();
    report.history = bridge.history().to_vec();
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}
