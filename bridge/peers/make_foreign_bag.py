#!/usr/bin/env python3
"""Write a rosbag2 bag (MCAP storage) the way `ros2 bag record` of a gaden simulation would.

The bag is written by an independent tool, rosbags (rosbags.rosbag2.Writer, storage plugin MCAP),
not by plume, so that the bridge's replay is tested against a recording it did not write. OUT_DIR
becomes a rosbag2 bag directory: metadata.yaml plus one .mcap (profile "ros2", schemas "ros2msg"
with full definitions, channels "cdr" with rosbag2's `offered_qos_profiles` metadata, chunks
compressed with zstd; rosbags' MCAP writer knows no lz4).

Topics:
  /PID/Sensor_reading  olfaction_msgs/msg/GasSensor  600 readings at 100 Hz (reliable, depth 500)
      registered from its .msg text (rosbags does not ship it). Readings have technology 51
      (TECH_PID), or 1 (TECH_MOX) for the metal-oxide ones below, and frame "pid_link";
      header stamp = log time. Its ppm is 1.0 with probability
      0.15, else a background uniform in [0, 0.05), drawn from random.Random(7). Readings 2, 5,
      8, ... (i % 3 == 2, 200 of them) are metal-oxide style: raw_units 5 (OHM), calib_a 0.5,
      calib_b 2.0 and raw = 50000 * calib_a * ppm^calib_b, so that (raw/50000/calib_a)^(1/calib_b)
      gives the ppm back (0.01 ppm where the draw is exactly 0, which OHM cannot carry). The rest
      are raw_units 3 (PPM) with raw = ppm and calib_a = calib_b = 0.
  /rosout  rcl_interfaces/msg/Log   3 messages       \
  /tf      tf2_msgs/msg/TFMessage   6 messages, 1 Hz  > topics a real bag has and the bridge skips
  /odor    std_msgs/msg/Float64     6 messages, 1 Hz /  (/odor: Float64, not the bridge's Float32)

Output is deterministic: no wall-clock time goes into either file (log times start at
1765000000000000000 ns, CDR is forced little endian), so two runs give byte-identical files.
The .mcap is named after OUT_DIR's last component (rosbags' choice; rosbag2 writes
`<name>_0.mcap`), and that name is recorded inside it, so its bytes depend on that name only.
The Writer refuses an existing OUT_DIR: remove it first to regenerate.

Run (from the repository root; requirements: bridge/peers/requirements.txt):
    .venv/bin/python bridge/peers/make_foreign_bag.py fixtures/sessions/rosbags-gaden-like

Versions: rosbags 0.11.9 (rosbag2 metadata version 9 as ROS 2 Jazzy writes, Stores.ROS2_JAZZY
message definitions), Python 3.11.

Network safety: this script only writes files; it starts no DDS participant and opens no socket.
"""

import argparse
import random
import sys

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

GAS_SENSOR = "olfaction_msgs/msg/GasSensor"
# Field order is the CDR layout; constants are those the bridge relies on.
GAS_SENSOR_MSG = """\
uint8 TECH_UNKNOWN=0
uint8 TECH_MOX=1
uint8 TECH_PID=51
uint8 UNITS_PPM=3
uint8 UNITS_OHM=5
std_msgs/Header header
uint8 technology
uint8 manufacturer
uint8 mpn
float64 raw
uint8 raw_units
float64 raw_air
float64 calib_a
float64 calib_b
"""

START_NS = 1_765_000_000_000_000_000
READINGS = 600
PERIOD_NS = 10_000_000  # 100 Hz
SEED = 7
DETECTION_PROBABILITY = 0.15
DETECTION_PPM = 1.0
BACKGROUND_MAX_PPM = 0.05
OHM_ZERO_PPM = 0.01
MOX_CALIB_A = 0.5
MOX_CALIB_B = 2.0
TECH_MOX = 1
TECH_PID = 51
UNITS_PPM = 3
UNITS_OHM = 5

# rosbag2 (Jazzy) writes an infinite duration as this sec/nsec pair.
INFINITE = QosTime(9223372036, 854775807)


