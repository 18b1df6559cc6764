#!/usr/bin/env python3
"""Independent indexed reader for MCAP recordings (Python's `mcap` package, not Rust).

Opens FILE with mcap's SeekingReader, the reader a viewer uses: it reads the summary at the
end of the file (statistics, chunk indexes) and then only the chunks it needs. Prints one JSON
object:

    chunk_indexes      how many chunk indexes the summary holds (0: no index to use)
    indexed_chunks     chunk indexes that point at a chunk with message indexes
    statistics         the summary's message count (null without statistics)
    by_topic           messages per topic, read through the chunk indexes
    window             messages with log time in [START, END), when --window START END is given,
                       found through the chunk indexes' time ranges
    decoded            messages decoded from their recorded ros2msg schemas (mcap-ros2-support)

With no chunk indexes, SeekingReader would fall back to a full linear read: this script reports
0 chunk indexes and reads nothing, so that a caller sees an unindexed file for what it is.

Run (requirements: bridge/peers/requirements.txt):
    python3 bridge/peers/read_indexed.py FILE [--window START END]

Network safety: this script only reads a file; it opens no socket.
"""

import argparse
import json
import sys
from collections import Counter

from mcap.reader import SeekingReader
from mcap_ros2.decoder import DecoderFactory


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("--window", nargs=2, type=int, metavar=("START", "END"))
    args = parser.parse_args()
    with open(args.file, "rb") as f:
        reader = SeekingReader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        chunk_indexes = [] if summary is None else summary.chunk_indexes
        report = {
            "chunk_indexes": len(chunk_indexes),
            "indexed_chunks": sum(1 for c in chunk_indexes if c.message_index_offsets),
            "statistics": None
            if summary is None or summary.statistics is None
            else summary.statistics.message_count,
            "by_topic": {},
            "window": None,
            "decoded": 0,
        }
        if chunk_indexes:
            by_topic = Counter(
                channel.topic for _, channel, _ in reader.iter_messages(log_time_order=False)
            )
            report["by_topic"] = dict(by_topic)
            if args.window:
                start, end = args.window
                report["window"] = sum(
                    1 for _ in reader.iter_messages(starting_at=start, ending_before=end)
                )
            report["decoded"] = sum(1 for _ in reader.iter_decoded_messages())
    json.dump(report, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
