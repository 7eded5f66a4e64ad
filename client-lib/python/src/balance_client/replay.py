"""Replays a balance-sim trajectory to the daemon in lockstep and writes the currents it answers.

    python3 -m balance_client.replay --robot-name NAME [--ipc-prefix P] [--ipc-root DIR] \\
        --trajectory CSV --out CSV

Each row of the trajectory (columns t, x, x_dot, theta, theta_dot, psi, psi_dot; others are
ignored) becomes one simulated-clock state sample, published as ``balance-plant --mode
lockstep`` publishes it: the same session for probes and run, probes (FLAG_PROBE) until the
daemon answers, then one sample per row with ``seq`` going on from the probes and the stamp the
row's time in integer nanoseconds. The replay waits for the command answering each sample and
writes ``t,i_l,i_r`` with the currents a driver applies (zero for a non-finite command, as the
lockstep plant applies). Against ``balanced --set loop.clock=simulated`` with the trajectory's
controller and gains, they equal the trajectory's ``i_l`` and ``i_r`` bit for bit: the daemon
sees the same states at the same stamps as balance-sim's controller did. Floats are written
with ``repr``, which round-trips.

Exit codes: 0 done; 2 a usage, file or run error (one line on stderr naming what failed,
after writing the rows answered so far); 130 / 143 stopped by SIGINT / SIGTERM (rows so far
written).
"""

import argparse
import math
import signal
import sys

from .clock import monotonic_now_ns
from .driver import Driver
from .ipc import DEFAULT_PREFIX, ConnectError, IpcSettings, IpcSettingsError
from .messages import StateSample
from .names import InvalidRobotNameError

STATE_COLUMNS = ("x", "x_dot", "theta", "theta_dot", "psi", "psi_dot")

#: Longest of the --...-timeout-ms waits, ms (one hour), as balance-plant bounds its own.
MAX_WAIT_MS = 3_600_000

#: How long one probe waits for its answer before the next probe, s (balance-plant's 20 ms).
PROBE_WAIT_S = 0.020


class ReplayError(Exception):
    """A file or run failure; the message names the file, line or step."""


def stamp_ns_of(t, where):
    """The integer ns whose ``ns * 1e-9`` is ``t`` bit for bit: how balance-sim and the lockstep
    plant derive a step's time from its stamp (``balance_control::time::seconds_from_ns``), so
    this recovers the stamp the lockstep plant published for that row."""
    if not (math.isfinite(t) and t >= 0.0):
        raise ReplayError("%s: t = %r is not a finite time >= 0" % (where, t))
    ns = round(t * 1e9)
    if float(ns) * 1e-9 != t:
        raise ReplayError(
            "%s: t = %r is not a whole number of nanoseconds as balance-sim writes it" % (where, t)
        )
    return ns


def read_trajectory(path):
    """``[(t, stamp_ns, state)]`` of a trajectory CSV; errors name the file, line and column."""
    try:
        with open(path, newline="") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise ReplayError("--trajectory %s: cannot read: %s" % (path, e.strerror)) from None
    if not lines:
        raise ReplayError("--trajectory %s: is empty; expected a header line" % path)
    header = [c.strip() for c in lines[0].split(",")]
    missing = [c for c in ("t",) + STATE_COLUMNS if c not in header]
    if missing:
        raise ReplayError(
            "--trajectory %s:1: no column %s; the header has %s"
            % (path, ", ".join(missing), ",".join(header))
        )
    index = {c: header.index(c) for c in ("t",) + STATE_COLUMNS}
    rows = []
    previous = None
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        where = "--trajectory %s:%d" % (path, number)
        if len(fields) != len(header):
            raise ReplayError(
                "%s: has %d fields; the header has %d" % (where, len(fields), len(header))
            )
        values = {}
        for column, i in index.items():
            try:
                values[column] = float(fields[i])
            except ValueError:
                raise ReplayError(
                    "%s: column `%s` = %r is not a number" % (where, column, fields[i].strip())
                ) from None
        stamp = stamp_ns_of(values["t"], where)
        if previous is not None and stamp <= previous:
            raise ReplayError("%s: t = %r does not increase" % (where, values["t"]))
        previous = stamp
        rows.append((values["t"], stamp, [values[c] for c in STATE_COLUMNS]))
    if not rows:
        raise ReplayError("--trajectory %s: has no rows" % path)
    return rows


def sample_of(state, seq, session_id, stamp_ns, flags):
    return StateSample(
        seq=seq,
        session_id=session_id,
        stamp_ns=stamp_ns,
        x_m=state[0],
        x_dot_m_s=state[1],
        pitch_rad=state[2],
        pitch_rate_rad_s=state[3],
        yaw_rad=state[4],
        yaw_rate_rad_s=state[5],
        flags=flags,
    )


class Stopped(Exception):
    def __init__(self, signum):
        self.signum = signum


def _raise_stopped(signum, _frame):
    raise Stopped(signum)


