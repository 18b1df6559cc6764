//! Replay: a recording's inputs through the same [`Bridge`] as live, without DDS and as fast
//! as the machine goes, comparing the motion commands it emits with the recorded ones.
//!
//! Inputs are fed at their recorded log times and deadlines fire in between, exactly as in the
//! live loop; after the last message the clock runs on to the recording's last log time, so
//! commands a live timer produced after the last input are replayed too.

use std::path::Path;

use crate::error::{Context as _, Error, Result, bail};

use crate::inputs::InputKind;
use crate::logic::{Bridge, BridgeConfig, End, Output, SavedState, resolve_policy};
use crate::mcap_io::{
    POLICY_ATTACHMENT, RESUME_ATTACHMENT, RecordedMessage, Recorder, Session, SessionInfo, Topics,
};
use crate::msgs;

/// What a replay found.
#[derive(Clone, Debug)]
pub struct ReplayReport {
    /// Input messages fed.
    pub inputs: usize,
    /// Recorded commands compared (all matched).
    pub commands_compared: usize,
    /// Commands the replay emitted.
    pub commands_emitted: usize,
    /// Whether the recording had plume's metadata (and so commands to compare against).
    pub compared: bool,
    /// Outputs the replay produced.
    pub outputs: usize,
    /// How the replayed search ended.
    pub end: Option<End>,
    /// Moves made.
    pub steps: u32,
    /// Recorded span, s.
    pub recorded_s: f64,
    /// Replay wall time, s.
    pub wall_s: f64,
    /// Messages skipped: not an input, not cdr, or undecodable.
    pub skipped: usize,
    /// Inputs of a kind the configuration does not use (GasSensor readings when it reads
    /// Float32, say), by topic: fed, and ignored by the search. A replay whose readings all
    /// land here ran with the wrong `--sensor` or `--position`.
    pub unused: std::collections::BTreeMap<String, usize>,
    /// The replayed bridge's rejection counters.
    pub counters: crate::hits::Counters,
    /// Every command the replay emitted, in order: what the search would have sent the robot
    /// (for a bag from another tool, the only way to see them besides `--record`).
    pub commands: Vec<ReplayedCommand>,
}

/// A command the replay emitted.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReplayedCommand {
    /// Its logical time, ns.
    pub time_ns: u64,
    /// The topic it goes out on.
    pub topic: String,
    /// What it says.
    #[serde(flatten)]
    pub command: CommandKind,
}

/// A motion command, as numbers.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandKind {
    /// A velocity (`geometry_msgs/Twist`): m/s along the map's axes, rad/s about z.
    Twist {
        /// Linear velocity, x and y, m/s.
        linear: [f64; 2],
        /// Angular velocity about z, rad/s.
        angular_z: f64,
    },
    /// A goal (`geometry_msgs/PoseStamped`): a position in `frame`, m.
    Goal {
        /// Position, x and y, m.
        position: [f64; 2],
        /// Its frame.
        frame: String,
    },
}

/// A replayed command that differs from the recording.
#[derive(Debug, thiserror::Error)]
#[error(
    "divergence at command {index} on {topic} (log time {time_ns} ns, after input {inputs}): recorded {recorded}, replayed {replayed}"
)]
pub struct Divergence {
    /// The command topic.
    pub topic: String,
    /// 0-based index among that topic's commands.
    pub index: usize,
    /// Log time of the command (the replayed one when the recording has none).
    pub time_ns: u64,
    /// Inputs fed before it.
    pub inputs: usize,
    /// The recorded command.
    pub recorded: String,
    /// The replayed one.
    pub replayed: String,
}

/// A recording damaged part-way: replayed up to the damage.
#[derive(Debug, thiserror::Error)]
#[error(
    "recording damaged: {damage}; replayed the {inputs} readable inputs and {commands} commands without divergence"
)]
pub struct Damaged {
    /// What is wrong.
    pub damage: String,
    /// Inputs replayed.
    pub inputs: usize,
    /// Commands compared.
    pub commands: usize,
}

/// How to run a recording without plume metadata (a bag from another tool).
#[derive(Clone, Debug)]
pub struct Fallback {
    /// Parameters to run it with.
    pub config: BridgeConfig,
    /// Topics to read.
    pub topics: Topics,
    /// Policy file bytes, if the policy is a file.
    pub policy_file: Option<Vec<u8>>,
}

#[derive(Clone, Debug, PartialEq)]
enum Command {
    Cmd(msgs::Twist),
    Goal(msgs::PoseStamped),
}

impl Command {
    fn kind(&self) -> CommandKind {
        match self {
            Command::Cmd(t) => CommandKind::Twist {
                linear: [t.linear.x, t.linear.y],
                angular_z: t.angular.z,
            },
            Command::Goal(g) => CommandKind::Goal {
                position: [g.pose.position.x, g.pose.position.y],
                frame: g.header.frame_id.clone(),
            },
        }
    }
}

