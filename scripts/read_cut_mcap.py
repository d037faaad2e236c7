#!/usr/bin/env python3
"""Reads an MCAP run log the bench did not finish (no summary, index or footer) with python
mcap's stream reader, which reads records front to back and so gets every chunk flushed
before the cut. (mcap.reader.make_reader seeks to the footer first and fails on such a file
with a misleading "record has length ... that exceeds limit".)

Usage: python3 scripts/read_cut_mcap.py RUN.mcap    (pip install mcap)
Prints the messages per topic and whether the file ends early.
"""
import sys

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message
from mcap.stream_reader import StreamReader


def main(path):
    topics, counts, complete = {}, {}, False
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id, "?")
                    counts[topic] = counts.get(topic, 0) + 1
                elif isinstance(record, Footer):
                    complete = True
        except (McapError, EOFError) as e:
            # the cut: the records before it are whole (the writer closes a chunk at a time)
            print(f"the file ends early ({type(e).__name__}): it was cut", file=sys.stderr)
    for topic in sorted(counts):
        print(f"{topic} {counts[topic]}")
    print("complete" if complete else "INCOMPLETE")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
