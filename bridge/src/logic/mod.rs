//! The bridge's state machine: messages in, commands out, with no DDS and no clock of its own.
//!
//! A search as the robot lives it (the paper's POMDP, section 2): the robot stands in a cell
//! and sniffs for one window; the window's readings become a hit count `h` ([`crate::hits`]).
//! At the start cell it sniffs until a first detection `h0 >= 1` (the paper's `B0`, appendix
//! B.1), which gives `b0(h0)`; from then on the runtime updates the belief `b(s)` by Bayes'
//! rule after every window (`Belief::observe`), the policy picks a move `a`, the robot moves
//! one cell; repeat until a window says "source here" (found) or the case's `Tmax` steps pass
//! (gave up).
//!
//! Time enters only as the `now` (ns) given with each input. Timers (end of a dead-reckoned
//! move, end of a sniff window, sensor stall, the command refresh, the status heartbeat) are
//! deadlines that [`Bridge::advance`] fires at their own time, before any input that arrives
//! later. So the commands depend only on the inputs and their times: a live run and the replay
//! of its recording produce the same commands, at the same logical times.
//!
//! The current motion command is re-sent every `command_period_s` (robot bases stop when
//! `cmd_vel` goes quiet, and a lost stop must not leave the robot driving).

mod config;
mod state;
mod status;

/// The state machine's input messages ([`crate::inputs`]).
pub use crate::inputs::Input;
pub use config::{
    BridgeConfig, PositionSource, SIM_SENSOR_FRAME, SIM_SPEED_M_S, SIM_STALL_TIMEOUT_S,
    SIM_WINDOW_S, SensorInput, resolve_policy,
};
pub use state::{SavedState, StateFile};

use plume_host::policy::{Decider, PolicySpec};
use plume_host::rng::{Stream, stream};
use plume_runtime::belief::{BeliefError, KeptBelief};
use plume_runtime::case::Case;
use plume_runtime::file::CaseSpec;
use plume_runtime::grid::{Action, Cell};
use serde::{Deserialize, Serialize};

use crate::error::{Result, bail};
use crate::hits::{Counters, Rejection, Sniff, StampGuard, Window};
use crate::inputs::Role;
use crate::msgs::{
    DiagnosticStatus, Header, KeyValue, MapMetaData, OccupancyGrid, Pose, PoseStamped, Time, Twist,
};
use config::{MAX_TIME_NS, seconds_to_ns};

/// Heartbeats a clock jump may skip before they are coalesced into one.
const MAX_MISSED_HEARTBEATS: u64 = 10;
/// Consecutive readings stamped before the last accepted one after which the sensor's clock
/// is taken to have been reset (a driver restart, a switch to simulated time); or fewer, once
/// they have lasted half the stall timeout.
const STAMP_RESYNC_AFTER: u32 = 50;
/// How often a stop is re-sent before the bridge goes quiet on `cmd_vel`.
pub const STOP_RESENDS: u32 = 10;

/// An output message.
#[derive(Clone, Debug, PartialEq)]
pub enum Output {
    /// Velocity command.
    Cmd(Twist),
    /// The next cell as a goal pose.
    Goal(PoseStamped),
    /// Status.
    Status(DiagnosticStatus),
    /// The belief, scaled so that its maximum is 100.
    Belief(OccupancyGrid),
}

impl Output {
    /// Whether this is a motion command (what replays compare).
    pub fn is_command(&self) -> bool {
        matches!(self, Output::Cmd(_) | Output::Goal(_))
    }
}

/// An output and the logical time it was produced at.
#[derive(Clone, Debug, PartialEq)]
pub struct Emitted {
    /// ns.
    pub time_ns: u64,
    /// The message.
    pub output: Output,
}

/// How a search ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum End {
    /// A window at `cell` read the source's concentration after `steps` moves.
    Found {
        /// Where.
        cell: Cell,
        /// Moves made.
        steps: u32,
    },
    /// The search stopped without finding the source.
    GaveUp {
        /// Why.
        reason: String,
        /// Moves made.
        steps: u32,
    },
}

