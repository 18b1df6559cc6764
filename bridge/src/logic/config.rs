//! The bridge's configuration: everything that decides its behaviour, recorded with every
//! session so that a replay runs with exactly the parameters of the live run.

use crate::error::Result;
use plume_host::policy::PolicySpec;
use plume_runtime::case::{NamedCase, Preset};
use serde::{Deserialize, Serialize};

use crate::geometry::GridFrame;
use crate::hits::HitConfig;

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

/// Which reading topic feeds the windows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SensorInput {
    /// `olfaction_msgs/GasSensor` (units converted, header checked).
    GasSensor,
    /// `std_msgs/Float32`, taken as ppm (no header: no stamp or frame check).
    Float32,
}

/// Everything that decides the bridge's behaviour (recorded with every session, so that a
/// replay runs with exactly the parameters of the live run). A field missing from a recorded
/// configuration (one written before the field existed) takes its default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BridgeConfig {
    /// The case (recorded by its name, `plume eval`'s names).
    #[serde(with = "case_name_format")]
    pub case: NamedCase,
    /// Heuristic name, or the policy file's name when a file's bytes are given.
    pub policy: String,
    /// The policy decides by a two-step lookahead over its own scores
    /// ([`plume_runtime::policy::TwoStep`]; infotaxis, space-aware infotaxis or a feature
    /// network).
    pub two_step: bool,
    /// Seed of randomised policies (random walk).
    pub seed: u64,
    /// Which readings are used.
    pub sensor: SensorInput,
    /// Readings to hits.
    pub hits: HitConfig,
    /// The grid in the map frame.
    pub frame: GridFrame,
    /// The frame poses must be in and goals and the belief are stamped with.
    pub map_frame: String,
    /// Where the robot's cell comes from.
    pub position: PositionSource,
    /// Speed of a move, m/s.
    pub speed_m_s: f64,
    /// With poses: the twist of a move stops after this many times the move's nominal
    /// duration, and the move is declared blocked (the robot sniffs where it stands) after
    /// `move_timeout_factor` times it, unless the pose reached the target cell before.
    pub coast_factor: f64,
    /// See `coast_factor`.
    pub move_timeout_factor: f64,
    /// No valid reading for this long (s) stops the robot until data returns.
    pub stall_timeout_s: f64,
    /// The current twist is re-sent this often, s (bases stop when `cmd_vel` goes quiet).
    pub command_period_s: f64,
    /// Status heartbeat period, s.
    pub status_period_s: f64,
    /// Publish twists on `cmd_vel` (off: goals only, for a navigation stack that drives).
    pub publish_twist: bool,
    /// Publish each target cell as a goal pose (nav2 style).
    pub publish_goal: bool,
}

/// The simulation's pace (see [`BridgeConfig::simulated`]).
pub const SIM_WINDOW_S: f64 = 0.2;
/// See [`SIM_WINDOW_S`].
pub const SIM_SPEED_M_S: f64 = 10.0;
/// See [`SIM_WINDOW_S`].
pub const SIM_STALL_TIMEOUT_S: f64 = 0.5;
/// The virtual sensor's frame.
pub const SIM_SENSOR_FRAME: &str = "pid_link";

/// The shortest and longest durations a parameter may have, s.
const MIN_DURATION_S: f64 = 1e-3;
const MAX_DURATION_S: f64 = 86_400.0;
/// Logical times are clamped below this (about year 2116), so that deadlines never overflow.
pub(super) const MAX_TIME_NS: u64 = 1 << 62;

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig::new(Preset::IsotropicSmall.into(), "infotaxis")
    }
}

impl BridgeConfig {
    /// The defaults for `case` and `policy`.
    pub fn new(case: NamedCase, policy: &str) -> BridgeConfig {
        BridgeConfig {
            case,
            policy: policy.to_owned(),
            two_step: false,
            seed: 0,
            sensor: SensorInput::GasSensor,
            hits: HitConfig::default(),
            frame: GridFrame::default(),
            map_frame: "map".to_owned(),
            position: PositionSource::DeadReckoning,
            speed_m_s: 0.5,
            coast_factor: 1.5,
            move_timeout_factor: 4.0,
            stall_timeout_s: 5.0,
            command_period_s: 0.1,
            status_period_s: 1.0,
            publish_twist: true,
            publish_goal: true,
        }
    }

