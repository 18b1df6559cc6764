//! The ROS 2 messages the bridge reads and writes: serde structs whose fields follow the `.msg`
//! files in order (that order *is* the CDR layout), their type names, and their full `ros2msg`
//! definitions for MCAP schemas.
//!
//! A definition is the type's own `.msg` text followed, for every type it uses, by a line of 80
//! `=`, a line `MSG: pkg/Type` and that type's text: the convention rosbag2 writes and Foxglove,
//! `rosbags` and `mcap-ros2-support` read. Comments and constants are kept where they matter to
//! a reader of the recording.

use crate::error::{Context as _, Result};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1e9`.
    pub nanosec: u32,
}

impl Time {
    /// The time `nanos` nanoseconds after the epoch (saturating at the `i32` seconds range).
    pub fn from_nanos(nanos: u64) -> Time {
        let sec = (nanos / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time {
            sec,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch; `None` before it or with `nanosec >= 1e9`.
    pub fn to_nanos(self) -> Option<u64> {
        if self.sec < 0 || self.nanosec >= 1_000_000_000 {
            return None;
        }
        Some(self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

/// `olfaction_msgs/msg/GasSensor` (MAPIRlab), as published by gaden's simulated sensors and
/// MAPIRlab's drivers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GasSensor {
    /// Stamp and sensor frame.
    pub header: Header,
    /// `TECH_*` (MOX = 1, PID = 51, ...).
    pub technology: u8,
    /// `MANU_*`.
    pub manufacturer: u8,
    /// `MPN_*`.
    pub mpn: u8,
    /// The reading, in `raw_units`.
    pub raw: f64,
    /// `UNITS_*`: VOLT 1, AMP 2, PPM 3, PPB 4, OHM 5, PPMXM 6.
    pub raw_units: u8,
    /// The reading in clean air (same units).
    pub raw_air: f64,
    /// Calibration constant `a` (MOX: `ppm = (raw / 50000 / a)^(1 / b)`).
    pub calib_a: f64,
    /// Calibration constant `b`.
    pub calib_b: f64,
}

/// `GasSensor.raw_units` values.
pub mod units {
    /// Volts.
    pub const VOLT: u8 = 1;
    /// Amperes.
    pub const AMP: u8 = 2;
    /// Parts per million.
    pub const PPM: u8 = 3;
    /// Parts per billion.
    pub const PPB: u8 = 4;
    /// Ohms (metal-oxide sensors).
    pub const OHM: u8 = 5;
    /// ppm × metre (TDLAS, integrated along the beam).
    pub const PPMXM: u8 = 6;
}

/// `GasSensor.technology` values used here.
pub mod technology {
    /// Metal-oxide.
    pub const MOX: u8 = 1;
    /// Photo-ionisation detector.
    pub const PID: u8 = 51;
}

/// `std_msgs/msg/Float32`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float32 {
    /// The value.
    pub data: f32,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

impl Twist {
    /// Zero velocity: stop.
    pub const STOP: Twist = Twist {
        linear: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
    };

    /// Whether every component is zero.
    pub fn is_stop(&self) -> bool {
        *self == Twist::STOP
    }
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation by `yaw` radians about z.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// A 6x6 row-major covariance (`float64[36]`): CDR writes fixed arrays without a length, as
/// serde's tuples, which serde derives only up to 32 elements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        d.deserialize_tuple(36, Visit)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the frame of the pose.
    pub header: Header,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// The pose, in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// The twist, in `child_frame_id`.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was loaded.
    pub map_load_time: Time,
    /// Cell size, m.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Pose of cell (0, 0)'s corner in the map frame.
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`: here, the belief scaled to 0..100.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Stamp and map frame.
    pub header: Header,
    /// Geometry.
    pub info: MapMetaData,
    /// Row-major (x fastest), 0..100, -1 unknown.
    pub data: Vec<i8>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`: the bridge's status.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// OK 0, WARN 1, ERROR 2, STALE 3.
    pub level: u8,
    /// Component name.
    pub name: String,
    /// One-line state.
    pub message: String,
    /// Hardware id.
    pub hardware_id: String,
    /// The figures.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// `level` OK.
    pub const OK: u8 = 0;
    /// `level` WARN.
    pub const WARN: u8 = 1;
    /// `level` ERROR.
    pub const ERROR: u8 = 2;
    /// `level` STALE.
    pub const STALE: u8 = 3;

    /// The value under `key`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }
}

/// `diagnostic_msgs/msg/DiagnosticArray`: the status as `/diagnostics` carries it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// The statuses.
    pub status: Vec<DiagnosticStatus>,
}

/// The topic the standard diagnostics tools (rqt_robot_monitor, the aggregator) read.
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";

impl DiagnosticArray {
    /// `status` alone, stamped `time_ns`: what the bridge publishes on [`DIAGNOSTICS_TOPIC`]
    /// with every status.
    pub fn of(status: &DiagnosticStatus, time_ns: u64) -> DiagnosticArray {
        DiagnosticArray {
            header: Header {
                stamp: Time::from_nanos(time_ns),
                frame_id: String::new(),
            },
            status: vec![status.clone()],
        }
    }
}

/// A message type the bridge knows: its ROS name and full definition.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// Package, e.g. `geometry_msgs`.
    const PACKAGE: &'static str;
    /// Type, e.g. `Twist`.
    const NAME: &'static str;
    /// `.msg` text of the type itself.
    const MSG: &'static str;
    /// `(pkg/Type, .msg text)` of every type it uses, transitively.
    const DEPENDENCIES: &'static [(&'static str, &'static str)];

    /// `pkg/msg/Type`, the schema name rosbag2 writes.
    fn schema_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// The full `ros2msg` definition.
    fn definition() -> String {
        let mut text = String::from(Self::MSG);
        for (name, msg) in Self::DEPENDENCIES {
            text.push_str(&"=".repeat(80));
            text.push_str("\nMSG: ");
            text.push_str(name);
            text.push('\n');
            text.push_str(msg);
        }
        text
    }
}

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const TWIST: (&str, &str) = ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n");
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "Point position\nQuaternion orientation\n",
);
const POSE_COV: (&str, &str) = (
    "geometry_msgs/PoseWithCovariance",
    "Pose pose\nfloat64[36] covariance\n",
);
const TWIST_COV: (&str, &str) = (
    "geometry_msgs/TwistWithCovariance",
    "Twist twist\nfloat64[36] covariance\n",
);
const MAP_META: (&str, &str) = (
    "nav_msgs/MapMetaData",
    "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
);
const KEY_VALUE: (&str, &str) = ("diagnostic_msgs/KeyValue", "string key\nstring value\n");

impl RosMessage for GasSensor {
    const PACKAGE: &'static str = "olfaction_msgs";
    const NAME: &'static str = "GasSensor";
    const MSG: &'static str = "\
uint8 TECH_UNKNOWN = 0
uint8 TECH_MOX = 1
uint8 TECH_PID = 51
uint8 TECH_TDLAS = 53
uint8 UNITS_UNKNOWN = 0
uint8 UNITS_VOLT = 1
uint8 UNITS_AMP = 2
uint8 UNITS_PPM = 3
uint8 UNITS_PPB = 4
uint8 UNITS_OHM = 5
uint8 UNITS_PPMXM = 6
std_msgs/Header header
uint8 technology
uint8 manufacturer
uint8 mpn
float64 raw
uint8 raw_units
float64 raw_air
float64 calib_a
float64 calib_b
";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[HEADER, TIME];
}

impl RosMessage for Float32 {
    const PACKAGE: &'static str = "std_msgs";
    const NAME: &'static str = "Float32";
    const MSG: &'static str = "float32 data\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[];
}

impl RosMessage for Twist {
    const PACKAGE: &'static str = "geometry_msgs";
    const NAME: &'static str = "Twist";
    const MSG: &'static str = TWIST.1;
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[VECTOR3];
}

impl RosMessage for PoseStamped {
    const PACKAGE: &'static str = "geometry_msgs";
    const NAME: &'static str = "PoseStamped";
    const MSG: &'static str = "std_msgs/Header header\nPose pose\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] =
        &[HEADER, TIME, POSE, POINT, QUATERNION];
}

impl RosMessage for Odometry {
    const PACKAGE: &'static str = "nav_msgs";
    const NAME: &'static str = "Odometry";
    const MSG: &'static str = "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[
        HEADER, TIME, POSE_COV, POSE, POINT, QUATERNION, TWIST_COV, TWIST, VECTOR3,
    ];
}

impl RosMessage for OccupancyGrid {
    const PACKAGE: &'static str = "nav_msgs";
    const NAME: &'static str = "OccupancyGrid";
    const MSG: &'static str = "std_msgs/Header header\nMapMetaData info\nint8[] data\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] =
        &[HEADER, TIME, MAP_META, POSE, POINT, QUATERNION];
}

impl RosMessage for DiagnosticStatus {
    const PACKAGE: &'static str = "diagnostic_msgs";
    const NAME: &'static str = "DiagnosticStatus";
    const MSG: &'static str = DIAGNOSTIC_STATUS.1;
    const DEPENDENCIES: &'static [(&'static str, &'static str)] = &[KEY_VALUE];
}

const DIAGNOSTIC_STATUS: (&str, &str) = (
    "diagnostic_msgs/DiagnosticStatus",
    "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n",
);

impl RosMessage for DiagnosticArray {
    const PACKAGE: &'static str = "diagnostic_msgs";
    const NAME: &'static str = "DiagnosticArray";
    const MSG: &'static str = "std_msgs/Header header\nDiagnosticStatus[] status\n";
    const DEPENDENCIES: &'static [(&'static str, &'static str)] =
        &[HEADER, TIME, DIAGNOSTIC_STATUS, KEY_VALUE];
}

/// The CDR encapsulation header for little-endian plain CDR (`CDR_LE`).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The header for big-endian plain CDR (`CDR_BE`).
const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// A message as a DDS/MCAP payload: the encapsulation header, then little-endian CDR.
pub fn encode<M: Serialize>(message: &M) -> Result<Vec<u8>> {
    let body = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message)
        .map_err(|e| crate::error::format_error!("CDR encoding failed: {e}"))?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from a payload in either byte order.
pub fn decode<M: DeserializeOwned>(payload: &[u8]) -> Result<M> {
    crate::error::ensure_format!(
        payload.len() >= 4,
        "payload of {} bytes has no CDR encapsulation header",
        payload.len()
    );
    let (header, body) = payload.split_at(4);
    let decoded = if header[..2] == CDR_LE[..2] {
        cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body)
    } else if header[..2] == CDR_BE[..2] {
        cdr_encoding::from_bytes::<M, byteorder::BigEndian>(body)
    } else {
        crate::error::bail!(
            "unsupported CDR encapsulation {:02x}{:02x} (only plain CDR)",
            header[0],
            header[1]
        )
    };
    decoded
        .map(|(m, _)| m)
        .map_err(|e| crate::error::format_error!("{e}"))
        .context("CDR decoding failed")
}

macro_rules! ros2_message {
    ($($t:ty),*) => { $(impl ros2_client::Message for $t {})* };
}
ros2_message!(
    GasSensor,
    Float32,
    Twist,
    PoseStamped,
    Odometry,
    OccupancyGrid,
    DiagnosticStatus,
    DiagnosticArray
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_payload_is_plain_little_endian_cdr() {
        let t = Twist {
            linear: Vector3 {
                x: 0.5,
                y: 0.0,
                z: 0.0,
            },
            ..Twist::STOP
        };
        let bytes = encode(&t).unwrap();
        assert_eq!(bytes.len(), 4 + 48);
        assert_eq!(&bytes[..4], &CDR_LE);
        assert_eq!(&bytes[4..12], &0.5f64.to_le_bytes());
        assert_eq!(decode::<Twist>(&bytes).unwrap(), t);
    }

    #[test]
    fn gas_sensor_aligns_float64_after_uint8() {
        let g = GasSensor {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "pid".into(),
            },
            technology: technology::PID,
            raw: 1.25,
            raw_units: units::PPM,
            ..Default::default()
        };
        let bytes = encode(&g).unwrap();
        // stamp 8, string length 4 + "pid\0" 4 = 16; three uint8 then pad to 24; raw at 24.
        assert_eq!(&bytes[4 + 24..4 + 32], &1.25f64.to_le_bytes());
        assert_eq!(decode::<GasSensor>(&bytes).unwrap(), g);
    }

    #[test]
    fn odometry_round_trips_its_fixed_arrays() {
        let mut o = Odometry::default();
        o.pose.covariance.0[35] = 3.0;
        o.twist.covariance.0[0] = -1.0;
        let bytes = encode(&o).unwrap();
        assert_eq!(decode::<Odometry>(&bytes).unwrap(), o);
    }

    #[test]
    fn definitions_name_every_dependency_once() {
        let d = Odometry::definition();
        assert!(d.starts_with("std_msgs/Header header\n"));
        for name in [
            "std_msgs/Header",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ] {
            assert_eq!(d.matches(&format!("MSG: {name}\n")).count(), 1, "{name}");
        }
        assert_eq!(Twist::schema_name(), "geometry_msgs/msg/Twist");
    }

    #[test]
    fn truncated_payloads_are_errors() {
        let bytes = encode(&GasSensor::default()).unwrap();
        for n in 0..bytes.len() {
            assert!(decode::<GasSensor>(&bytes[..n]).is_err(), "{n}");
        }
    }
}
