"""Prints a robot's telemetry as it comes, one line per message:

    python3 client-lib/python/examples/monitor.py --robot-name sim [--count N]

Mode and fault, the controller, the cycle and rejection counters, the state the newest cycle
answered, the command it published, and the end-to-end latency (sample stamp -> command sent)
p50 / p99 of the last window. Exits 0 after --count messages (default: until Ctrl-C), 1 when
no telemetry came within --timeout seconds.
"""

import argparse
import sys

from balance_client import ConnectError, FaultCode, IpcSettings, Mode, Monitor, Telemetry

END_TO_END = Telemetry.STAGE_NAMES.index("end_to_end")
P50 = Telemetry.PERCENTILE_NAMES.index("p50")
P99 = Telemetry.PERCENTILE_NAMES.index("p99")


def describe(code, enum):
    try:
        return enum(code).name.rstrip("_")
    except ValueError:
        return "unknown(%d)" % code


def line(t):
    state = " ".join("%s=%+.4f" % (n, v) for n, v in zip(Telemetry.STATE_NAMES, t.state))
    return (
        "seq=%d mode=%s fault=%s controller=%s cycles=%d rejected=%d %s i_l=%+.3f i_r=%+.3f "
        "e2e_p50=%.1fus e2e_p99=%.1fus"
        % (
            t.seq,
            describe(t.mode, Mode),
            describe(t.fault, FaultCode),
            t.controller() or "?",
            t.cycles,
            t.rejected,
            state,
            t.command_a[0],
            t.command_a[1],
            t.latency_ns[END_TO_END][P50] / 1e3,
            t.latency_ns[END_TO_END][P99] / 1e3,
        )
    )


def main(argv=None):
    p = argparse.ArgumentParser(description="Print a balanced robot's telemetry.")
    p.add_argument("--robot-name", default="sim", help="the daemon's robot_name (default sim)")
    p.add_argument("--ipc-prefix", default="iox2_", help="the daemon's [ipc] prefix")
    p.add_argument("--ipc-root", metavar="DIR", help="the daemon's [ipc] root_path")
    p.add_argument("--count", type=int, help="stop after this many messages")
    p.add_argument("--timeout", type=float, default=5.0, help="give up after this many seconds without telemetry")
    args = p.parse_args(argv)
    try:
        monitor = Monitor(args.robot_name, IpcSettings(prefix=args.ipc_prefix, root_path=args.ipc_root))
    except (ConnectError, ValueError) as e:
        sys.exit("monitor: %s" % e)
    printed = 0
    try:
        while args.count is None or printed < args.count:
            t = monitor.wait_telemetry(args.timeout)
            if t is None:
                print(
                    "monitor: no telemetry for robot %r within %g s; is balanced running with "
                    "ipc prefix %r?" % (args.robot_name, args.timeout, args.ipc_prefix),
                    file=sys.stderr,
                )
                return 1
            print(line(t), flush=True)
            printed += 1
    except KeyboardInterrupt:
        pass
    finally:
        monitor.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
