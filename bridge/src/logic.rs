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
//! move, end of a sniff window, sensor stall, status heartbeat) are deadlines that
//! [`Bridge::advance`] fires at their own time, before any input that arrives later. So the
//! outputs depend only on the inputs and their times: a live run and the replay of its
//! recording produce the same commands, at the same logical times.

use anyhow::{Context as _, Result, bail};
use plume_runtime::belief::{Belief, BeliefError};
use plume_runtime::case::Case;
use plume_runtime::file::CaseSpec;
use plume_runtime::grid::{Action, Cell};
use plume_runtime::prior;
use plume_trainer::policies::{PolicySpec, Tables};
use plume_trainer::rng::{Stream, stream};
use serde::{Deserialize, Serialize};

use crate::geometry::GridFrame;
use crate::hits::{Counters, HitConfig, Sniff, StampGuard, Window, float_ppm, gas_sensor_ppm};
use crate::msgs::{
    DiagnosticStatus, Float32, GasSensor, Header, KeyValue, MapMetaData, OccupancyGrid, Odometry,
    Pose, PoseStamped, Time, Twist,
};

/// Where the robot's cell comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PositionSource {
    /// The bridge's own executed commands: a move lasts `cell_size / speed`.
    DeadReckoning,
    /// `geometry_msgs/PoseStamped` in the map frame.
    Pose,
    /// `nav_msgs/Odometry` in the map frame.
    Odometry,
}

/// Everything that decides the bridge's behaviour (recorded with every session, so that a
/// replay runs with exactly the parameters of the live run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeConfig {
    /// Case name (`plume eval`'s names).
    pub case: String,
    /// Heuristic name, or the policy file's name when a file's bytes are given.
    pub policy: String,
    /// Seed of randomised policies (random walk).
    pub seed: u64,
    /// Readings to hits.
    pub hits: HitConfig,
    /// The grid in the map frame.
    pub frame: GridFrame,
    /// The map frame poses must be in and outputs are stamped with.
    pub map_frame: String,
    /// Where the robot's cell comes from.
    pub position: PositionSource,
    /// Speed of a move, m/s.
    pub speed_m_s: f64,
    /// With poses: a move not completed after this many times its nominal duration is
    /// declared blocked, and the robot sniffs where it stands.
    pub move_timeout_factor: f64,
    /// No valid sensor message for this long (s) stops the robot until data returns.
    pub stall_timeout_s: f64,
    /// Status heartbeat period, s.
    pub status_period_s: f64,
    /// Also publish each target cell as a goal pose (nav2 style).
    pub publish_goal: bool,
}

impl BridgeConfig {
    /// The defaults for `case` and `policy`.
    pub fn new(case: &str, policy: &str) -> BridgeConfig {
        BridgeConfig {
            case: case.to_owned(),
            policy: policy.to_owned(),
            seed: 0,
            hits: HitConfig::default(),
            frame: GridFrame::default(),
            map_frame: "map".to_owned(),
            position: PositionSource::DeadReckoning,
            speed_m_s: 0.5,
            move_timeout_factor: 4.0,
            stall_timeout_s: 5.0,
            status_period_s: 1.0,
            publish_goal: true,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        self.hits.validate()?;
        self.frame.validate()?;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        anyhow::ensure!(positive(self.speed_m_s), "speed must be > 0 m/s");
        anyhow::ensure!(
            positive(self.move_timeout_factor) && self.move_timeout_factor >= 1.0,
            "move timeout factor must be >= 1"
        );
        anyhow::ensure!(
            positive(self.stall_timeout_s),
            "stall timeout must be > 0 s"
        );
        anyhow::ensure!(
            positive(self.status_period_s),
            "status period must be > 0 s"
        );
        Ok(())
    }

    fn nominal_move_ns(&self) -> u64 {
        seconds_to_ns(self.frame.cell_size_m / self.speed_m_s)
    }
}

/// Heartbeats a clock jump may skip before they are coalesced into one.
const MAX_MISSED_HEARTBEATS: u64 = 10;

fn seconds_to_ns(s: f64) -> u64 {
    (s * 1e9).round().clamp(0.0, u64::MAX as f64) as u64
}

/// An input message.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// A gas sensor reading.
    Gas(GasSensor),
    /// A concentration in ppm.
    Concentration(Float32),
    /// The robot's pose.
    Pose(PoseStamped),
    /// The robot's odometry (boxed: its covariances make it ten times larger than the rest).
    Odometry(Box<Odometry>),
}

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

