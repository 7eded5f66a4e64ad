"""The loop a Python motor-driver integrator copies: read the hardware, publish the state,
apply the newest fresh command (zero current on the watchdog), at 1 kHz on absolute deadlines.

    python3 client-lib/python/examples/motor_driver.py --robot-name sim --seconds 5

The hardware here is a stand-in (``StandInHardware``: a robot standing still) so the example
runs anywhere; replace it with your vendor SDK (ODrive, moteus, VESC, python-can...). With
``--stand-in trajectory --trajectory FILE.csv`` the stand-in plays a balance-sim trajectory as
encoder counts and IMU readings instead, one row per period, so the daemon balances "a robot"
while you watch the loop work. ``--log FILE.csv`` writes every cycle; ``--help`` lists the rest.

Exit codes (also in ``--help``): 0 the run ended with fresh commands applied, from a daemon
that balanced (or pulsed) at some point; 1 no fresh command in the first second (or the whole
run, if shorter): no daemon answers for this robot name and prefix, and the driver says so
instead of running on zero current in silence; 2 a usage error; 4 the daemon answered but
never balanced: every fresh command carried zero current because it was disarmed, stopped or
in a fault (the usual case: this is a second run against a daemon that stopped safely when the
first run ended, and a new driver session needs ``balancectl arm``), and one line on stderr
names its mode and the ``balancectl`` command that fixes it; 128 + the signal after SIGINT /
SIGTERM (1 and 4 take precedence: they say why the motors got nothing). Whatever ends the
loop, the motors are left at zero current.

Everything robot-specific is in ``CONFIG`` below (or a TOML file with the same keys given
with ``--config``): how raw encoder counts and motor currents relate to the daemon's state and
commands. The daemon's conventions (the model's, see README.md):

* x is the axle's travel, positive forward; psi the heading, positive turning left (the right
  wheel ahead of the left): with each wheel's rolling angle phi positive when it rolls the
  robot forward, ``x = r (phi_l + phi_r) / 2`` and ``psi = r (phi_r - phi_l) / d``.
* pitch is positive leaning forward.
* A positive wheel current pushes that wheel to roll the robot forward; the daemon's
  ``k_m`` (config/robot.toml) is wheel torque per ampere, so a gearbox is folded into k_m
  (k_m = motor torque constant x gear ratio), and the current sent to the motor controller is
  the daemon's current with the mounting's sign.
"""

import argparse
import ctypes
import ctypes.util
import math
import os
import shlex
import signal
import sys
from collections import namedtuple

from balance_client import (
    CommandSource,
    ConnectError,
    Driver,
    FaultCode,
    IpcSettings,
    Mode,
    StateReading,
    monotonic_now_ns,
    sleep_until_ns,
)

#: Exit code when the daemon answered but never drove current (see the module docstring).
EXIT_NEVER_BALANCED = 4

EXIT_CODES = """exit codes:
  0    the run ended with fresh commands applied, from a daemon that balanced (or pulsed)
  1    no fresh command in the first second: no daemon answers this robot name and prefix
       (also: could not connect, or a bad --config)
  2    usage error: bad flag or value
  4    the daemon answered but never balanced: every fresh command carried zero current (it
       was disarmed, stopped or in a fault; a new driver session needs `balancectl arm`);
       stderr names its mode and the balancectl command to run
  128+N  ended by signal N (SIGINT, SIGTERM); 1 and 4 take precedence"""

#: Modes in which the daemon commands current; in every other its commands carry zero.
DRIVING_MODES = (Mode.Balancing, Mode.BringUp)