impl std::fmt::Display for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Command::Cmd(t) => write!(
                f,
                "Twist(linear {:.6}, {:.6}, {:.6}; angular z {:.6})",
                t.linear.x, t.linear.y, t.linear.z, t.angular.z
            ),
            Command::Goal(g) => write!(
                f,
                "goal({:.6}, {:.6} in {:?})",
                g.pose.position.x, g.pose.position.y, g.header.frame_id
            ),
        }
    }
}

/// Replays `session`; `fallback` runs a recording without plume metadata (nothing to compare).
pub fn replay(session: &Session, fallback: Option<&Fallback>) -> Result<ReplayReport> {
    replay_into(session, fallback, None)
}

/// [`replay`], also recording the replayed search to `record` when given, as a live run would
/// have recorded it: every input fed and every output, with plume's metadata and the policy,
/// so that a bag from another tool becomes a plume recording, to view or to replay with
/// comparison. The file is written atomically; a replay that ends in a divergence or on damage
/// still writes it (what was replayed up to there, finished with its summary), any other
/// error writes nothing.
pub fn replay_recording(
    session: &Session,
    fallback: Option<&Fallback>,
    record: Option<&Path>,
) -> Result<ReplayReport> {
    let Some(path) = record else {
        return replay_into(session, fallback, None);
    };
    let mut verdict = None;
    plume_host::fs::write_atomic_with(path, |tmp| {
        match replay_into(session, fallback, Some(tmp)) {
            Err(e) if !matches!(e, Error::Divergence(_) | Error::Damaged(_)) => Err(e),
            outcome => {
                verdict = Some(outcome);
                Ok(())
            }
        }
    })?;
    verdict.expect("set when the file was written")
}

fn replay_into(
    session: &Session,
    fallback: Option<&Fallback>,
    record: Option<&Path>,
) -> Result<ReplayReport> {
    let started = std::time::Instant::now();
    let (config, topics, policy_bytes, start_ns) = match (&session.info, fallback) {
        (Some(info), _) => (
            info.config.clone(),
            info.topics.clone(),
            session.attachments.get(POLICY_ATTACHMENT).cloned(),
            Some(info.start_ns),
        ),
        (None, Some(f)) => (
            f.config.clone(),
            f.topics.clone(),
            f.policy_file.clone(),
            None,
        ),
        (None, None) => bail!(
            "the recording has no plume.session metadata: give the case, policy and topics to replay it with"
        ),
    };
    let policy = resolve_policy(&config, policy_bytes.clone()).context("the recording's policy")?;
    let resume = match session.attachments.get(RESUME_ATTACHMENT) {
        Some(bytes) => Some(SavedState::decode(bytes).context("the recording's resume state")?),
        None => None,
    };
    let mut bridge = Bridge::new(config.clone(), policy, resume)?;
    // The search starts at the recorded start, or, for a bag from another tool, at its first
    // message.
    let start_ns = start_ns.or(session.log_times.map(|(first, _)| first));
    let mut recorder = match record {
        Some(path) => Some(Recorder::create(
            path,
            &SessionInfo {
                config,
                topics: topics.clone(),
                start_ns: start_ns.unwrap_or(0),
                recorder: format!(
                    "plume-bridge {} (replay of another recording)",
                    env!("CARGO_PKG_VERSION")
                ),
            },
            policy_bytes.as_deref(),
            session
                .attachments
                .get(RESUME_ATTACHMENT)
                .map(Vec::as_slice),
        )?),
        None => None,
    };
    let result = run(
        session,
        &topics,
        &mut bridge,
        start_ns,
        &mut recorder,
        started,
    );
    let finished = recorder.map(Recorder::finish);
    let report = result?;
    if let Some(f) = finished {
        f.context("finishing the replay's recording")?;
    }
    Ok(report)
}