/// What is persisted after every step, to continue a search after a restart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedState {
    /// The case the belief is over.
    pub case: CaseSpec,
    /// The policy's name.
    pub policy: String,
    /// Moves made.
    pub step: u32,
    /// The robot's cell after them.
    pub agent: Cell,
    /// `b(s)`, x-major (the runtime's order).
    pub belief: Vec<f64>,
    /// Hits counted since the start (not counting `h0`).
    pub total_hits: u64,
    /// Rejection counters.
    pub counters: Counters,
    /// Set once the search ended.
    pub end: Option<End>,
}

impl SavedState {
    /// The postcard encoding, with a format tag.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let mut out = SAVED_STATE_MAGIC.to_vec();
        out.extend(postcard::to_stdvec(self)?);
        Ok(out)
    }

    /// Decodes [`Self::encode`]'s bytes.
    pub fn decode(bytes: &[u8]) -> Result<SavedState> {
        let body = bytes
            .strip_prefix(SAVED_STATE_MAGIC.as_slice())
            .context("not a plume-bridge state file (bad magic)")?;
        postcard::from_bytes(body).context("corrupt plume-bridge state file")
    }
}

const SAVED_STATE_MAGIC: [u8; 8] = *b"PLUMEST1";

#[derive(Clone, Debug)]
enum Phase {
    /// Collecting one window's readings at the robot's cell.
    Sniffing(Window),
    /// Moving to `to`.
    Moving {
        action: Action,
        to: Cell,
        /// Dead reckoning: when the move ends; poses: when it is declared blocked. `None`
        /// while stalled.
        deadline_ns: Option<u64>,
        /// Dead reckoning: motion left when a stall paused the move.
        remaining_ns: u64,
    },
    /// Resumed from a saved state: the next move is decided at start.
    Deciding,
    Done,
}

/// The bridge: one search.
pub struct Bridge {
    config: BridgeConfig,
    case: Case,
    policy: PolicySpec,
    tables: Tables<f64>,
    scratch: Vec<f64>,
    scratch_f32: Vec<f32>,
    /// `None` until the first window (which gives `b0(h0)`).
    belief: Option<Vec<f64>>,
    agent: Option<Cell>,
    step: u32,
    total_hits: u64,
    last_hits: Option<usize>,
    p_next: f64,
    phase: Phase,
    stalled_since: Option<u64>,
    last_sensor_ns: Option<u64>,
    next_status_ns: Option<u64>,
    sensor_guard: StampGuard,
    pose_guard: StampGuard,
    pose_cell: Option<Cell>,
    counters: Counters,
    notice: Option<String>,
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
    /// Hits used (`None`: found there, or an impossible observation).
    pub hits: Option<usize>,
}

