#!/usr/bin/env python3
"""Independent re-encoder for plume-bridge MCAP sessions (mcap + mcap-ros2-support, not Rust).

Reads IN.mcap (profile ros2, message encoding cdr, schema encoding ros2msg), decodes every message
into Python objects with mcap_ros2's DecoderFactory, and writes OUT.mcap with mcap_ros2's Writer,
re-encoding every message from its decoded fields with the ros2msg definition recorded in IN.
Topics, channel metadata, log_time, publish_time, sequence and file order are kept; all metadata
records and attachments are copied unchanged, and a metadata record "plume.reencoded" is added.
If the bridge writes CDR the way ROS 2 does, OUT's payloads are byte-identical to IN's.

Run (requirements: bridge/peers/requirements.txt):
    python3 bridge/peers/reencode_session.py IN.mcap OUT.mcap

Network safety: this script only reads and writes files; it starts no DDS participant and opens
no socket.
"""

import argparse
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

REENCODED_NAME = "plume.reencoded"
REENCODED_BY = {"reencoded_by": "mcap-ros2-support 0.6.0 via bridge/peers/reencode_session.py"}


def register_channel(writer: Writer, topic: str, schema_id: int, metadata: dict) -> None:
    """Register an output channel that keeps the input channel's metadata.

    mcap_ros2's Writer registers a channel by itself on a topic's first write_message, but with
    empty metadata (rosbag2 keeps e.g. offered_qos_profiles there). So register it through the
    underlying mcap writer and tell the ros2 Writer to use it (mcap-ros2-support 0.6.0 internals:
    `_writer` is the mcap Writer, `_channel_ids` maps topic to channel id).
    """
    channel_id = writer._writer.register_channel(
        topic=topic, message_encoding=MessageEncoding.CDR, schema_id=schema_id, metadata=metadata
    )
    writer._channel_ids[topic] = channel_id


def reencode(in_path: str, out_path: str) -> Counter:
    per_topic = Counter()
    with open(in_path, "rb") as fin, open(out_path, "wb") as fout:
        reader = make_reader(fin, decoder_factories=[DecoderFactory()])
        writer = Writer(fout)

        for metadata in reader.iter_metadata():
            writer.add_metadata(metadata.name, dict(metadata.metadata))
        for att in reader.iter_attachments():
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)

        out_schemas = {}  # input schema id -> output mcap Schema
        channel_of_topic = {}  # topic -> input channel id (the ros2 Writer keys channels by topic)
        # log_time_order=False: messages come in file order, which is the order OUT keeps.
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            if channel.message_encoding != MessageEncoding.CDR or schema is None \
                    or schema.encoding != SchemaEncoding.ROS2:
                raise SystemExit(f"{in_path}: topic {channel.topic} is not cdr/ros2msg "
                                 f"({channel.message_encoding}, {schema and schema.encoding})")
            if schema.id not in out_schemas:
                out_schemas[schema.id] = writer.register_msgdef(schema.name, schema.data.decode())
            out_schema = out_schemas[schema.id]
            known = channel_of_topic.setdefault(channel.topic, channel.id)
            if known != channel.id:
                raise SystemExit(f"{in_path}: topic {channel.topic} has several channels; "
                                 "mcap_ros2's Writer supports one channel per topic")
            if per_topic[channel.topic] == 0:
                register_channel(writer, channel.topic, out_schema.id, dict(channel.metadata))
            writer.write_message(
                topic=channel.topic,
                schema=out_schema,
                message=decoded,
                log_time=message.log_time,
                publish_time=message.publish_time,
                sequence=message.sequence,
            )
            per_topic[channel.topic] += 1

        writer.add_metadata(REENCODED_NAME, REENCODED_BY)
        writer.finish()
    return per_topic


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("input", metavar="IN.mcap")
    parser.add_argument("output", metavar="OUT.mcap")
    args = parser.parse_args()

    per_topic = reencode(args.input, args.output)
    for topic, count in sorted(per_topic.items()):
        print(f"{topic}: {count} messages")
    print(f"total: {sum(per_topic.values())} messages re-encoded into {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
