//! The bridge's inputs, in one table: for each, the message type, its payload in [`Input`],
//! the [`Topics`] field it arrives on and what it is for. Decoding a recorded message,
//! recording one, subscribing to its topic and handing it to the state machine all read this
//! table, so a new sensor is its message (`msgs.rs`), its conversion to ppm (`hits.rs`, called
//! from its [`InputMessage`] impl below), one line in the table, its [`SensorInput`] name and
//! its topic.

use std::borrow::Borrow;

use crate::error::Result;

use crate::hits::{HitConfig, Rejection, float_ppm, gas_sensor_ppm};
use crate::logic::{BridgeConfig, PositionSource, SensorInput};
use crate::mcap_io::Topics;
use crate::msgs::{Float32, GasSensor, Header, Odometry, Pose, PoseStamped, RosMessage};

/// What an input is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Concentration readings, used when the configuration's sensor is this one.
    Sensor(SensorInput),
    /// The robot's pose, used when the configuration's position source is this one.
    Position(PositionSource),
}

/// A concentration reading, before the bridge's stamp and frame checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading<'m> {
    /// The header to check (stamp order, sensor frame), if the message has one.
    pub header: Option<&'m Header>,
    /// The concentration, or why it is rejected.
    pub ppm: Result<f64, Rejection>,
}

/// A message type the bridge takes in.
pub trait InputMessage: RosMessage + 'static {
    /// What it is for.
    const ROLE: Role;

    /// The reading it carries, for a sensor.
    fn reading(&self, _hits: &HitConfig) -> Option<Reading<'_>> {
        None
    }

    /// Its header and pose in the map frame, for a position source.
    fn pose(&self) -> Option<(&Header, &Pose)> {
        None
    }
}

impl InputMessage for GasSensor {
    const ROLE: Role = Role::Sensor(SensorInput::GasSensor);

    fn reading(&self, hits: &HitConfig) -> Option<Reading<'_>> {
        Some(Reading {
            header: Some(&self.header),
            ppm: gas_sensor_ppm(self, hits),
        })
    }
}

impl InputMessage for Float32 {
    const ROLE: Role = Role::Sensor(SensorInput::Float32);

    fn reading(&self, hits: &HitConfig) -> Option<Reading<'_>> {
        Some(Reading {
            header: None,
            ppm: float_ppm(self.data, hits),
        })
    }
}

impl InputMessage for PoseStamped {
    const ROLE: Role = Role::Position(PositionSource::Pose);

    fn pose(&self) -> Option<(&Header, &Pose)> {
        Some((&self.header, &self.pose))
    }
}

impl InputMessage for Odometry {
    const ROLE: Role = Role::Position(PositionSource::Odometry);

    fn pose(&self) -> Option<(&Header, &Pose)> {
        Some((&self.header, &self.pose.pose))
    }
}

/// Something done with an input's message type, such as subscribing to its topic (what a
/// closure generic over the type would be).
pub trait InputVisitor {
    /// What it returns.
    type Output;
    /// Does it for inputs of `kind`, whose messages `M` become inputs through `wrap`.
    fn visit<M: InputMessage>(self, kind: InputKind, wrap: fn(M) -> Input) -> Self::Output;
}

/// Something done with an input's message, such as recording it.
pub trait MessageVisitor {
    /// What it returns.
    type Output;
    /// Does it with the message `message` of input kind `kind`.
    fn visit<M: InputMessage>(self, kind: InputKind, message: &M) -> Self::Output;
}

/// Whether the schema `name` (rosbag2's `pkg/msg/Type`, or `pkg/Type`) names `M`.
pub fn is_schema_of<M: RosMessage>(name: &str) -> bool {
    name == M::schema_name() || name == format!("{}/{}", M::PACKAGE, M::NAME)
}