impl Bridge {
    /// A bridge for `config`, with the policy `policy` (see [`resolve_policy`]), optionally
    /// continuing `resume`.
    pub fn new(
        config: BridgeConfig,
        policy: PolicySpec,
        resume: Option<SavedState>,
    ) -> Result<Bridge> {
        config.validate()?;
        let case = plume_trainer::cases::case_by_name(&config.case)?;
        let tables = Tables::<f64>::new(&case)?;
        let scratch = vec![0.0; policy.scratch_len(&case)];
        let scratch_f32 = vec![0.0; policy.scratch_f32_len()];
        let mut bridge = Bridge {
            agent: match config.position {
                PositionSource::DeadReckoning => Some(case.start()),
                PositionSource::Pose | PositionSource::Odometry => None,
            },
            config,
            case,
            policy,
            tables,
            scratch,
            scratch_f32,
            belief: None,
            step: 0,
            total_hits: 0,
            last_hits: None,
            p_next: 0.0,
            phase: Phase::Sniffing(Window::default()),
            stalled_since: None,
            last_sensor_ns: None,
            next_status_ns: None,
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
        if saved.policy != self.policy.name() {
            bail!(
                "the saved state was made with policy {:?}, not {:?}",
                saved.policy,
                self.policy.name()
            );
        }
        let grid = self.case.grid();
        if !grid.contains(saved.agent) {
            bail!("the saved robot cell {} is off the grid", saved.agent);
        }
        let mut storage = saved.belief;
        if storage.len() != grid.cells() {
            bail!(
                "the saved belief has {} cells, the grid {}",
                storage.len(),
                grid.cells()
            );
        }
        Belief::from_storage_checked(grid, saved.agent, &mut storage)
            .map_err(|e| anyhow::anyhow!("the saved belief is invalid: {e}"))?;
        self.belief = Some(storage);
        self.agent = Some(saved.agent);
        self.step = saved.step;
        self.total_hits = saved.total_hits;
        self.counters = saved.counters;
        self.phase = if saved.end.is_some() {
            Phase::Done
        } else {
            Phase::Deciding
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

    /// The rejection counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The belief, once the first window is in.
    pub fn belief(&self) -> Option<&[f64]> {
        self.belief.as_deref()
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
    /// update (a restart continues with the decision that followed it).
    pub fn take_saved_state(&mut self) -> Option<SavedState> {
        self.saved.take()
    }

    /// Starts the search at `now_ns`: stops the robot, publishes the status, and (resumed)
    /// decides the next move.
    pub fn start(&mut self, now_ns: u64) -> Vec<Emitted> {
        let mut out = Vec::new();
        if self.started {
            return out;
        }
        let now_ns = self.clock(now_ns);
        self.started = true;
        self.next_status_ns = Some(now_ns + seconds_to_ns(self.config.status_period_s));
        emit(&mut out, now_ns, Output::Cmd(Twist::STOP));
        if matches!(self.phase, Phase::Deciding) {
            self.notice = Some(format!("resumed at step {}", self.step));
            self.decide(now_ns, &mut out);
        } else {
            self.push_status(now_ns, &mut out);
        }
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
            self.next_status_ns,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn phase_deadline(&self) -> Option<u64> {
        match &self.phase {
            Phase::Moving { deadline_ns, .. } => *deadline_ns,
            Phase::Sniffing(w) if w.len() >= self.config.hits.min_readings as usize => w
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
        while let Some(t) = self.next_deadline().filter(|&t| t <= now_ns) {
            if self.phase_deadline() == Some(t) {
                self.fire_phase(t, out);
            } else if self.stall_deadline() == Some(t) {
                self.stall(t, out);
            } else {
                let period = seconds_to_ns(self.config.status_period_s);
                // A clock that jumps far ahead (a suspended machine, a corrupt recording)
                // gets one heartbeat, not one per missed period.
                let behind = now_ns - t > MAX_MISSED_HEARTBEATS.saturating_mul(period);
                self.next_status_ns = Some(if behind { now_ns } else { t } + period);
                self.push_status(t, out);
            }
        }
    }

    /// Logical time never goes backwards: an earlier `now` is taken as the latest seen.
    fn clock(&mut self, now_ns: u64) -> u64 {
        self.last_now_ns = self.last_now_ns.max(now_ns);
        self.last_now_ns
    }

    /// Handles `input` received at `now_ns` (after the deadlines before it).
    pub fn handle(&mut self, now_ns: u64, input: Input) -> Vec<Emitted> {
        let now_ns = self.clock(now_ns);
        let mut out = Vec::new();
        if !self.started {
            out.extend(self.start(now_ns));
        }
        self.advance_into(now_ns, &mut out);
        match input {
            Input::Gas(msg) => {
                let ppm = self
                    .sensor_guard
                    .check(&msg.header, &self.config.hits.sensor_frame)
                    .and_then(|()| gas_sensor_ppm(&msg));
                self.reading(now_ns, ppm, &mut out);
            }
            Input::Concentration(msg) => self.reading(now_ns, float_ppm(msg.data), &mut out),
            Input::Pose(msg) => self.pose(
                now_ns,
                &msg.header,
                &msg.pose,
                PositionSource::Pose,
                &mut out,
            ),
            Input::Odometry(msg) => self.pose(
                now_ns,
                &msg.header,
                &msg.pose.pose,
                PositionSource::Odometry,
                &mut out,
            ),
        }
        out
    }

    /// Counts a payload that did not decode.
    pub fn malformed(&mut self) {
        self.counters.malformed += 1;
    }

    fn reading(
        &mut self,
        now_ns: u64,
        ppm: Result<f64, crate::hits::Rejection>,
        out: &mut Vec<Emitted>,
    ) {
        let ppm = match ppm {
            Ok(ppm) => ppm,
            Err(why) => {
                self.counters.reject(why);
                return;
            }
        };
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
        let cell = self
            .pose_guard
            .check(header, &self.config.map_frame)
            .ok()
            .and_then(|()| {
                self.config
                    .frame
                    .cell_of(self.case.grid(), pose.position.x, pose.position.y)
            });
        let Some(cell) = cell else {
            self.counters.pose_rejected += 1;
            return;
        };
        self.pose_cell = Some(cell);
        if self.agent.is_none() {
            self.agent = Some(cell);
        }
        if let Phase::Moving { to, .. } = self.phase
            && cell == to
        {
            self.arrive(now_ns, cell, out);
        }
    }

    fn fire_phase(&mut self, t: u64, out: &mut Vec<Emitted>) {
        match std::mem::replace(&mut self.phase, Phase::Done) {
            Phase::Sniffing(window) => self.close_window(t, &window, out),
            Phase::Moving { to, .. } => match self.config.position {
                PositionSource::DeadReckoning => self.arrive(t, to, out),
                PositionSource::Pose | PositionSource::Odometry => {
                    let here = self.pose_cell.or(self.agent).unwrap_or(to);
                    self.notice = Some(format!("move to {to} blocked; sniffing at {here}"));
                    self.arrive(t, here, out);
                }
            },
            phase => self.phase = phase,
        }
    }

    fn arrive(&mut self, t: u64, cell: Cell, out: &mut Vec<Emitted>) {
        emit(out, t, Output::Cmd(Twist::STOP));
        self.agent = Some(cell);
        self.step += 1;
        self.phase = Phase::Sniffing(Window::default());
    }

    fn stall(&mut self, t: u64, out: &mut Vec<Emitted>) {
        self.stalled_since = Some(t);
        self.counters.stalls += 1;
        emit(out, t, Output::Cmd(Twist::STOP));
        match &mut self.phase {
            Phase::Moving {
                deadline_ns,
                remaining_ns,
                ..
            } => {
                if self.config.position == PositionSource::DeadReckoning
                    && let Some(d) = *deadline_ns
                {
                    *remaining_ns = d.saturating_sub(t);
                }
                *deadline_ns = None;
            }
            // Readings from before the dropout are not trusted with the ones after it.
            Phase::Sniffing(window) => *window = Window::default(),
            _ => {}
        }
        self.notice = Some(format!(
            "no sensor data for {} s: robot stopped",
            self.config.stall_timeout_s
        ));
        self.push_status(t, out);
    }

    fn resume_from_stall(&mut self, t: u64, since: u64, out: &mut Vec<Emitted>) {
        let nominal = self.config.nominal_move_ns();
        let timeout = seconds_to_ns(nominal as f64 * 1e-9 * self.config.move_timeout_factor);
        if let Phase::Moving {
            action,
            deadline_ns,
            remaining_ns,
            ..
        } = &mut self.phase
        {
            *deadline_ns = Some(match self.config.position {
                PositionSource::DeadReckoning => t + (*remaining_ns).max(1),
                PositionSource::Pose | PositionSource::Odometry => t + timeout,
            });
            let v = self.config.frame.velocity(*action, self.config.speed_m_s);
            emit(
                out,
                t,
                Output::Cmd(Twist {
                    linear: v,
                    ..Twist::STOP
                }),
            );
        }
        self.notice = Some(format!(
            "sensor data back after {:.3} s",
            (t - since) as f64 * 1e-9
        ));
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
                    hits: None,
                });
                self.finish(
                    t,
                    End::Found {
                        cell,
                        steps: self.step,
                    },
                    out,
                );
            }
            Sniff::Hits(0) if self.belief.is_none() => {
                // The search starts at the first detection (paper, appendix B.1: B0 is the
                // set of beliefs after h0 >= 1 hits at the start): until then, sniff again.
                self.windows_without_detection += 1;
                self.phase = Phase::Sniffing(Window::default());
                self.push_status(t, out);
            }
            Sniff::Hits(h) => {
                if let Err(reason) = self.update(cell, h) {
                    self.finish(
                        t,
                        End::GaveUp {
                            reason,
                            steps: self.step,
                        },
                        out,
                    );
                    return;
                }
                self.history.push(Visit {
                    step: self.step,
                    cell,
                    hits: self.last_hits,
                });
                self.push_belief(t, out);
                if self.step >= self.case.t_max() {
                    let reason = format!("Tmax = {} steps reached", self.case.t_max());
                    self.finish(
                        t,
                        End::GaveUp {
                            reason,
                            steps: self.step,
                        },
                        out,
                    );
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
    fn update(&mut self, cell: Cell, h: usize) -> Result<(), String> {
        let grid = self.case.grid();
        let lik = self.tables.likelihood().map_err(|e| e.to_string())?;
        let first = self.belief.is_none();
        let mut storage = self
            .belief
            .take()
            .unwrap_or_else(|| vec![0.0; grid.cells()]);
        let result = if first {
            if cell == self.case.start() {
                prior::initial_belief(&self.case, &lik, h, &mut storage).map(|_| ())
            } else {
                Belief::uniform(grid, cell, &mut storage)
                    .and_then(|mut b| b.observe(&lik, cell, h).map(|_| ()))
            }
        } else {
            // Viewed at the new cell, the belief has b(cell) zeroed and is renormalised: the
            // "not found here" factor `observe` applies anyway, so the update is unchanged.
            // On error `observe` leaves that excluded belief in place.
            Belief::from_storage_checked(grid, cell, &mut storage)
                .and_then(|mut b| b.observe(&lik, cell, h).map(|_| ()))
        };
        match result {
            Ok(()) => {
                if !first {
                    self.total_hits += h as u64;
                }
                self.last_hits = Some(h);
            }
            Err(BeliefError::ImpossibleObservation | BeliefError::Underflow) => {
                self.counters.impossible += 1;
                self.notice = Some(format!(
                    "{h} hits at {cell} are impossible under the belief: cell excluded, hits unused"
                ));
                self.last_hits = None;
            }
            Err(BeliefError::Empty) if !first => {
                // The belief was certain of this very cell, and the source is not here: the
                // model is wrong about this place. Start over from the uniform prior.
                self.counters.impossible += 1;
                Belief::uniform(grid, cell, &mut storage).map_err(|e| e.to_string())?;
                self.notice = Some(format!(
                    "{h} hits at {cell} are impossible under the belief, which was certain of {cell}: belief reset to uniform"
                ));
                self.last_hits = None;
            }
            Err(e) => {
                self.belief = (!first).then_some(storage);
                return Err(format!("belief update at {cell} refused: {e}"));
            }
        }
        self.belief = Some(storage);
        self.snapshot(cell);
        Ok(())
    }

    /// Keeps the state to persist as it is now (after an update, or at the end).
    fn snapshot(&mut self, cell: Cell) {
        if let Some(belief) = &self.belief {
            self.saved = Some(SavedState {
                case: CaseSpec::of(&self.case),
                policy: self.policy.name().to_owned(),
                step: self.step,
                agent: cell,
                belief: belief.clone(),
                total_hits: self.total_hits,
                counters: self.counters,
                end: self.end.clone(),
            });
        }
    }

    fn decide(&mut self, t: u64, out: &mut Vec<Emitted>) {
        let Some(cell) = self.agent else { return };
        let decision = self.choose(cell);
        let action = match decision {
            Ok(a) => a,
            Err(reason) => {
                self.finish(
                    t,
                    End::GaveUp {
                        reason,
                        steps: self.step,
                    },
                    out,
                );
                return;
            }
        };
        let grid = self.case.grid();
        let to = grid.step_or_stay(cell, action);
        self.p_next = self.belief.as_ref().map_or(0.0, |b| b[grid.index(to)]);
        if to == cell {
            // An off-grid move (value networks may choose one): the robot stays, a step passes.
            self.notice = Some(format!("{action} leaves the grid: staying at {cell}"));
            self.step += 1;
            self.phase = Phase::Sniffing(Window::default());
            self.push_status(t, out);
            return;
        }
        let velocity = self.config.frame.velocity(action, self.config.speed_m_s);
        emit(
            out,
            t,
            Output::Cmd(Twist {
                linear: velocity,
                ..Twist::STOP
            }),
        );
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
        let nominal = self.config.nominal_move_ns();
        let deadline = match self.config.position {
            PositionSource::DeadReckoning => nominal,
            PositionSource::Pose | PositionSource::Odometry => {
                seconds_to_ns(nominal as f64 * 1e-9 * self.config.move_timeout_factor)
            }
        };
        self.phase = Phase::Moving {
            action,
            to,
            deadline_ns: if self.stalled_since.is_some() {
                None
            } else {
                Some(t + deadline)
            },
            remaining_ns: nominal,
        };
        self.push_status(t, out);
    }

    fn choose(&mut self, cell: Cell) -> Result<Action, String> {
        let grid = self.case.grid();
        let lik = self.tables.likelihood().map_err(|e| e.to_string())?;
        let storage = self.belief.as_mut().ok_or("no belief yet")?;
        let belief = Belief::from_storage_checked(grid, cell, storage)
            .map_err(|e| format!("belief refused: {e}"))?;
        let rng = stream(self.config.seed, u64::from(self.step), Stream::Policy);
        let clock = std::time::Instant::now();
        let mut policy = self
            .policy
            .instantiate(lik, &mut self.scratch, &mut self.scratch_f32, rng)
            .map_err(|e| format!("policy: {e}"))?;
        let action = policy
            .choose(&belief)
            .map_err(|e| format!("policy refused to decide: {e}"));
        self.last_decision = clock.elapsed();
        action
    }

    fn finish(&mut self, t: u64, end: End, out: &mut Vec<Emitted>) {
        emit(out, t, Output::Cmd(Twist::STOP));
        self.notice = Some(end.to_string());
        self.end = Some(end);
        self.phase = Phase::Done;
        if let Some(cell) = self.agent {
            self.snapshot(cell);
        }
        self.push_status(t, out);
    }

    fn header(&self, t: u64) -> Header {
        Header {
            stamp: Time::from_nanos(t),
            frame_id: self.config.map_frame.clone(),
        }
    }

    fn state_name(&self) -> &'static str {
        match (&self.end, self.stalled_since, &self.phase) {
            (Some(End::Found { .. }), ..) => "found",
            (Some(End::GaveUp { .. }), ..) => "gave_up",
            (None, Some(_), _) => "stalled",
            (None, None, Phase::Moving { .. }) => "moving",
            (None, None, _) if self.agent.is_none() => "waiting_for_pose",
            (None, None, _) if self.last_sensor_ns.is_none() => "waiting_for_sensor",
            (None, None, _) if self.belief.is_none() => "waiting_for_detection",
            _ => "sniffing",
        }
    }

    fn push_status(&mut self, t: u64, out: &mut Vec<Emitted>) {
        let state = self.state_name();
        let level = match state {
            "gave_up" => DiagnosticStatus::ERROR,
            "stalled" => DiagnosticStatus::WARN,
            _ if self
                .notice
                .as_deref()
                .is_some_and(|n| n.contains("impossible")) =>
            {
                DiagnosticStatus::WARN
            }
            _ => DiagnosticStatus::OK,
        };
        let (entropy, p_max) = match &self.belief {
            Some(b) => {
                let entropy: f64 = b
                    .iter()
                    .filter(|&&p| p > 1e-10)
                    .map(|&p| -p * p.log2())
                    .sum();
                (entropy, b.iter().copied().fold(0.0, f64::max))
            }
            None => (f64::NAN, f64::NAN),
        };
        let c = &self.counters;
        let cell = self
            .agent
            .map_or_else(|| "unknown".to_owned(), |c| c.to_string());
        let values = [
            ("state", state.to_owned()),
            ("step", self.step.to_string()),
            ("cell", cell),
            (
                "last_hits",
                self.last_hits.map_or_else(String::new, |h| h.to_string()),
            ),
            ("total_hits", self.total_hits.to_string()),
            ("entropy_bits", format!("{entropy:.6}")),
            ("p_max", format!("{p_max:.6}")),
            ("p_found_next_step", format!("{:.6}", self.p_next)),
            ("readings_accepted", c.accepted.to_string()),
            ("readings_ignored", c.ignored.to_string()),
            ("rejected_non_finite", c.non_finite.to_string()),
            ("rejected_negative", c.negative.to_string()),
            ("rejected_units", c.units.to_string()),
            ("rejected_calibration", c.calibration.to_string()),
            ("rejected_stamp_backwards", c.stamp_backwards.to_string()),
            ("rejected_wrong_frame", c.wrong_frame.to_string()),
            ("rejected_pose", c.pose_rejected.to_string()),
            ("malformed", c.malformed.to_string()),
            ("impossible_observations", c.impossible.to_string()),
            ("stalls", c.stalls.to_string()),
            (
                "windows_without_detection",
                self.windows_without_detection.to_string(),
            ),
        ];
        let message = self
            .notice
            .take()
            .unwrap_or_else(|| state.replace('_', " "));
        emit(
            out,
            t,
            Output::Status(DiagnosticStatus {
                level,
                name: "plume".to_owned(),
                message,
                hardware_id: String::new(),
                values: values
                    .into_iter()
                    .map(|(k, v)| KeyValue {
                        key: k.to_owned(),
                        value: v,
                    })
                    .collect(),
            }),
        );
    }

    fn push_belief(&self, t: u64, out: &mut Vec<Emitted>) {
        let Some(b) = &self.belief else { return };
        let grid = self.case.grid();
        let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
        let max = b.iter().copied().fold(0.0, f64::max);
        let scale = if max > 0.0 { 100.0 / max } else { 0.0 };
        // OccupancyGrid is row-major with x fastest; the runtime stores x-major.
        let mut data = vec![0i8; nx * ny];
        for x in 0..nx {
            for y in 0..ny {
                data[y * nx + x] = (b[x * ny + y] * scale).round().clamp(0.0, 100.0) as i8;
            }
        }
        let frame = &self.config.frame;
        let half = frame.cell_size_m / 2.0;
        let (ox, oy) = frame.centre(Cell::new(0, 0));
        let (s, c) = frame.yaw_rad.sin_cos();
        let origin = Pose {
            position: crate::msgs::Point {
                x: ox - c * half + s * half,
                y: oy - s * half - c * half,
                z: 0.0,
            },
            orientation: crate::msgs::Quaternion::from_yaw(frame.yaw_rad),
        };
        emit(
            out,
            t,
            Output::Belief(OccupancyGrid {
                header: self.header(t),
                info: MapMetaData {
                    map_load_time: Time::from_nanos(t),
                    resolution: frame.cell_size_m as f32,
                    width: nx as u32,
                    height: ny as u32,
                    origin,
                },
                data,
            }),
        );
    }
}

fn emit(out: &mut Vec<Emitted>, time_ns: u64, output: Output) {
    out.push(Emitted { time_ns, output });
}

/// The policy called `name` (a heuristic), or the policy file `bytes` named `name`, for
/// `case_name`.
pub fn resolve_policy(case_name: &str, name: &str, bytes: Option<Vec<u8>>) -> Result<PolicySpec> {
    let case = plume_trainer::cases::case_by_name(case_name)?;
    match bytes {
        Some(bytes) => PolicySpec::from_bytes(bytes, name.to_owned(), &case),
        None => PolicySpec::from_name(name),
    }
}