/// The replay proper: `bridge` fed `session`'s inputs, its outputs compared and recorded.
fn run(
    session: &Session,
    topics: &Topics,
    bridge: &mut Bridge,
    start_ns: Option<u64>,
    recorder: &mut Option<Recorder>,
    started: std::time::Instant,
) -> Result<ReplayReport> {
    let compare = session.info.is_some();
    let damaged = session.damage.is_some();

    // The recorded commands, per topic (twists, goals): each stream is compared in order;
    // between the two only the times matter (another writer may order a twist and a goal of
    // the same instant either way).
    let mut recorded: [Vec<(u64, Command)>; 2] = [Vec::new(), Vec::new()];
    if compare {
        for m in &session.messages {
            let (stream, cmd) = if m.topic == topics.cmd_vel {
                (0, msgs::decode::<msgs::Twist>(&m.payload).map(Command::Cmd))
            } else if m.topic == topics.goal {
                (
                    1,
                    msgs::decode::<msgs::PoseStamped>(&m.payload).map(Command::Goal),
                )
            } else {
                continue;
            };
            // A command that cannot be read would shift every comparison after it.
            let cmd = cmd.with_context(|| {
                format!(
                    "recorded command {} on {} at {} ns does not decode",
                    recorded[stream].len(),
                    m.topic,
                    m.log_time
                )
            })?;
            recorded[stream].push((m.log_time, cmd));
        }
    }
    let mut compared = [0usize; 2];

    let mut report = ReplayReport {
        inputs: 0,
        commands_compared: 0,
        commands_emitted: 0,
        compared: compare,
        outputs: 0,
        end: None,
        steps: 0,
        recorded_s: session.span_ns() as f64 * 1e-9,
        wall_s: 0.0,
        skipped: session.dropped,
        unused: Default::default(),
        counters: Default::default(),
        commands: Vec::new(),
    };
    let mut check = |emitted: Vec<crate::logic::Emitted>,
                     report: &mut ReplayReport,
                     recorder: &mut Option<Recorder>|
     -> Result<()> {
        for e in emitted {
            report.outputs += 1;
            if let Some(rec) = recorder.as_mut() {
                rec.record_output(topics, &e)?;
            }
            let (stream, replayed) = match e.output {
                Output::Cmd(t) => (0, Command::Cmd(t)),
                Output::Goal(g) => (1, Command::Goal(g)),
                _ => continue,
            };
            report.commands_emitted += 1;
            report.commands.push(ReplayedCommand {
                time_ns: e.time_ns,
                topic: [&topics.cmd_vel, &topics.goal][stream].clone(),
                command: replayed.kind(),
            });
            if !compare {
                continue;
            }
            let index = compared[stream];
            match recorded[stream].get(index) {
                Some((t, c)) if *c == replayed && *t == e.time_ns => {
                    compared[stream] += 1;
                    report.commands_compared += 1;
                }
                // A damaged recording ends early: past its last readable command there is
                // nothing to compare, and the damage is reported at the end.
                None if damaged => {}
                other => {
                    return Err(Divergence {
                        topic: [&topics.cmd_vel, &topics.goal][stream].clone(),
                        index,
                        time_ns: other.map_or(e.time_ns, |(t, _)| *t),
                        inputs: report.inputs,
                        recorded: other.map_or_else(
                            || "nothing more".to_owned(),
                            |(t, c)| format!("{c} at {t} ns"),
                        ),
                        replayed: format!("{replayed} at {} ns", e.time_ns),
                    }
                    .into());
                }
            }
        }
        Ok(())
    };

    if let Some(t) = start_ns {
        let out = bridge.start(t);
        check(out, &mut report, recorder)?;
    }
    // Inputs in log-time order (another writer's file may interleave topics out of order;
    // the bridge's own recordings are in order already, and the sort is stable).
    let mut inputs: Vec<&RecordedMessage> = session.messages.iter().collect();
    inputs.sort_by_key(|m| m.log_time);
    for m in inputs {
        if m.encoding != "cdr" {
            report.skipped += 1;
            continue;
        }
        let Some(kind) = InputKind::ALL.iter().copied().find(|k| {
            m.topic == k.topic(topics) && (m.schema.is_empty() || k.is_schema(&m.schema))
        }) else {
            report.skipped += 1;
            continue;
        };
        if !kind.is_used(bridge.config()) {
            *report.unused.entry(m.topic.clone()).or_default() += 1;
        }
        let input = kind.decode(&m.payload);
        match input {
            Ok(input) => {
                if let Some(rec) = recorder.as_mut() {
                    rec.record_input(topics, m.log_time, &input)?;
                }
                let sniffs = bridge.history().len();
                let out = bridge.handle(m.log_time, input);
                report.inputs += 1;
                check(out, &mut report, recorder)?;
                // A step ends as in the live loop: after the outputs of a completed sniff.
                if bridge.history().len() > sniffs
                    && let Some(rec) = recorder.as_mut()
                {
                    rec.end_step()?;
                }
            }
            Err(_) => {
                bridge.malformed();
                report.skipped += 1;
            }
        }
    }
    if let Some((_, last)) = session.log_times {
        let out = bridge.advance(last);
        check(out, &mut report, recorder)?;
    }
    // A live run stopped before its search ended (a bound, a signal) sent the bridge's halt
    // commands last: expected here too, exactly. A bag from another tool ends the same way:
    // these are the commands a live run over it would have sent last.
    if bridge.end().is_none() {
        let out = bridge.halt();
        check(out, &mut report, recorder)?;
    }
    report.end = bridge.end().cloned();
    report.steps = bridge.step();
    report.counters = *bridge.counters();
    report.wall_s = started.elapsed().as_secs_f64();
    if let Some(damage) = &session.damage {
        return Err(Damaged {
            damage: damage.clone(),
            inputs: report.inputs,
            commands: report.commands_compared,
        }
        .into());
    }
    for stream in 0..2 {
        if let Some((t, c)) = recorded[stream].get(compared[stream]) {
            return Err(Divergence {
                topic: [&topics.cmd_vel, &topics.goal][stream].clone(),
                index: compared[stream],
                time_ns: *t,
                inputs: report.inputs,
                recorded: format!("{c} at {t} ns"),
                replayed: "nothing more".to_owned(),
            }
            .into());
        }
    }
    Ok(report)
}