CONFIG = {
    # The daemon to serve: its robot_name and [ipc] prefix / root_path.
    "robot_name": "sim",
    "ipc_prefix": "iox2_",
    "ipc_root": None,
    # Loop rate, Hz; the daemon's loop.rate_hz.
    "rate_hz": 1000,
    # Zero current when no fresh command came for this long, ms (the driver's watchdog).
    "command_timeout_ms": 20,
    # After publishing, wait at most this long for the answer to this very sample before
    # applying the newest command, ms; at most half a period.
    "answer_wait_ms": 0.4,
    # Geometry, as in config/robot.toml: wheel radius r and the distance d between the wheels, m.
    "wheel_radius_m": 0.1,
    "track_width_m": 0.19,
    # Encoder counts per revolution of the shaft the encoder is on.
    "counts_per_rev": 4096,
    # Motor (encoder) revolutions per wheel revolution; 1 for a direct drive.
    "gear_ratio": 1.0,
    # +1 when the raw count increases as the wheel rolls the robot forward, else -1; and +1
    # when a positive motor-controller current rolls it forward. A mirrored right motor
    # usually has both -1.
    "left_encoder_sign": 1,
    "left_current_sign": 1,
    "right_encoder_sign": -1,
    "right_current_sign": -1,
    # +1 when the IMU's pitch angle and rate increase as the body leans forward.
    "imu_pitch_sign": 1,
}

#: What the hardware reports in its own units.
RawReading = namedtuple(
    "RawReading",
    "left_counts right_counts left_counts_per_s right_counts_per_s imu_pitch_rad imu_pitch_rate_rad_s",
)


class Conversion:
    """Raw hardware units <-> the daemon's state and currents, from CONFIG's numbers."""

    def __init__(self, config):
        self.r = float(config["wheel_radius_m"])
        self.d = float(config["track_width_m"])
        counts_per_wheel_rev = float(config["counts_per_rev"]) * float(config["gear_ratio"])
        self.rad_per_count = 2.0 * math.pi / counts_per_wheel_rev
        self.enc = (int(config["left_encoder_sign"]), int(config["right_encoder_sign"]))
        self.cur = (int(config["left_current_sign"]), int(config["right_current_sign"]))
        self.imu = int(config["imu_pitch_sign"])

    def state(self, raw):
        """The daemon's state from one raw reading."""
        phi_l = self.enc[0] * raw.left_counts * self.rad_per_count
        phi_r = self.enc[1] * raw.right_counts * self.rad_per_count
        w_l = self.enc[0] * raw.left_counts_per_s * self.rad_per_count
        w_r = self.enc[1] * raw.right_counts_per_s * self.rad_per_count
        return StateReading(
            x_m=self.r * (phi_l + phi_r) / 2.0,
            x_dot_m_s=self.r * (w_l + w_r) / 2.0,
            pitch_rad=self.imu * raw.imu_pitch_rad,
            pitch_rate_rad_s=self.imu * raw.imu_pitch_rate_rad_s,
            yaw_rad=self.r * (phi_r - phi_l) / self.d,
            yaw_rate_rad_s=self.r * (w_r - w_l) / self.d,
        )

    def motor_currents(self, left_a, right_a):
        """The motor controllers' currents for the daemon's wheel currents."""
        return (self.cur[0] * left_a, self.cur[1] * right_a)

    def raw(self, state):
        """The raw reading a robot in ``state`` gives (for the trajectory stand-in)."""
        x, x_dot, theta, theta_dot, psi, psi_dot = state
        # x = r (phi_l + phi_r) / 2 and psi = r (phi_r - phi_l) / d, solved for the wheels.
        phi_l = (x - psi * self.d / 2.0) / self.r
        phi_r = (x + psi * self.d / 2.0) / self.r
        w_l = (x_dot - psi_dot * self.d / 2.0) / self.r
        w_r = (x_dot + psi_dot * self.d / 2.0) / self.r
        per = self.rad_per_count
        return RawReading(
            # Encoders count whole steps.
            round(self.enc[0] * phi_l / per),
            round(self.enc[1] * phi_r / per),
            self.enc[0] * w_l / per,
            self.enc[1] * w_r / per,
            self.imu * theta,
            self.imu * theta_dot,
        )


class StandInHardware:
    """Stands in for the encoders, the IMU and the motor controllers: a robot standing still
    and upright. Replace ``read`` and ``apply_motor_currents`` with your SDK's calls."""

    def __init__(self):
        self.applied = (0.0, 0.0)

    def read(self):
        return RawReading(0, 0, 0.0, 0.0, 0.0, 0.0)

    def apply_motor_currents(self, left_a, right_a):
        self.applied = (left_a, right_a)