def probe(driver, first, connect_timeout_ms, robot_name):
    """Probes until a command answers; returns the last probe's seq. Probes carry the first
    row's state and stamp (the lockstep plant's are its initial state at stamp 0, which is the
    first row of a balance-sim trajectory), so the run's first sample follows without a jump."""
    t, stamp, state = first
    deadline = monotonic_now_ns() + connect_timeout_ms * 1_000_000
    seq = 0
    while True:
        seq += 1
        driver.publish_state_sample(
            sample_of(
                state,
                seq,
                driver.session_id,
                stamp,
                StateSample.FLAG_SIMULATED_CLOCK | StateSample.FLAG_PROBE,
            )
        )
        if driver.wait_command_answering(seq, PROBE_WAIT_S) is not None:
            return seq
        if monotonic_now_ns() > deadline:
            raise ReplayError(
                "no daemon answered for robot %r within %d ms; is balanced running with the "
                "same robot_name and ipc prefix, and loop.clock = \"simulated\"?"
                % (robot_name, connect_timeout_ms)
            )


def replay(driver, rows, answer_timeout_ms, connect_timeout_ms, robot_name, answered):
    """Runs the lockstep; appends ``(t, i_l, i_r)`` to ``answered`` as the commands come."""
    probe_seq = probe(driver, rows[0], connect_timeout_ms, robot_name)
    timeout_s = answer_timeout_ms / 1e3
    for k, (t, stamp, state) in enumerate(rows):
        seq = probe_seq + k + 1
        driver.publish_state_sample(
            sample_of(state, seq, driver.session_id, stamp, StateSample.FLAG_SIMULATED_CLOCK)
        )
        command = driver.wait_command_answering(seq, timeout_s)
        if command is None:
            raise ReplayError(
                "step %d (t = %r): no command answered within %d ms" % (k, t, answer_timeout_ms)
            )
        if command.is_finite():
            answered.append((t, command.i_left_a, command.i_right_a))
        else:
            answered.append((t, 0.0, 0.0))


def write_currents(path, answered):
    with open(path, "w") as out:
        out.write("t,i_l,i_r\n")
        for t, left, right in answered:
            out.write("%r,%r,%r\n" % (t, left, right))


def bounded_ms(low, high):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError("%r is not a whole number of ms" % text) from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError("%d is out of range; allowed %d..=%d" % (value, low, high))
        return value

    return parse


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="python3 -m balance_client.replay",
        description="Replay a balance-sim trajectory to balanced in lockstep; write the "
        "currents it answers as t,i_l,i_r.",
    )
    p.add_argument("--robot-name", required=True, help="the daemon's robot_name")
    p.add_argument(
        "--ipc-prefix", default=DEFAULT_PREFIX, help="iceoryx2 file prefix; the daemon's [ipc] prefix"
    )
    p.add_argument("--ipc-root", metavar="DIR", help="iceoryx2 root path; the daemon's [ipc] root_path")
    p.add_argument("--trajectory", required=True, metavar="CSV", help="balance-sim run's trajectory")
    p.add_argument("--out", required=True, metavar="CSV", help="where to write t,i_l,i_r")
    p.add_argument(
        "--connect-timeout-ms",
        type=bounded_ms(1, MAX_WAIT_MS),
        default=10_000,
        help="how long to probe for the daemon, ms (1..=3600000, default 10000)",
    )
    p.add_argument(
        "--answer-timeout-ms",
        type=bounded_ms(1, MAX_WAIT_MS),
        default=2_000,
        help="give up when one answer takes longer, ms (1..=3600000, default 2000)",
    )
    return p.parse_args(argv)


def fail(message):
    print("balance_client.replay: %s" % message, file=sys.stderr)
    return 2


def main(argv=None):
    args = parse_args(argv)
    try:
        rows = read_trajectory(args.trajectory)
        # Before connecting: a run must not end with nowhere to put its answers.
        write_currents(args.out, [])
    except ReplayError as e:
        return fail(e)
    except OSError as e:
        return fail("--out %s: cannot create: %s" % (args.out, e.strerror))
    try:
        settings = IpcSettings(prefix=args.ipc_prefix, root_path=args.ipc_root)
        driver = Driver(args.robot_name, settings, command_timeout_ns=args.answer_timeout_ms * 1_000_000)
    except (ConnectError, IpcSettingsError, InvalidRobotNameError) as e:
        return fail(e)
    answered = []
    failure = None
    stopped = None
    previous = {s: signal.signal(s, _raise_stopped) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        replay(driver, rows, args.answer_timeout_ms, args.connect_timeout_ms, args.robot_name, answered)
    except Stopped as s:
        stopped = s.signum
    except ReplayError as e:
        failure = str(e)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        driver.close()
    try:
        write_currents(args.out, answered)
    except OSError as e:
        return fail("--out %s: cannot write: %s" % (args.out, e.strerror))
    if failure is not None:
        if answered:
            failure += " (the %d rows before it are in %s)" % (len(answered), args.out)
        return fail(failure)
    if stopped is not None:
        name = signal.Signals(stopped).name
        print(
            "balance_client.replay: stopped by %s after %d of %d rows; they are in %s"
            % (name, len(answered), len(rows), args.out),
            file=sys.stderr,
        )
        return 128 + stopped
    return 0


if __name__ == "__main__":
    sys.exit(main())
