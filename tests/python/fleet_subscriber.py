"""An independent fleet reader: PyPI's eclipse-zenoh, not our Rust.

Subscribes to every robot's telemetry, state, transitions and bridge counts and watches their
liveliness tokens, decoding the 16-byte attachment (seq, stamp_ns: little-endian u64) of each
sample. Prints one JSON line per second with what it saw so far (and one per liveliness
event), so the test can follow it while it runs.

--stall-after S --stall-for T: T seconds of sleep inside the first state callback after S
seconds, which stops this session reading altogether (zenoh calls callbacks on its receive
thread): a desk that hangs.
"""

import argparse
import json
import struct
import sys
import threading
import time

import zenoh

parser = argparse.ArgumentParser()
parser.add_argument("--connect", required=True)
parser.add_argument("--seconds", type=float, required=True)
parser.add_argument("--stall-after", type=float, default=None)
parser.add_argument("--stall-for", type=float, default=0.0)
args = parser.parse_args()

conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", "[]")
session = zenoh.open(conf)

lock = threading.Lock()
start = time.monotonic()
robots = {}
stalled = {"done": False, "from": None, "to": None}


def robot_entry(robot):
    return robots.setdefault(
        robot,
        {
            "telemetry": 0,
            "state": 0,
            "transitions": 0,
            "transition_indices": [],
            "bad_attachments": 0,
            "last_state_seq": None,
            "last_state_age_ms": None,
            "min_state_age_ms_last_s": None,
            "mode": None,
            "alive": None,
            "bridge": None,
        },
    )


def stamp_of(sample):
    att = sample.attachment
    if att is None:
        return None
    raw = att.to_bytes()
    if len(raw) != 16:
        return None
    return struct.unpack("<QQ", raw)


def robot_of(key):
    parts = str(key).split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == "balanced" else None


def on_sample(sample):
    key = str(sample.key_expr)
    robot = robot_of(key)
    channel = key.split("/")[-1]
    if robot is None:
        return
    stamp = stamp_of(sample)
    if (
        channel == "state"
        and args.stall_after is not None
        and not stalled["done"]
        and time.monotonic() - start >= args.stall_after
    ):
        stalled["done"] = True
        stalled["from"] = time.monotonic() - start
        time.sleep(args.stall_for)
        stalled["to"] = time.monotonic() - start
    with lock:
        r = robot_entry(robot)
        if stamp is None:
            r["bad_attachments"] += 1
            return
        seq, stamp_ns = stamp
        body = json.loads(sample.payload.to_bytes())
        if channel == "telemetry":
            r["telemetry"] += 1
            r["mode"] = body.get("mode")
        elif channel == "state":
            r["state"] += 1
            if r["last_state_seq"] is not None and seq <= r["last_state_seq"]:
                r["bad_attachments"] += 1
            r["last_state_seq"] = seq
            # Same host: the robot's CLOCK_MONOTONIC is this process's time.monotonic_ns().
            age = (time.monotonic_ns() - stamp_ns) / 1e6
            r["last_state_age_ms"] = age
            m = r["min_state_age_ms_last_s"]
            r["min_state_age_ms_last_s"] = age if m is None else min(m, age)
        elif channel == "transitions":
            r["transitions"] += 1
            if body["index"] != seq:
                r["bad_attachments"] += 1
            r["transition_indices"].append(seq)
        elif channel == "bridge":
            r["bridge"] = body


def on_liveliness(sample):
    robot = robot_of(sample.key_expr)
    if robot is None:
        return
    alive = sample.kind == zenoh.SampleKind.PUT
    with lock:
        robot_entry(robot)["alive"] = alive
        print(json.dumps({"event": "liveliness", "robot": robot, "alive": alive,
                          "t": time.monotonic() - start}), flush=True)


subs = [session.declare_subscriber(f"balanced/*/{c}", on_sample)
        for c in ("telemetry", "state", "transitions", "bridge")]
live = session.liveliness().declare_subscriber("balanced/*/alive", on_liveliness, history=True)

while time.monotonic() - start < args.seconds:
    time.sleep(1.0)
    with lock:
        print(json.dumps({"event": "summary", "t": time.monotonic() - start,
                          "stalled": stalled, "robots": robots}), flush=True)
        for r in robots.values():
            r["min_state_age_ms_last_s"] = None
session.close()
