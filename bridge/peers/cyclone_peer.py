#!/usr/bin/env python3
"""Independent ROS 2-wire peer for testing plume-bridge, built on Cyclone DDS (not on RustDDS).

Mode `peer` (default) plays the bridge's world: a virtual PID sensor and a virtual robot.
  * publishes olfaction_msgs/msg/GasSensor on DDS topic `rt/PID/Sensor_reading`
    (BEST_EFFORT, VOLATILE, KEEP_LAST 1) at --rate Hz; a reading is 1.0 ppm with probability
    --hit-probability (seeded by --seed, so runs are reproducible) and 0.0 ppm otherwise;
  * subscribes geometry_msgs/msg/Twist on `rt/cmd_vel` (RELIABLE, VOLATILE, KEEP_LAST 10);
  * stops after --max-twists Twists, --max-moves non-zero ones or --timeout seconds, prints ONE
    JSON line
    {"twists", "nonzero_twists", "published", "first_twist_s", "twists_list": [[lx, ly, az], ...]}
    (first_twist_s: seconds from start to the first Twist, or null) and exits 0 if at least one
    non-zero Twist arrived, else 1.

Mode `fake-bridge` stands in for plume-bridge so that this file can be checked on its own: it
subscribes the GasSensor readings, counts hits (raw > 0.1 ppm) and publishes a Twist on
`rt/cmd_vel` every --twist-every readings, then prints one JSON line of what it did.

Run (requirements: bridge/peers/requirements.txt), always inside a fresh network namespace:
    unshare -n sh -c 'ip link set lo up
        timeout 60 python3 bridge/peers/cyclone_peer.py --timeout 30 &
        timeout 60 python3 bridge/peers/cyclone_peer.py --mode fake-bridge --timeout 30
        wait'

Network safety: by default DDS discovery multicasts on every interface, including the machine's
external one. This script always configures Cyclone DDS for the loopback interface only (see
loopback_config): interface `lo`, no multicast at all, and unicast discovery to 127.0.0.1 only.
Run it inside `unshare -n` as well while developing, and keep every run bounded (--timeout).
"""

import argparse
import json
import os
import random
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

SENSOR_TOPIC = "rt/PID/Sensor_reading"  # ROS topic /PID/Sensor_reading
CMD_VEL_TOPIC = "rt/cmd_vel"  # ROS topic /cmd_vel

TECH_PID = 51
UNITS_PPM = 3
HIT_PPM = 1.0
HIT_THRESHOLD_PPM = 0.1  # the bridge's default detection threshold


# --- ROS 2 message types, as rmw_cyclonedds names them on the wire ------------------------------
# Fields are declared in .msg order: that order is the CDR layout.


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class GasSensor(IdlStruct, typename="olfaction_msgs::msg::dds_::GasSensor_"):
    header: Header
    technology: uint8
    manufacturer: uint8
    mpn: uint8
    raw: float64
    raw_units: uint8
    raw_air: float64
    calib_a: float64
    calib_b: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


# --- DDS configuration -------------------------------------------------------------------------


def loopback_config(domain: int, announce: bool = True) -> str:
    """Cyclone DDS XML that keeps every packet on the loopback interface.

    Without it Cyclone picks the machine's external interface and multicasts SPDP there, which
    the network-safety rule forbids. With multicast off, discovery is unicast only:
    * ParticipantIndex auto makes Cyclone listen on the RTPS well-known unicast ports
      (7410 + 250*domain + 2*index), which is where RustDDS announces itself on 127.0.0.1;
    * Peer 127.0.0.1 (no port) makes Cyclone announce itself to the well-known ports of
      127.0.0.1 for indices 0..MaxAutoParticipantIndex (99 in Cyclone 11: ports 7410..7608).
      (Cyclone 11 would also add 127.0.0.1 by itself, Peers/@AddLocalhost; we say it explicitly.)
    * SPDPInterval 1s: by default Cyclone 11 did not re-send its SPDP to the peer ports within
      24 s of its first announcement, so a participant started later would only be found through
      its own periodic SPDP (every 10 s in RustDDS).
    announce=False announces to nobody (AddLocalhost false, no peers), so that this participant can
    only be found by one that announces itself to 127.0.0.1; used to check that case in isolation.
    """
    peers = ('<Peers><Peer address="127.0.0.1"/></Peers>' if announce
             else '<Peers AddLocalhost="false"/>')
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="{domain}">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <SPDPInterval>1s</SPDPInterval>
      {peers}
    </Discovery>
  </Domain>