    /// The defaults for a search with the virtual robot of [`crate::sim`], which runs faster
    /// than a real one: 0.2 s windows, 10 m/s moves, a 0.5 s stall timeout, its sensor frame.
    pub fn simulated(case: NamedCase, policy: &str, seed: u64) -> BridgeConfig {
        let mut config = BridgeConfig::new(case, policy);
        config.seed = seed;
        config.hits.window_s = SIM_WINDOW_S;
        config.hits.sensor_frame = SIM_SENSOR_FRAME.to_owned();
        config.speed_m_s = SIM_SPEED_M_S;
        config.stall_timeout_s = SIM_STALL_TIMEOUT_S;
        config
    }

    /// Checks the parameters: durations between 1 ms and one day, factors ordered.
    pub fn validate(&self) -> Result<()> {
        self.hits.validate()?;
        self.frame.validate()?;
        let duration = |name: &str, v: f64| {
            crate::error::ensure!(
                (MIN_DURATION_S..=MAX_DURATION_S).contains(&v),
                "{name} must be between {MIN_DURATION_S} s and {MAX_DURATION_S} s, got {v}"
            );
            Ok(())
        };
        crate::error::ensure!(
            self.hits.window_s <= MAX_DURATION_S,
            "sniff window must be at most {MAX_DURATION_S} s"
        );
        crate::error::ensure!(
            self.speed_m_s.is_finite() && self.speed_m_s > 0.0,
            "speed must be > 0 m/s"
        );
        duration(
            "a move (cell size / speed)",
            self.frame.cell_size_m / self.speed_m_s,
        )?;
        duration("the stall timeout", self.stall_timeout_s)?;
        duration("the command period", self.command_period_s)?;
        duration("the status period", self.status_period_s)?;
        crate::error::ensure!(
            self.coast_factor >= 1.0 && self.move_timeout_factor >= self.coast_factor,
            "need 1 <= coast factor <= move timeout factor"
        );
        duration(
            "a move's timeout",
            self.frame.cell_size_m / self.speed_m_s * self.move_timeout_factor,
        )?;
        crate::error::ensure!(
            self.publish_twist || self.position != PositionSource::DeadReckoning,
            "dead reckoning needs the bridge's own twists: publish twists or use poses"
        );
        crate::error::ensure!(
            self.publish_twist || self.publish_goal,
            "the bridge must publish twists, goals or both"
        );
        Ok(())
    }

    pub(super) fn nominal_move_ns(&self) -> u64 {
        seconds_to_ns(self.frame.cell_size_m / self.speed_m_s)
    }

    pub(super) fn scaled_move_ns(&self, factor: f64) -> u64 {
        seconds_to_ns(self.frame.cell_size_m / self.speed_m_s * factor)
    }
}

/// `s` seconds in ns, rounded, clamped to `[0, MAX_TIME_NS]`.
pub(super) fn seconds_to_ns(s: f64) -> u64 {
    (s * 1e9).round().clamp(0.0, MAX_TIME_NS as f64) as u64
}

/// The policy `config` names (a heuristic), or the policy file `bytes` it names, for its
/// case, with its two-step lookahead if it asks for one.
pub fn resolve_policy(
    config: &BridgeConfig,
    bytes: Option<Vec<u8>>,
) -> Result<PolicySpec<'static>> {
    let name = &config.policy;
    let policy = match bytes {
        Some(bytes) => PolicySpec::from_bytes(bytes, name.to_owned(), &config.case.case())?,
        None => PolicySpec::from_name(name)?,
    };
    Ok(if config.two_step {
        policy.two_step()?
    } else {
        policy
    })
}

/// A [`NamedCase`] in configurations and recordings: its name, as a string (the format a
/// recording had when the case was a free string).
mod case_name_format {
    use plume_runtime::case::NamedCase;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(case: &NamedCase, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(case.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<NamedCase, D::Error> {
        let name = String::deserialize(d)?;
        plume_host::case::parse_case(&name).map_err(serde::de::Error::custom)
    }
}