impl std::fmt::Display for End {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            End::Found { cell, steps } => write!(f, "source found at {cell} after {steps} steps"),
            End::GaveUp { reason, steps } => write!(f, "gave up after {steps} steps: {reason}"),
        }
    }
}

#[derive(Clone, Debug)]
enum Phase {
    /// Collecting one window's readings at the robot's cell.
    Sniffing(Window),
    /// Moving to `to`.
    Moving(Move),
    /// Resumed with a sniff already in the belief: the next move is decided on the first
    /// valid reading (so that a dead sensor does not send the robot off).
    Deciding,
    Done,
}

#[derive(Clone, Copy, Debug)]
struct Move {
    action: Action,
    to: Cell,
    /// Dead reckoning: when the move ends. Poses: when it is declared blocked. `None` while
    /// stalled.
    end_ns: Option<u64>,
    /// Poses: when the twist stops (`None` once stopped, or while stalled).
    coast_ns: Option<u64>,
    /// While stalled: what was left until `end_ns`, and until `coast_ns` (`None`: the twist
    /// had already stopped), so that the move resumes where it paused.
    remaining_ns: u64,
    coast_left_ns: Option<u64>,
}

/// How a status message's notice weighs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Severity {
    Info,
    Warn,
}

/// The bridge: one search.
pub struct Bridge {
    config: BridgeConfig,
    case: Case,
    /// The policy with its tables and memory, made once.
    decider: Decider<f64>,
    /// `None` until the first window (which gives `b0(h0)`); its agent is where it was last
    /// updated (its zero).
    belief: Option<KeptBelief<f64, Vec<f64>>>,
    agent: Option<Cell>,
    step: u32,
    total_hits: u64,
    last_hits: Option<usize>,
    p_next: f64,
    phase: Phase,
    stalled_since: Option<u64>,
    last_sensor_ns: Option<u64>,
    next_status_ns: Option<u64>,
    /// The twist in force, when it is next re-sent, and how often a stop was re-sent.
    command: Twist,
    next_command_ns: Option<u64>,
    stop_resends: u32,
    /// When the sensor's readings started coming stamped in the past.
    backwards_since: Option<u64>,
    sensor_guard: StampGuard,
    pose_guard: StampGuard,
    pose_cell: Option<Cell>,
    counters: Counters,
    notice: Option<(Severity, String)>,
    end: Option<End>,
    saved: Option<SavedState>,
    last_now_ns: u64,
    started: bool,
    history: Vec<Visit>,
    windows_without_detection: u64,
    /// Wall time of the last policy decision (for benchmarks only: never read by the logic).
    last_decision: std::time::Duration,
}

/// One sniff of the search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Visit {
    /// Moves made before it.
    pub step: u32,
    /// Where.
    pub cell: Cell,
    /// What it read.
    pub outcome: VisitOutcome,
}

/// What a sniff read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VisitOutcome {
    /// This many hits, used in the belief.
    Hits(usize),
    /// Hits impossible under the belief: the cell was excluded, the hits unused.
    Impossible(usize),
    /// The source.
    Found,
}

impl std::fmt::Display for VisitOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VisitOutcome::Hits(h) => write!(f, "hits {h}"),
            VisitOutcome::Impossible(h) => write!(f, "hits {h} (impossible: unused)"),
            VisitOutcome::Found => f.write_str("source"),
        }
    }
}

impl Bridge {
    /// A bridge for `config`, with the policy `policy` (see [`resolve_policy`]), optionally
    /// continuing `resume`.
    pub fn new(
        config: BridgeConfig,
        policy: PolicySpec<'static>,
        resume: Option<SavedState>,
    ) -> Result<Bridge> {
        config.validate()?;
        let case = config.case.case();
        let decider = Decider::new(policy, &case)?;
        let mut bridge = Bridge {
            agent: match config.position {
                PositionSource::DeadReckoning => Some(case.start()),
                PositionSource::Pose | PositionSource::Odometry => None,
            },
            config,
            case,
            decider,
            belief: None,
            step: 0,
            total_hits: 0,
            last_hits: None,
            p_next: 0.0,
            phase: Phase::Sniffing(Window::default()),
            stalled_since: None,
            last_sensor_ns: None,
            next_status_ns: None,
            command: Twist::STOP,
            next_command_ns: None,
            stop_resends: 0,
            backwards_since: None,
            sensor_guard: StampGuard::default(),
            pose_guard: StampGuard::default(),
            pose_cell: None,
            counters: Counters::default(),
            notice: None,
            end: None,
            saved: None,
            last_now_ns: 0,
            started: false,
            history: Vec::new(),
            windows_without_detection: 0,
            last_decision: std::time::Duration::ZERO,
        };
        if let Some(saved) = resume {
            bridge.restore(saved)?;
        }
        Ok(bridge)
    }