/// The table: `Variant(payload, message) on topics_field;`.
macro_rules! inputs {
    ($( $(#[$doc:meta])* $variant:ident($payload:ty, $message:ty) on $topic:ident; )*) => {
        /// An input message.
        #[derive(Clone, Debug, PartialEq)]
        pub enum Input {
            $( $(#[$doc])* $variant($payload), )*
        }

        /// Which input a message is.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum InputKind {
            $( $(#[$doc])* $variant, )*
        }

        impl InputKind {
            /// Every input, in the table's order.
            pub const ALL: &'static [InputKind] = &[$(InputKind::$variant),*];

            /// The topic it arrives on.
            pub fn topic(self, topics: &Topics) -> &str {
                match self {
                    $( InputKind::$variant => &topics.$topic, )*
                }
            }

            /// What it is for.
            pub fn role(self) -> Role {
                match self {
                    $( InputKind::$variant => <$message as InputMessage>::ROLE, )*
                }
            }

            /// Whether the schema `name` is this input's message type.
            pub fn is_schema(self, name: &str) -> bool {
                match self {
                    $( InputKind::$variant => is_schema_of::<$message>(name), )*
                }
            }

            /// The input in the CDR `payload`.
            pub fn decode(self, payload: &[u8]) -> Result<Input> {
                match self {
                    $( InputKind::$variant => crate::msgs::decode::<$message>(payload)
                        .map(|m| Input::$variant(<$payload>::from(m))), )*
                }
            }

            /// Runs `visitor` with this input's message type.
            pub fn visit<V: InputVisitor>(self, visitor: V) -> V::Output {
                match self {
                    $( InputKind::$variant => visitor
                        .visit::<$message>(self, |m| Input::$variant(<$payload>::from(m))), )*
                }
            }
        }

        impl Input {
            /// Which input it is.
            pub fn kind(&self) -> InputKind {
                match self {
                    $( Input::$variant(_) => InputKind::$variant, )*
                }
            }

            /// Runs `visitor` with the message.
            pub fn visit_message<V: MessageVisitor>(&self, visitor: V) -> V::Output {
                match self {
                    $( Input::$variant(payload) => {
                        let message: &$message = payload.borrow();
                        visitor.visit(InputKind::$variant, message)
                    } )*
                }
            }

            /// The concentration reading it carries, if it is a sensor's.
            pub fn reading(&self, hits: &HitConfig) -> Option<Reading<'_>> {
                match self {
                    $( Input::$variant(payload) => {
                        let message: &$message = payload.borrow();
                        message.reading(hits)
                    } )*
                }
            }

            /// Its header, pose and position source, if it is a pose.
            pub fn pose(&self) -> Option<(&Header, &Pose, PositionSource)> {
                let Role::Position(source) = self.kind().role() else {
                    return None;
                };
                match self {
                    $( Input::$variant(payload) => {
                        let message: &$message = payload.borrow();
                        message.pose().map(|(header, pose)| (header, pose, source))
                    } )*
                }
            }
        }
    };
}

inputs! {
    /// A gas sensor reading (`olfaction_msgs/GasSensor`).
    Gas(GasSensor, GasSensor) on gas;
    /// A concentration in ppm (`std_msgs/Float32`).
    Concentration(Float32, Float32) on concentration;
    /// The robot's pose (`geometry_msgs/PoseStamped`).
    Pose(PoseStamped, PoseStamped) on pose;
    /// The robot's odometry (`nav_msgs/Odometry`; boxed: its covariances make it ten times
    /// larger than the rest).
    Odometry(Box<Odometry>, Odometry) on odometry;
}

impl InputKind {
    /// Whether a bridge configured with `config` uses this input (it subscribes to nothing
    /// else, and ignores the rest in a replay).
    pub fn is_used(self, config: &BridgeConfig) -> bool {
        match self.role() {
            Role::Sensor(sensor) => sensor == config.sensor,
            Role::Position(source) => source == config.position,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Float32, Time};

    #[test]
    fn every_input_round_trips_through_its_payload_and_topic() {
        let topics = Topics::default();
        let inputs = [
            Input::Gas(GasSensor::default()),
            Input::Concentration(Float32 { data: 1.5 }),
            Input::Pose(PoseStamped::default()),
            Input::Odometry(Box::default()),
        ];
        let mut topics_seen: Vec<&str> = Vec::new();
        for input in &inputs {
            struct Encode;
            impl MessageVisitor for Encode {
                type Output = (String, Vec<u8>);
                fn visit<M: InputMessage>(self, _: InputKind, m: &M) -> (String, Vec<u8>) {
                    (M::schema_name(), crate::msgs::encode(m).unwrap())
                }
            }
            let kind = input.kind();
            let (schema, payload) = input.visit_message(Encode);
            assert!(kind.is_schema(&schema));
            assert_eq!(&kind.decode(&payload).unwrap(), input);
            topics_seen.push(kind.topic(&topics));
        }
        assert_eq!(
            topics_seen,
            ["/PID/Sensor_reading", "/odor", "/pose", "/odom"]
        );
        assert_eq!(InputKind::ALL.len(), inputs.len());
    }

    #[test]
    fn readings_and_poses_come_from_the_right_inputs() {
        let hits = HitConfig::default();
        let header = Header {
            stamp: Time::from_nanos(5),
            ..Header::default()
        };
        let gas = Input::Gas(GasSensor {
            header: header.clone(),
            raw: 2.0,
            raw_units: crate::msgs::units::PPM,
            ..GasSensor::default()
        });
        let reading = gas.reading(&hits).unwrap();
        assert_eq!(reading.header, Some(&header));
        assert_eq!(reading.ppm, Ok(2.0));
        assert!(gas.pose().is_none());
        let float = Input::Concentration(Float32 { data: f32::NAN });
        assert_eq!(float.reading(&hits).unwrap().ppm, Err(Rejection::NonFinite));
        let odometry = Input::Odometry(Box::default());
        assert!(odometry.reading(&hits).is_none());
        assert_eq!(odometry.pose().unwrap().2, PositionSource::Odometry);
        let config = BridgeConfig::default();
        let used: Vec<InputKind> = InputKind::ALL
            .iter()
            .copied()
            .filter(|k| k.is_used(&config))
            .collect();
        assert_eq!(used, [InputKind::Gas]);
    }
}