def qos(
    depth: int,
    durability: QosDurability = QosDurability.VOLATILE,
    lifespan: QosTime = INFINITE,
) -> Qos:
    """A reliable keep-last publisher profile as rosbag2 records it."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE,
        durability=durability,
        deadline=INFINITE,
        lifespan=lifespan,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def stamp(store, t_ns: int):
    """builtin_interfaces/msg/Time for a log time in ns."""
    return store.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def header(store, t_ns: int, frame_id: str):
    return store.types["std_msgs/msg/Header"](stamp=stamp(store, t_ns), frame_id=frame_id)


def intended_ppm() -> list[float]:
    """The ppm of each of the READINGS sensor readings, in order (deterministic)."""
    rng = random.Random(SEED)
    ppm = []
    for _ in range(READINGS):
        if rng.random() < DETECTION_PROBABILITY:
            ppm.append(DETECTION_PPM)
        else:
            ppm.append(rng.uniform(0.0, BACKGROUND_MAX_PPM))
    return ppm


def is_mox(i: int) -> bool:
    return i % 3 == 2


def gas_sensor_messages(store):
    """(log time, message) of every sensor reading."""
    GasSensor = store.types[GAS_SENSOR]
    for i, ppm in enumerate(intended_ppm()):
        t = START_NS + i * PERIOD_NS
        if is_mox(i):
            ppm = ppm if ppm > 0.0 else OHM_ZERO_PPM
            raw = 50000.0 * MOX_CALIB_A * ppm**MOX_CALIB_B
            units, calib_a, calib_b = UNITS_OHM, MOX_CALIB_A, MOX_CALIB_B
        else:
            raw, units, calib_a, calib_b = ppm, UNITS_PPM, 0.0, 0.0
        yield t, GasSensor(
            header=header(store, t, "pid_link"),
            technology=TECH_MOX if is_mox(i) else TECH_PID,
            manufacturer=0,
            mpn=0,
            raw=raw,
            raw_units=units,
            raw_air=0.0,
            calib_a=calib_a,
            calib_b=calib_b,
        )


def rosout_messages(store):
    Log = store.types["rcl_interfaces/msg/Log"]
    entries = [
        (1_000_000, Log.INFO, "gaden_player", "Loading simulation from /gaden/sim/iteration_0"),
        (2_500_000_000, Log.WARN, "fake_pid", "Sensor not in the gas volume, reading background"),
        (5_000_000_000, Log.INFO, "gaden_player", "Playing iteration 50"),
    ]
    for offset, level, name, text in entries:
        t = START_NS + offset
        yield t, Log(
            stamp=stamp(store, t),
            level=level,
            name=name,
            msg=text,
            file="/ws/src/gaden/" + name + "/src/main.cpp",
            function="main",
            line=42,
        )


def transform(store, t_ns: int, parent: str, child: str, x: float, y: float, z: float):
    """geometry_msgs/msg/TransformStamped: a translation, no rotation."""
    T = store.types
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(store, t_ns, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def tf_messages(store):
    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    for k in range(6):
        t = START_NS + k * 1_000_000_000 + 5_000_000
        yield t, TFMessage(
            transforms=[
                transform(store, t, "map", "base_link", 1.0 + 0.1 * k, 2.0, 0.0),
                transform(store, t, "base_link", "pid_link", 0.2, 0.0, 0.5),
            ]
        )


def odor_messages(store):
    Float64 = store.types["std_msgs/msg/Float64"]
    for k in range(6):
        yield START_NS + k * 1_000_000_000 + 7_000_000, Float64(data=0.25 * k)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", help="bag directory to create (must not exist)")
    args = parser.parse_args()

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(GAS_SENSOR_MSG, GAS_SENSOR))

    # (topic, type, offered QoS, messages); connection ids follow this order, so the sensor is
    # not channel 1.
    topics = [
        # rcl's rosout publisher: transient local, depth 1000, lifespan 10 s.
        (
            "/rosout",
            "rcl_interfaces/msg/Log",
            qos(1000, QosDurability.TRANSIENT_LOCAL, QosTime(10, 0)),
            rosout_messages,
        ),
        ("/tf", "tf2_msgs/msg/TFMessage", qos(100), tf_messages),
        ("/PID/Sensor_reading", GAS_SENSOR, qos(500), gas_sensor_messages),
        ("/odor", "std_msgs/msg/Float64", qos(10), odor_messages),
    ]

    writer = Writer(args.out_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    # STORAGE mode: the MCAP storage compresses its chunks (zstd, as rosbag2's MCAP presets do);
    # FILE or MESSAGE would zstd the whole .mcap or each payload instead.
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        events = []
        for order, (topic, msgtype, profile, messages) in enumerate(topics):
            conn = writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=[profile]
            )
            for t, msg in messages(store):
                events.append((t, order, conn, msgtype, msg))
        # A recorder writes in arrival order: interleave all topics by log time.
        for t, _, conn, msgtype, msg in sorted(events, key=lambda e: (e[0], e[1])):
            writer.write(conn, t, store.serialize_cdr(msg, msgtype, little_endian=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