</CycloneDDS>"""


def make_qos(reliable: bool, depth: int) -> Qos:
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1)) if reliable else Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        # ROS 2 speaks classic CDR (XCDR1, 8-byte alignment for float64); say so explicitly so that
        # GasSensor's uint8-then-float64 layout matches what RustDDS/cdr-encoding expect.
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


SENSOR_QOS = make_qos(reliable=False, depth=1)
CMD_VEL_QOS = make_qos(reliable=True, depth=10)


def take_valid(reader: DataReader) -> list:
    """take() everything available, dropping invalid samples.

    Cyclone returns an InvalidSample (sample_info.valid_data == False, only the key filled) when a
    writer leaves or an instance is disposed; those carry no message.
    """
    return [s for s in reader.take(N=256) if s.sample_info.valid_data]


def now_stamp() -> Time:
    ns = time.time_ns()
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --- modes -------------------------------------------------------------------------------------


def run_peer(dp: DomainParticipant, args: argparse.Namespace) -> int:
    writer = DataWriter(dp, Topic(dp, SENSOR_TOPIC, GasSensor), qos=SENSOR_QOS)
    reader = DataReader(dp, Topic(dp, CMD_VEL_TOPIC, Twist), qos=CMD_VEL_QOS)
    waitset = WaitSet(dp)
    waitset.attach(ReadCondition(reader, SampleState.NotRead | ViewState.Any | InstanceState.Any))

    rng = random.Random(args.seed)
    period = 1.0 / args.rate
    start = time.monotonic()
    deadline = start + args.timeout
    next_publish = start
    published = 0
    twists = []
    first_twist_s = None

    def moves():
        return sum(1 for t in twists if any((t.linear.x, t.linear.y, t.linear.z,
                                             t.angular.x, t.angular.y, t.angular.z)))

    while (len(twists) < args.max_twists and moves() < args.max_moves
           and time.monotonic() < deadline):
        now = time.monotonic()
        if now >= next_publish:
            raw = HIT_PPM if rng.random() < args.hit_probability else 0.0
            writer.write(GasSensor(
                header=Header(stamp=now_stamp(), frame_id=args.frame),
                technology=TECH_PID, manufacturer=0, mpn=0,
                raw=raw, raw_units=UNITS_PPM, raw_air=0.0, calib_a=0.0, calib_b=0.0,
            ))
            published += 1
            next_publish += period
            continue
        waitset.wait(duration(seconds=min(next_publish, deadline) - now))
        for twist in take_valid(reader):
            if first_twist_s is None:
                first_twist_s = round(time.monotonic() - start, 3)
            twists.append(twist)

    twists = twists[: args.max_twists]
    nonzero = [t for t in twists if any((t.linear.x, t.linear.y, t.linear.z,
                                         t.angular.x, t.angular.y, t.angular.z))]
    print(json.dumps({
        "twists": len(twists),
        "nonzero_twists": len(nonzero),
        "published": published,
        "first_twist_s": first_twist_s,
        "twists_list": [[t.linear.x, t.linear.y, t.angular.z] for t in twists],
    }), flush=True)
    return 0 if nonzero else 1


def run_fake_bridge(dp: DomainParticipant, args: argparse.Namespace) -> int:
    reader = DataReader(dp, Topic(dp, SENSOR_TOPIC, GasSensor), qos=SENSOR_QOS)
    writer = DataWriter(dp, Topic(dp, CMD_VEL_TOPIC, Twist), qos=CMD_VEL_QOS)
    waitset = WaitSet(dp)
    waitset.attach(ReadCondition(reader, SampleState.NotRead | ViewState.Any | InstanceState.Any))

    start = time.monotonic()
    deadline = start + args.timeout
    readings = hits = window_hits = sent = 0
    first_reading_s = None
    bad = []  # readings that do not look like the peer's (wrong technology, units or frame)

    while sent < args.max_twists and time.monotonic() < deadline:
        waitset.wait(duration(seconds=max(0.0, min(0.1, deadline - time.monotonic()))))
        for msg in take_valid(reader):
            if first_reading_s is None:
                first_reading_s = round(time.monotonic() - start, 3)
            if (msg.technology, msg.raw_units, msg.header.frame_id) != (TECH_PID, UNITS_PPM, args.frame):
                bad.append([msg.technology, msg.raw_units, msg.header.frame_id])
            readings += 1
            hit = msg.raw > HIT_THRESHOLD_PPM
            hits += hit
            window_hits += hit
            # A reliable Twist sent before the peer's reader is matched would be lost (volatile).
            if readings % args.twist_every == 0 and writer.get_publication_matched_status().current_count > 0:
                surge = window_hits > 0  # surge upwind after a hit, else cast
                writer.write(Twist(linear=Vector3(0.5 if surge else 0.2, 0.0, 0.0),
                                   angular=Vector3(0.0, 0.0, 0.0 if surge else 0.8)))
                sent += 1
                window_hits = 0
    writer.wait_for_acks(duration(seconds=2))

    print(json.dumps({
        "readings": readings,
        "hits": hits,
        "twists_sent": sent,
        "first_reading_s": first_reading_s,
        "bad_readings": bad[:5],
    }), flush=True)
    return 0 if sent > 0 and not bad else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mode", choices=["peer", "fake-bridge"], default="peer")
    parser.add_argument("--domain", type=int, default=0, help="DDS domain (ROS_DOMAIN_ID)")
    parser.add_argument("--rate", type=float, default=50.0, help="GasSensor readings per second")
    parser.add_argument("--frame", default="pid_link", help="header.frame_id of the readings")
    parser.add_argument("--seed", type=int, default=0, help="seed of the hit pattern")
    parser.add_argument("--hit-probability", type=float, default=0.1,
                        help="chance that a reading is 1.0 ppm (else 0.0 ppm)")
    parser.add_argument("--max-twists", type=int, default=6,
                        help="stop after this many Twists (fake-bridge: sent, peer: received)")
    parser.add_argument("--max-moves", type=int, default=1_000_000,
                        help="peer: stop after this many non-zero Twists (a bridge re-sends "
                             "its current command, stops included, several times a second)")
    parser.add_argument("--timeout", type=float, default=60.0, help="stop after this many seconds")
    parser.add_argument("--twist-every", type=int, default=10,
                        help="fake-bridge: publish one Twist per this many readings")
    parser.add_argument("--no-announce", action="store_true",
                        help="do not announce to 127.0.0.1; only answer participants that announce "
                             "themselves to us (checks discovery of a RustDDS-style announcer)")
    args = parser.parse_args()

    # The domain is created from an explicit XML config so the loopback-only settings always
    # apply; CYCLONEDDS_URI is set to the same XML in case anything creates a domain implicitly
    # (it also overrides a CYCLONEDDS_URI inherited from the caller's environment).
    config = loopback_config(args.domain, announce=not args.no_announce)
    os.environ["CYCLONEDDS_URI"] = config
    domain = Domain(args.domain, config)  # noqa: F841 (must stay alive while the participant runs)
    dp = DomainParticipant(args.domain)
    return run_peer(dp, args) if args.mode == "peer" else run_fake_bridge(dp, args)


if __name__ == "__main__":
    sys.exit(main())