    fn restore(&mut self, saved: SavedState) -> Result<()> {
        if !saved.case.matches(&self.case) {
            bail!(
                "the saved state is for another case than {} ({}x{} grid)",
                self.config.case,
                self.case.grid().nx(),
                self.case.grid().ny()
            );
        }
        if saved.policy != self.decider.policy().name() {
            bail!(
                "the saved state was made with policy {:?}, not {:?}",
                saved.policy,
                self.decider.policy().name()
            );
        }
        let grid = self.case.grid();
        if !grid.contains(saved.agent) || !grid.contains(saved.belief_cell) {
            bail!(
                "the saved robot cell {} or belief cell {} is off the grid",
                saved.agent,
                saved.belief_cell
            );
        }
        if saved.step > self.case.t_max() {
            bail!(
                "the saved state is at step {}, past the case's Tmax {}",
                saved.step,
                self.case.t_max()
            );
        }
        if saved.belief.len() != grid.cells() {
            bail!(
                "the saved belief has {} cells, the grid {}",
                saved.belief.len(),
                grid.cells()
            );
        }
        // A saved belief is normalised: a far other total is damage, not rounding.
        let total: f64 = saved.belief.iter().sum();
        if total.is_finite() && (total - 1.0).abs() > 1e-6 {
            bail!("the saved belief sums to {total}, not 1: the state is damaged");
        }
        let belief = KeptBelief::from_storage_checked(grid, saved.belief_cell, saved.belief)
            .map_err(|e| crate::error::invalid!("the saved belief is invalid: {e}"))?;
        self.belief = Some(belief);
        self.agent = Some(saved.agent);
        self.step = saved.step;
        self.total_hits = saved.total_hits;
        self.counters = saved.counters;
        self.phase = match (&saved.end, saved.sniff_pending) {
            (Some(_), _) => Phase::Done,
            (None, true) => Phase::Sniffing(Window::default()),
            (None, false) => Phase::Deciding,
        };
        self.end = saved.end;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    /// The case.
    pub fn case(&self) -> &Case {
        &self.case
    }

    /// How the search ended, once it has.
    pub fn end(&self) -> Option<&End> {
        self.end.as_ref()
    }

    /// Moves made so far.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// The latest logical time handled, ns.
    pub fn now_ns(&self) -> u64 {
        self.last_now_ns
    }

    /// The rejection counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The belief, once the first window is in.
    pub fn belief(&self) -> Option<&[f64]> {
        self.belief.as_ref().map(KeptBelief::probabilities)
    }

    /// How long the last policy decision took (wall time; it does not influence the search).
    pub fn last_decision_time(&self) -> std::time::Duration {
        self.last_decision
    }

    /// The sniffs so far (since the start or the restart).
    pub fn history(&self) -> &[Visit] {
        &self.history
    }

    /// The state to persist, if it changed since the last call: the search as of its last
    /// sniff or arrival.
    pub fn take_saved_state(&mut self) -> Option<SavedState> {
        self.saved.take()
    }

    /// Starts the search at `now_ns`: stops the robot and publishes the status.
    pub fn start(&mut self, now_ns: u64) -> Vec<Emitted> {
        let mut out = Vec::new();
        if self.started {
            return out;
        }
        let now_ns = self.clock(now_ns);
        self.started = true;
        self.next_status_ns = Some(now_ns + seconds_to_ns(self.config.status_period_s));
        self.command(now_ns, Twist::STOP, &mut out);
        if matches!(self.phase, Phase::Deciding | Phase::Sniffing(_)) && self.belief.is_some() {
            self.note(Severity::Info, format!("resumed at step {}", self.step));
        }
        self.push_status(now_ns, &mut out);
        out
    }

    /// The earliest pending deadline.
    pub fn next_deadline(&self) -> Option<u64> {
        if !self.started || self.end.is_some() {
            return None;
        }
        [
            self.phase_deadline(),
            self.stall_deadline(),
            self.next_command_ns,
            self.next_status_ns,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn phase_deadline(&self) -> Option<u64> {
        match &self.phase {
            Phase::Moving(m) => [m.end_ns, m.coast_ns].into_iter().flatten().min(),
            Phase::Sniffing(w) if w.len() >= w.readings_needed(&self.config.hits) => w
                .opened_ns
                .map(|t| t + seconds_to_ns(self.config.hits.window_s)),
            _ => None,
        }
    }

    fn stall_deadline(&self) -> Option<u64> {
        match (self.stalled_since, self.last_sensor_ns) {
            (None, Some(t)) => Some(t + seconds_to_ns(self.config.stall_timeout_s)),
            _ => None,
        }
    }

    /// Fires every deadline up to `now_ns`, each at its own time.
    pub fn advance(&mut self, now_ns: u64) -> Vec<Emitted> {
        let now_ns = self.clock(now_ns);
        let mut out = Vec::new();
        self.advance_into(now_ns, &mut out);
        out
    }

    fn advance_into(&mut self, now_ns: u64, out: &mut Vec<Emitted>) {
        // Every firing moves its own deadline strictly later or clears it, so this ends.
        while let Some(t) = self.next_deadline().filter(|&t| t <= now_ns) {
            if self.phase_deadline() == Some(t) {
                self.fire_phase(t, out);
            } else if self.stall_deadline() == Some(t) {
                self.stall(t, out);
            } else if self.next_command_ns == Some(t) {
                // Re-sent, not re-decided: the command in force, as of its own period.
                let command = self.command;
                self.command(t, command, out);
            } else {
                let period = seconds_to_ns(self.config.status_period_s);
                // A clock that jumps far ahead (a suspended machine, a corrupt recording)
                // gets one heartbeat, not one per missed period.
                let behind = now_ns - t > MAX_MISSED_HEARTBEATS * period;
                self.next_status_ns = Some(if behind { now_ns } else { t } + period);
                self.push_status(t, out);
            }
        }
    }

    /// Logical time never goes backwards (an earlier `now` is taken as the latest seen) and
    /// stays below [`MAX_TIME_NS`].
    fn clock(&mut self, now_ns: u64) -> u64 {
        self.last_now_ns = self.last_now_ns.max(now_ns.min(MAX_TIME_NS));
        self.last_now_ns
    }

    /// Handles `input` received at `now_ns` (after the deadlines before it).
    pub fn handle(&mut self, now_ns: u64, input: Input) -> Vec<Emitted> {
        let mut out = Vec::new();
        if !self.started {
            out.extend(self.start(now_ns));
        }
        let now_ns = self.clock(now_ns);
        self.advance_into(now_ns, &mut out);
        if let Some(reading) = input.reading(&self.config.hits) {
            if input.kind().role() == Role::Sensor(self.config.sensor) {
                let ppm = match reading.header {
                    Some(header) => {
                        let ppm = self
                            .sensor_guard
                            .check(header, &self.config.hits.sensor_frame)
                            .and(reading.ppm);
                        if ppm.is_ok() {
                            self.sensor_guard.accept(header);
                        }
                        ppm
                    }
                    None => reading.ppm,
                };
                self.reading(now_ns, ppm, &mut out);
            }
            // Readings of a sensor not configured: not used.
        } else if let Some((header, pose, source)) = input.pose() {
            self.pose(now_ns, header, pose, source, &mut out);
        }
        out
    }

    /// Counts a payload that did not decode.
    pub fn malformed(&mut self) {
        self.counters.malformed += 1;
    }

    fn note(&mut self, severity: Severity, text: String) {
        // A warning is not overwritten by information before it is published.
        if severity == Severity::Warn || !matches!(self.notice, Some((Severity::Warn, _))) {
            self.notice = Some((severity, text));
        }
    }

    fn reading(&mut self, now_ns: u64, ppm: Result<f64, Rejection>, out: &mut Vec<Emitted>) {
        let ppm = match ppm {
            Ok(ppm) => ppm,
            Err(why) => {
                self.counters.reject(why);
                if why != Rejection::StampBackwards {
                    return;
                }
                let since = *self.backwards_since.get_or_insert(now_ns);
                let long = now_ns - since >= seconds_to_ns(self.config.stall_timeout_s / 2.0);
                if self.sensor_guard.backwards_run() >= STAMP_RESYNC_AFTER || long {
                    self.sensor_guard.resync();
                    self.backwards_since = None;
                    self.note(
                        Severity::Warn,
                        "readings keep coming stamped in the past: the sensor clock was reset, following it"
                            .to_owned(),
                    );
                }
                return;
            }
        };
        self.backwards_since = None;
        if self.end.is_some() {
            self.counters.ignored += 1;
            return;
        }
        self.last_sensor_ns = Some(now_ns);
        if let Some(since) = self.stalled_since.take() {
            self.resume_from_stall(now_ns, since, out);
        }
        match &mut self.phase {
            Phase::Sniffing(window) if self.agent.is_some() => {
                window.push(now_ns, ppm);
                self.counters.accepted += 1;
            }
            Phase::Deciding => {
                self.counters.ignored += 1;
                self.decide(now_ns, out);
                return;
            }
            _ => self.counters.ignored += 1,
        }
        // A window kept open for its minimum count closes on the reading that completes it.
        if self.phase_deadline().is_some_and(|t| t <= now_ns) {
            self.fire_phase(now_ns, out);
        }
    }

    fn pose(
        &mut self,
        now_ns: u64,
        header: &Header,
        pose: &Pose,
        kind: PositionSource,
        out: &mut Vec<Emitted>,
    ) {
        if kind != self.config.position {
            // Not the configured position source: not an error, just not used.
            return;
        }
        let checked = self.pose_guard.check(header, &self.config.map_frame);
        let cell = checked.ok().and_then(|()| {
            self.config
                .frame
                .cell_of(self.case.grid(), pose.position.x, pose.position.y)
        });
        let Some(cell) = cell else {
            self.counters.pose_rejected += 1;
            if checked == Err(Rejection::StampBackwards)
                && self.pose_guard.backwards_run() >= STAMP_RESYNC_AFTER
            {
                self.pose_guard.resync();
            }
            return;
        };
        self.pose_guard.accept(header);
        self.pose_cell = Some(cell);
        if self.agent.is_none() {
            self.agent = Some(cell);
        }
        if let Phase::Moving(m) = self.phase
            && cell == m.to
        {
            self.arrive(now_ns, cell, out);
        }
    }

    fn fire_phase(&mut self, t: u64, out: &mut Vec<Emitted>) {
        match std::mem::replace(&mut self.phase, Phase::Done) {
            Phase::Sniffing(window) => self.close_window(t, &window, out),
            Phase::Moving(mut m) if m.coast_ns == Some(t) && m.end_ns != Some(t) => {
                // Poses: the twist has run its course; wait for the pose to confirm.
                m.coast_ns = None;
                self.phase = Phase::Moving(m);
                self.command(t, Twist::STOP, out);
            }
            Phase::Moving(m) => match self.config.position {
                PositionSource::DeadReckoning => self.arrive(t, m.to, out),
                PositionSource::Pose | PositionSource::Odometry => {
                    let here = self.pose_cell.or(self.agent).unwrap_or(m.to);
                    self.note(
                        Severity::Warn,
                        format!("move to {} blocked; sniffing at {here}", m.to),
                    );
                    self.arrive(t, here, out);
                }
            },
            phase => self.phase = phase,
        }
    }

    fn arrive(&mut self, t: u64, cell: Cell, out: &mut Vec<Emitted>) {
        self.command(t, Twist::STOP, out);
        self.agent = Some(cell);
        self.step = self.step.saturating_add(1);
        self.phase = Phase::Sniffing(Window::default());
        self.snapshot(cell, true);
    }

    /// Emits `twist` as the command in force (when twists are published) and schedules its
    /// re-sending: a moving twist for as long as it is in force (a move is bounded), a stop
    /// [`STOP_RESENDS`] times, then the bridge goes quiet on `cmd_vel` (so that a teleoperator
    /// is not fought, and a clock jump costs a bounded number of messages).
    fn command(&mut self, t: u64, twist: Twist, out: &mut Vec<Emitted>) {
        let repeat = self.command == twist && self.next_command_ns == Some(t);
        self.stop_resends = match (twist.is_stop(), repeat) {
            (true, true) => self.stop_resends + 1,
            _ => 0,
        };
        self.command = twist;
        self.next_command_ns = None;
        if self.config.publish_twist {
            emit(out, t, Output::Cmd(twist));
            if !twist.is_stop() || self.stop_resends < STOP_RESENDS {
                self.next_command_ns = Some(t + seconds_to_ns(self.config.command_period_s));
            }
        }
    }

    /// Stops the robot: a zero twist, or without twists a goal on the cell it stands in (a
    /// navigation stack following goals then holds there).
    fn hold(&mut self, t: u64, out: &mut Vec<Emitted>) {
        if self.config.publish_twist {
            self.command(t, Twist::STOP, out);
        } else if let Some(cell) = self.pose_cell.or(self.agent)
            && self.config.publish_goal
        {
            emit(
                out,
                t,
                Output::Goal(PoseStamped {
                    header: self.header(t),
                    pose: self.config.frame.pose(cell),
                }),
            );
        }
    }

    /// The commands that stop the robot now, for a run that ends before its search does (a
    /// bound, a signal, an error): what the node sends last and a replay expects last.
    pub fn halt(&mut self) -> Vec<Emitted> {
        let mut out = Vec::new();
        let t = self.last_now_ns;
        self.hold(t, &mut out);
        self.next_command_ns = None;
        out
    }

    fn stall(&mut self, t: u64, out: &mut Vec<Emitted>) {
        self.stalled_since = Some(t);
        self.counters.stalls = self.counters.stalls.saturating_add(1);
        self.hold(t, out);
        match &mut self.phase {
            Phase::Moving(m) => {
                if let Some(end) = m.end_ns {
                    m.remaining_ns = end.saturating_sub(t);
                }
                m.coast_left_ns = m.coast_ns.map(|c| c.saturating_sub(t));
                m.end_ns = None;
                m.coast_ns = None;
            }
            // Readings from before the dropout are not trusted with the ones after it.
            Phase::Sniffing(window) => *window = Window::default(),
            _ => {}
        }
        self.note(
            Severity::Warn,
            format!(
                "no valid sensor reading for {} s: robot stopped",
                self.config.stall_timeout_s
            ),
        );
        self.push_status(t, out);
    }

    fn resume_from_stall(&mut self, t: u64, since: u64, out: &mut Vec<Emitted>) {
        let config = &self.config;
        if let Phase::Moving(m) = &mut self.phase {
            // The move goes on where it paused: the same motion and waiting time left.
            m.end_ns = Some(t + m.remaining_ns.max(1));
            let drives = match config.position {
                PositionSource::DeadReckoning => true,
                PositionSource::Pose | PositionSource::Odometry => {
                    m.coast_ns = m.coast_left_ns.map(|left| t + left.max(1));
                    m.coast_ns.is_some()
                }
            };
            let twist = Twist {
                linear: config.frame.velocity(m.action, config.speed_m_s),
                ..Twist::STOP
            };
            if drives && config.publish_twist {
                self.command(t, twist, out);
            } else if config.publish_goal && !config.publish_twist {
                let to = m.to;
                emit(
                    out,
                    t,
                    Output::Goal(PoseStamped {
                        header: self.header(t),
                        pose: self.config.frame.pose(to),
                    }),
                );
            }
        }
        self.note(
            Severity::Info,
            format!("sensor data back after {:.3} s", (t - since) as f64 * 1e-9),
        );
        self.push_status(t, out);
    }

    fn close_window(&mut self, t: u64, window: &Window, out: &mut Vec<Emitted>) {
        let Some(cell) = self.agent else {
            self.phase = Phase::Sniffing(Window::default());
            return;
        };
        match window.sniff(&self.config.hits, self.case.hit_values()) {
            Sniff::Found => {
                self.history.push(Visit {
                    step: self.step,
                    cell,
                    outcome: VisitOutcome::Found,
                });
                let end = End::Found {
                    cell,
                    steps: self.step,
                };
                self.finish(t, end, out);
            }
            Sniff::Hits(0) if self.belief.is_none() => {
                // The search starts at the first detection (paper, appendix B.1: B0 is the
                // set of beliefs after h0 >= 1 hits at the start): until then, sniff again.
                self.windows_without_detection += 1;
                self.phase = Phase::Sniffing(Window::default());
                self.push_status(t, out);
            }
            Sniff::Hits(h) => {
                let outcome = match self.update(cell, h) {
                    Ok(outcome) => outcome,
                    Err(reason) => {
                        let steps = self.step;
                        self.finish(t, End::GaveUp { reason, steps }, out);
                        return;
                    }
                };
                self.history.push(Visit {
                    step: self.step,
                    cell,
                    outcome,
                });
                self.push_belief(t, out);
                if self.step >= self.case.t_max() {
                    let reason = format!("Tmax = {} steps reached", self.case.t_max());
                    let steps = self.step;
                    self.finish(t, End::GaveUp { reason, steps }, out);
                    return;
                }
                self.decide(t, out);
            }
        }
    }

    /// Bayes' rule with `h` hits at `cell`. An observation impossible under the belief
    /// excludes the cell without using the hits (the source is not there: the robot stands on
    /// it and did not read the source's concentration); if the belief was certain of that
    /// very cell, it restarts from the uniform prior.
    fn update(&mut self, cell: Cell, h: usize) -> Result<VisitOutcome, String> {
        let grid = self.case.grid();
        let lik = self.decider.tables().likelihood();
        let first = self.belief.is_none();
        let mut belief = match self.belief.take() {
            Some(belief) => belief,
            None => KeptBelief::uniform(grid, cell, vec![0.0; grid.cells()])
                .map_err(|e| e.to_string())?,
        };
        let result = if first {
            // The uniform prior updated on the first sniff: `b0(h0)` when it is the start.
            belief.observe(&lik, cell, h).map(|_| ())
        } else {
            // Moved to `cell`, the belief has b(cell) zeroed and is renormalised: the "not
            // found here" factor `observe` applies anyway, so the update is unchanged. On
            // error `observe` leaves that excluded belief in place.
            belief
                .move_to(cell)
                .and_then(|()| belief.observe(&lik, cell, h).map(|_| ()))
        };
        let outcome = match result {
            Ok(()) => {
                if !first {
                    self.total_hits = self.total_hits.saturating_add(h as u64);
                }
                self.last_hits = Some(h);
                VisitOutcome::Hits(h)
            }
            Err(BeliefError::ImpossibleObservation | BeliefError::Underflow) => {
                self.counters.impossible += 1;
                self.note(
                    Severity::Warn,
                    format!(
                        "{h} hits at {cell} are impossible under the belief: cell excluded, hits unused"
                    ),
                );
                self.last_hits = None;
                VisitOutcome::Impossible(h)
            }
            Err(BeliefError::Empty) if !first => {
                // The belief was certain of this very cell, and the source is not here: the
                // model is wrong about this place. Start over from the uniform prior.
                self.counters.impossible += 1;
                belief.reset_uniform(cell).map_err(|e| e.to_string())?;
                self.note(
                    Severity::Warn,
                    format!(
                        "{h} hits at {cell} are impossible under the belief, which was certain of {cell}: belief reset to uniform"
                    ),
                );
                self.last_hits = None;
                VisitOutcome::Impossible(h)
            }
            Err(e) => {
                self.belief = (!first).then_some(belief);
                return Err(format!("belief update at {cell} refused: {e}"));
            }
        };
        self.belief = Some(belief);
        self.snapshot(cell, false);
        Ok(outcome)
    }

    /// Keeps the state to persist as it is now.
    fn snapshot(&mut self, cell: Cell, sniff_pending: bool) {
        if let Some(belief) = &self.belief {
            self.saved = Some(SavedState {
                case: CaseSpec::of(&self.case),
                policy: self.decider.policy().name().to_owned(),
                step: self.step,
                agent: cell,
                sniff_pending,
                belief_cell: belief.agent(),
                belief: belief.probabilities().to_vec(),
                total_hits: self.total_hits,
                counters: self.counters,
                end: self.end.clone(),
            });
        }
    }

    fn decide(&mut self, t: u64, out: &mut Vec<Emitted>) {
        let Some(cell) = self.agent else { return };
        let (action, p_next) = match self.choose(cell) {
            Ok(decision) => decision,
            Err(reason) => {
                let steps = self.step;
                self.finish(t, End::GaveUp { reason, steps }, out);
                return;
            }
        };
        self.p_next = p_next;
        let grid = self.case.grid();
        let to = grid.step_or_stay(cell, action);
        if to == cell {
            // An off-grid move (value networks may choose one): the robot stays, a step passes.
            self.note(
                Severity::Info,
                format!("{action} leaves the grid: staying at {cell}"),
            );
            self.step = self.step.saturating_add(1);
            self.phase = Phase::Sniffing(Window::default());
            self.snapshot(cell, true);
            self.push_status(t, out);
            return;
        }
        let twist = Twist {
            linear: self.config.frame.velocity(action, self.config.speed_m_s),
            ..Twist::STOP
        };
        self.command(t, twist, out);
        if self.config.publish_goal {
            emit(
                out,
                t,
                Output::Goal(PoseStamped {
                    header: self.header(t),
                    pose: self.config.frame.pose(to),
                }),
            );
        }
        let config = &self.config;
        let stalled = self.stalled_since.is_some();
        let (end_ns, coast_ns) = match config.position {
            PositionSource::DeadReckoning => (t + config.nominal_move_ns(), None),
            PositionSource::Pose | PositionSource::Odometry => (
                t + config.scaled_move_ns(config.move_timeout_factor),
                config
                    .publish_twist
                    .then(|| t + config.scaled_move_ns(config.coast_factor)),
            ),
        };
        self.phase = Phase::Moving(Move {
            action,
            to,
            end_ns: (!stalled).then_some(end_ns),
            coast_ns: coast_ns.filter(|_| !stalled),
            remaining_ns: end_ns - t,
            coast_left_ns: coast_ns.map(|c| c - t),
        });
        self.push_status(t, out);
    }

    /// The policy's move from `cell`, and the probability that it finds the source.
    fn choose(&mut self, cell: Cell) -> Result<(Action, f64), String> {
        let grid = self.case.grid();
        let belief = self.belief.as_mut().ok_or("no belief yet")?;
        // The robot stands at `cell`, and the source is not there.
        belief
            .move_to(cell)
            .map_err(|e| format!("belief refused: {e}"))?;
        let belief = belief.view();
        let rng = stream(self.config.seed, u64::from(self.step), Stream::Policy);
        let clock = std::time::Instant::now();
        let action = self
            .decider
            .choose(&belief, rng)
            .map_err(|e| format!("policy refused to decide: {e}"))?;
        self.last_decision = clock.elapsed();
        let p_next = belief.p_end(grid.step_or_stay(cell, action));
        Ok((action, p_next))
    }

    fn finish(&mut self, t: u64, end: End, out: &mut Vec<Emitted>) {
        self.hold(t, out);
        self.next_command_ns = None;
        let severity = match end {
            End::Found { .. } => Severity::Info,
            End::GaveUp { .. } => Severity::Warn,
        };
        self.notice = Some((severity, end.to_string()));
        self.end = Some(end);
        self.phase = Phase::Done;
        if let Some(cell) = self.agent {
            self.snapshot(cell, false);
        }
        self.push_status(t, out);
    }
}

fn emit(out: &mut Vec<Emitted>, time_ns: u64, output: Output) {
    out.push(Emitted { time_ns, output });
}