class TrajectoryHardware(StandInHardware):
    """The stand-in playing a balance-sim trajectory (its t, x, ..., psi_dot columns), one row
    per ``read``, as the raw readings a robot on that trajectory would give; the last row
    repeats once the file is used up."""

    COLUMNS = ("x", "x_dot", "theta", "theta_dot", "psi", "psi_dot")

    def __init__(self, path, conversion):
        super().__init__()
        with open(path) as f:
            lines = f.read().splitlines()
        header = lines[0].split(",")
        missing = [c for c in self.COLUMNS if c not in header]
        if missing:
            raise ValueError("--trajectory %s: no column %s" % (path, ", ".join(missing)))
        index = [header.index(c) for c in self.COLUMNS]
        self.rows = []
        for number, line in enumerate(lines[1:], start=2):
            fields = line.split(",")
            try:
                self.rows.append(conversion.raw([float(fields[i]) for i in index]))
            except (ValueError, IndexError):
                raise ValueError("--trajectory %s:%d: not a row of numbers" % (path, number)) from None
        if not self.rows:
            raise ValueError("--trajectory %s: has no rows" % path)
        self.next = 0

    def read(self):
        row = self.rows[min(self.next, len(self.rows) - 1)]
        self.next += 1
        return row


def realtime_setup(priority):
    """SCHED_FIFO ``priority`` and locked memory for this process, each step reported; the
    loop runs on regardless (a late sample is then the scheduler's doing, and it says so)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        print("motor_driver: SCHED_FIFO %d: ok" % priority, file=sys.stderr)
    except OSError as e:
        print("motor_driver: SCHED_FIFO %d: failed (%s)" % (priority, e.strerror), file=sys.stderr)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    MCL_CURRENT, MCL_FUTURE = 1, 2
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        print("motor_driver: mlockall: ok", file=sys.stderr)
    else:
        print(
            "motor_driver: mlockall: failed (%s)" % os.strerror(ctypes.get_errno()),
            file=sys.stderr,
        )


def balancectl_command(robot, prefix, root, verb):
    """``balancectl`` with the flags that reach this daemon, then ``verb``: ``--ipc-prefix`` and
    ``--ipc-root`` only when they are not the defaults, so the line is what one would type."""
    words = ["balancectl", "--robot-name", robot]
    if prefix != IpcSettings().prefix:
        words += ["--ipc-prefix", prefix]
    if root is not None:
        words += ["--ipc-root", shlex.quote(str(root))]
    return " ".join(words + [verb])


def never_balanced(robot, prefix, root, mode, fault, fresh):
    """The one line for a run the daemon answered (``fresh`` fresh commands) but never drove:
    the robot, the daemon's ``mode`` and ``fault`` codes from the newest fresh command, and what
    fixes it. The same line as the Rust ``balance_client::discovery::never_balanced``."""

    def name(codes, code):
        try:
            return codes(code).name
        except ValueError:  # a code this build does not know
            return "code %d" % code

    mode_name = name(Mode, mode)
    fault_text = "" if fault == FaultCode.None_ else ", fault %s" % name(FaultCode, fault)

    def run(verb):
        return "run `%s`" % balancectl_command(robot, prefix, root, verb)

    if mode == Mode.Disarmed:
        why, fix = "it holds zero current until armed", run("arm")
    elif mode == Mode.SafeStop and fault == FaultCode.ShutdownRequested:
        why, fix = "it is shutting down", "start balanced again"
    elif mode == Mode.SafeStop:
        why = "a safe stop never resumes for a new driver session, only after arm or reset"
        fix = run("arm")
    elif mode == Mode.Fault:
        # arm is refused in a latched fault.
        why, fix = "a fault is latched until reset", run("reset")
    elif mode == Mode.Armed:
        why = "it waits for a sample with |pitch| below limits.arm_angle_deg"
        fix = "check the pitch the driver sends (rad, positive leaning forward)"
    elif mode in DRIVING_MODES:
        why, fix = "it drives current", run("status")
    else:
        why, fix = "this build does not know that mode", run("status")
    return (
        "the daemon answered but never balanced: %d fresh commands for robot \"%s\", all with "
        "zero current; its mode as last seen: %s%s (%s); %s"
        % (fresh, robot, mode_name, fault_text, why, fix)
    )


def load_config(path):
    config = dict(CONFIG)
    if path is None:
        return config
    try:
        import tomllib
    except ImportError:
        sys.exit("motor_driver: --config needs Python 3.11 (tomllib); edit CONFIG instead")
    with open(path, "rb") as f:
        given = tomllib.load(f)
    unknown = sorted(set(given) - set(CONFIG))
    if unknown:
        sys.exit("motor_driver: --config %s: unknown key %s; known: %s" % (path, unknown[0], ", ".join(CONFIG)))
    config.update(given)
    return config


def parse_args(argv):
    p = argparse.ArgumentParser(
        description="A Python motor driver for balanced.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", metavar="TOML", help="overrides of CONFIG's keys")
    p.add_argument("--robot-name", help="the daemon's robot_name (default: CONFIG)")
    p.add_argument("--ipc-prefix", help="iceoryx2 file prefix (default: CONFIG)")
    p.add_argument("--ipc-root", metavar="DIR", help="iceoryx2 root path (default: CONFIG)")
    p.add_argument("--seconds", type=float, default=2.0, help="how long to run (default 2)")
    p.add_argument(
        "--stand-in",
        choices=("rest", "trajectory"),
        default="rest",
        help="what the stand-in hardware reports: a robot at rest, or --trajectory's rows",
    )
    p.add_argument("--trajectory", metavar="CSV", help="balance-sim trajectory for --stand-in trajectory")
    p.add_argument("--rt-priority", type=int, metavar="N", help="SCHED_FIFO N (1..99) and mlockall")
    p.add_argument("--log", metavar="CSV", help="write every cycle: state sent, command, currents applied")
    args = p.parse_args(argv)
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 86_400):
        p.error("--seconds %r: allowed finite, > 0 and <= 86400" % args.seconds)
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        p.error("--rt-priority %d: allowed 1..=99" % args.rt_priority)
    if (args.stand_in == "trajectory") != (args.trajectory is not None):
        p.error("--stand-in trajectory and --trajectory go together")
    return args


def percentile(sorted_values, q):
    if not sorted_values:
        return 0
    return sorted_values[round((len(sorted_values) - 1) * q)]


def main(argv=None):
    args = parse_args(argv)
    config = load_config(args.config)
    for key in ("robot_name", "ipc_prefix", "ipc_root"):
        if getattr(args, key) is not None:
            config[key] = getattr(args, key)
    rate_hz = float(config["rate_hz"])
    if not 1 <= rate_hz <= 10_000:
        sys.exit("motor_driver: rate_hz = %r: allowed 1..=10000" % rate_hz)
    period_ns = round(1e9 / rate_hz)
    answer_wait_s = min(float(config["answer_wait_ms"]) / 1e3, period_ns / 2e9)
    conversion = Conversion(config)
    try:
        hardware = (
            TrajectoryHardware(args.trajectory, conversion)
            if args.stand_in == "trajectory"
            else StandInHardware()
        )
    except (OSError, ValueError) as e:
        sys.exit("motor_driver: %s" % e)

    stop = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, _frame: stop.append(signum))
    if args.rt_priority is not None:
        realtime_setup(args.rt_priority)

    try:
        driver = Driver(
            config["robot_name"],
            IpcSettings(prefix=config["ipc_prefix"], root_path=config["ipc_root"]),
            command_timeout_ns=round(float(config["command_timeout_ms"]) * 1e6),
        )
    except (ConnectError, ValueError) as e:
        sys.exit("motor_driver: %s" % e)

    log = open(args.log, "w") if args.log else None
    if log:
        log.write(
            "cycle,stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,source,mode,fault,"
            "i_l,i_r,motor_l,motor_r\n"
        )
    by_source = {s: 0 for s in CommandSource}
    # Whether any fresh command came from a daemon driving current, and the mode and fault of
    # the newest fresh command, which explain a run that never was.
    driven = False
    last_fresh = None
    round_trips_ns = []
    cycles = round(args.seconds * rate_hz)
    next_wake = monotonic_now_ns() + period_ns
    done = 0
    try:
        for cycle in range(cycles):
            sleep_until_ns(next_wake)
            if stop:
                break
            # A late wake-up does not catch up with a burst: one sample per period, always
            # (the daemon takes a burst of seq for a forged jump).
            next_wake = max(next_wake + period_ns, monotonic_now_ns() + period_ns // 2)

            # 1. Read the hardware, 2. publish at once, so the stamp is the sensing time.
            reading = conversion.state(hardware.read())
            sent = driver.publish_state(reading)
            # 3. Give the daemon a moment to answer this very sample ...
            if driver.wait_command_answering(sent.seq, answer_wait_s) is not None:
                round_trips_ns.append(monotonic_now_ns() - sent.stamp_ns)
            # 4. ... then apply exactly what the watchdog allows: the newest fresh command,
            #    else zero current.
            view = driver.latest_command()
            motor = conversion.motor_currents(*view.currents_a())
            hardware.apply_motor_currents(*motor)
            by_source[view.source] += 1
            if view.source is CommandSource.FRESH:
                last_fresh = (int(view.command.mode), int(view.command.fault))
                driven = driven or last_fresh[0] in DRIVING_MODES
            done += 1
            if done == round(rate_hz) and by_source[CommandSource.FRESH] == 0:
                # A driver started with the wrong robot name or prefix would otherwise run on
                # the watchdog's zero current without a word.
                break
            if log:
                received = view.received
                log.write(
                    "%d,%d,%r,%r,%r,%r,%r,%r,%s,%d,%d,%r,%r,%r,%r\n"
                    % (
                        (cycle, sent.stamp_ns)
                        + tuple(reading)
                        + (
                            view.source.name,
                            received.mode if received is not None else -1,
                            received.fault if received is not None else -1,
                        )
                        + view.currents_a()
                        + motor
                    )
                )
        # The run is over: say so, so the daemon disarms (``driver end``) instead of waiting
        # for the samples to go stale.
        driver.end_session(conversion.state(hardware.read()))
    finally:
        # Whatever ended the loop, the motors are left with zero current.
        hardware.apply_motor_currents(0.0, 0.0)
        driver.close()
        if log:
            log.close()

    round_trips_ns.sort()
    print(
        "motor_driver: %d cycles at %g Hz for robot %s: %s"
        % (
            done,
            rate_hz,
            config["robot_name"],
            ", ".join("%d %s" % (n, s.value) for s, n in by_source.items()),
        )
    )
    print(
        "motor_driver: state published -> its answer received: p50 %.1f us, p99 %.1f us, "
        "max %.1f us (%d answered within %.0f us)"
        % (
            percentile(round_trips_ns, 0.5) / 1e3,
            percentile(round_trips_ns, 0.99) / 1e3,
            (round_trips_ns[-1] if round_trips_ns else 0) / 1e3,
            len(round_trips_ns),
            answer_wait_s * 1e6,
        )
    )
    if by_source[CommandSource.FRESH] == 0:
        print(
            "motor_driver: no fresh command in %d cycles: is balanced running for robot "
            "%r with ipc prefix %r?" % (done, config["robot_name"], config["ipc_prefix"]),
            file=sys.stderr,
        )
        return 1
    if not driven:
        # Answered, but never driven: the "N fresh" above alone would hide that every one of
        # those commands was zero current.
        print(
            "motor_driver: "
            + never_balanced(
                config["robot_name"],
                config["ipc_prefix"],
                config["ipc_root"],
                last_fresh[0],
                last_fresh[1],
                by_source[CommandSource.FRESH],
            ),
            file=sys.stderr,
        )
        return EXIT_NEVER_BALANCED
    if stop:
        return 128 + stop[0]
    return 0


if __name__ == "__main__":
    sys.exit(main())
