"""Reads a balanced run's MCAP recording and HdrHistogram interval log with the reference
readers (PyPI `mcap`, `hdrhistogram`), never the project's own code, and prints what they
hold as one JSON object for the Rust test to judge.

usage: read_run.py RUN.mcap RUN.hlog
"""
import json
import sys
from collections import Counter, defaultdict

from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader
from mcap.reader import make_reader


def read_mcap(path):
    counts = Counter()
    seqs = defaultdict(list)
    schemas = {}
    modes = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            schemas[channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
            if channel.message_encoding == "json":
                seqs[channel.topic].append(json.loads(message.data)["seq"])
            elif channel.topic == "/mode":
                modes.append(len(message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        summary = reader.get_summary()
        chunks = len(summary.chunk_indexes) if summary else 0
        compression = sorted({c.compression for c in summary.chunk_indexes}) if summary else []
    return {
        "counts": counts,
        "seqs": seqs,
        "schemas": schemas,
        "metadata": metadata,
        "chunks": chunks,
        "compression": compression,
    }


def read_hlog(path):
    reader = HistogramLogReader(path, HdrHistogram(1, 1_000_000_000, 3))
    intervals = Counter()
    totals = Counter()
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        tag = h.get_tag() or ""
        intervals[tag] += 1
        totals[tag] += h.get_total_count()
    return {"intervals": intervals, "totals": totals}


if __name__ == "__main__":
    print(json.dumps({"mcap": read_mcap(sys.argv[1]), "hlog": read_hlog(sys.argv[2])}))
