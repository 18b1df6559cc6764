//! plume's ROS 2 bridge: odor sensor messages become hits, the runtime's policy turns the
//! belief into moves, and moves become `cmd_vel` twists and goal poses.
//!
//! - [`logic`]: the search as a pure state machine, messages in and commands out, shared by the
//!   live node and replays (no DDS, no clock of its own);
//! - [`hits`]: readings to hit counts, and what is rejected;
//! - [`inputs`]: the one table of input messages (type, topic, role) that decoding,
//!   recording, subscribing and the state machine read;
//! - [`geometry`]: the grid in the map frame;
//! - [`msgs`]: the ROS 2 messages, their CDR encoding and `ros2msg` definitions;
//! - [`mcap_io`]: recording and reading MCAP sessions; [`replay`]: replaying them;
//! - [`node`]: the DDS glue (ros2-client); [`sim`]: a virtual robot for closed-loop runs.
//!
//! Network safety: every participant plume's tests, examples and `sim` create is built for
//! the loopback interface only ([`node::Network::Loopback`]); `plume-bridge run` keeps ROS 2's
//! defaults unless told `--network loopback`.

pub mod bench;
pub mod error;
pub mod geometry;
pub mod hits;
pub mod inputs;
pub mod logic;
pub mod mcap_io;
pub mod msgs;
pub mod node;
pub mod replay;
pub mod sim;
