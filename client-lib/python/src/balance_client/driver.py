"""The motor-driver side: publish state, apply the newest valid command.

The semantics are those of ``client-lib/src/driver.rs``: a random non-zero session id per
driver, ``seq`` from 1 increasing within a session, and a watchdog on the driver's own clock
that substitutes zero current unless the newest command is fresh, finite and answers this
driver's session.
"""

import enum
import secrets
from collections import namedtuple

from . import ipc
from .clock import monotonic_now_ns
from .ipc import Connector, IpcSettings, qos
from .messages import CurrentCommand, FaultCode, Mode, StateSample
from .names import ServiceNames

#: The default command timeout, ns: 20 periods at 1 kHz.
DEFAULT_COMMAND_TIMEOUT_NS = 20_000_000

#: One sensor reading, in the units of ``StateSample``; ``Driver.publish_state`` adds seq,
#: session and stamp.
StateReading = namedtuple(
    "StateReading",
    "x_m x_dot_m_s pitch_rad pitch_rate_rad_s yaw_rad yaw_rate_rad_s",
    defaults=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
)


class CommandSource(enum.Enum):
    """Why ``CommandView.command`` is what it is."""

    #: The newest command, received within the timeout, finite, answering this session.
    FRESH = "fresh"
    #: The newest command is older than the command timeout: the daemon is dead or stuck.
    TIMED_OUT = "timed out"
    #: The newest command has a NaN or infinite current.
    NON_FINITE = "non-finite"
    #: The newest command answers another session (a previous driver run) or none (0).
    OTHER_SESSION = "other session"
    #: Nothing received since this driver connected.
    NEVER_RECEIVED = "never received"


class CommandView(namedtuple("CommandView", "command source received age_ns")):
    """What to apply now (``command``: zero current unless ``source`` is FRESH), why, the newest
    command actually received (even when refused), and its age on this driver's clock."""

    __slots__ = ()

    def is_fresh(self):
        return self.source is CommandSource.FRESH

    def currents_a(self):
        """``(left, right)`` current to apply, A."""
        return (self.command.i_left_a, self.command.i_right_a)


class StatePublishError(Exception):
    """A sample the daemon would reject was refused before it was sent."""


class Driver:
    """The motor driver's connection to the daemon.

    Publishes ``StateSample``s, receives ``CurrentCommand``s and guards the motors with its own
    watchdog: the daemon stops commanding current when it detects a fault, but if the daemon
    itself dies or hangs nobody sends that zero, so ``latest_command`` returns zero current
    once the newest command is older than the timeout, non-finite, or answers another session.
    Call it every cycle and apply exactly what it returns.

    iceoryx2 ports are bound to the thread that created them: use the driver on that thread.
    """

    def __init__(self, robot_name, ipc_settings=None, command_timeout_ns=DEFAULT_COMMAND_TIMEOUT_NS):
        """Opens the state and command services, creating them if the daemon is not running yet,
        so the driver may start first. ``command_timeout_ns``: how long a received command stays
        valid; pick it from the plant (the longest time the robot may run on one current)."""
        if int(command_timeout_ns) <= 0:
            raise ValueError("command_timeout_ns = %r: must be > 0" % (command_timeout_ns,))
        self.names = ServiceNames(robot_name)
        c = Connector(robot_name, ipc_settings or IpcSettings())
        self._node = c.node("driver")
        state = c.pubsub(self._node, self.names.state, StateSample, qos.STATE)
        self._state_publisher = c.publisher(state, self.names.state, "motor driver", "state samples")
        state_event = c.event(self._node, self.names.state_event, qos.EVENT)
        self._state_notifier = c.notifier(state_event, self.names.state_event)
        command = c.pubsub(self._node, self.names.command, CurrentCommand, qos.COMMAND)
        self._command_subscriber = c.subscriber(
            command, self.names.command, "motor driver", "commands"
        )
        command_event = c.event(self._node, self.names.command_event, qos.EVENT)
        self._command_listener = c.listener(command_event, self.names.command_event)
        # The factories are kept so the ports' services stay open as long as the driver.
        self._services = (state, state_event, command, command_event)

        self.session_id = new_session_id()
        self.command_timeout_ns = int(command_timeout_ns)
        self.receive_errors = 0
        self._next_seq = 1
        self._last_published = None  # (session_id, seq)
        self._current_session = self.session_id
        self._newest = None  # (command, received_ns)

    def close(self):
        """Releases the ports and the node (ports first); the driver is unusable afterwards."""
        for port in (
            self._state_publisher,
            self._state_notifier,
            self._command_subscriber,
            self._command_listener,
        ):
            port.delete()
        self._services = ()
        self._node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def publish_state(self, reading):
        """Publishes a reading stamped now (CLOCK_MONOTONIC) with the next ``seq`` of this
        session and wakes the daemon; call it right after reading the sensors so the stamp is
        the sensing time. Returns the sample as sent."""
        return self._publish_reading(reading, 0)

    def end_session(self, reading):
        """Publishes ``reading`` as this driver's last sample (``FLAG_SESSION_END``): call it
        once when the driver stops on purpose, so the daemon ends the session (a balancing
        robot is disarmed with cause ``DriverEnded``) instead of waiting for the samples to
        go stale. Apply zero current afterwards. Returns the sample as sent."""
        return self._publish_reading(reading, StateSample.FLAG_SESSION_END)

    def _publish_reading(self, reading, flags):
        sample = StateSample(
            seq=self._next_seq,
            session_id=self.session_id,
            stamp_ns=monotonic_now_ns(),
            x_m=reading.x_m,
            x_dot_m_s=reading.x_dot_m_s,
            pitch_rad=reading.pitch_rad,
            pitch_rate_rad_s=reading.pitch_rate_rad_s,
            yaw_rad=reading.yaw_rad,
            yaw_rate_rad_s=reading.yaw_rate_rad_s,
            flags=flags,
        )
        self.publish_state_sample(sample)
        return sample

    def publish_state_sample(self, sample):
        """Publishes a sample the caller filled completely (a simulator with
        ``FLAG_SIMULATED_CLOCK``, or hardware with its own sensing stamps).

        Refuses session 0 and a ``seq`` that does not increase within a session, which the
        daemon would reject as a replay. A new ``session_id`` starts a new session, whose
        commands are then the only ones accepted.
        """
        if sample.session_id == 0:
            raise StatePublishError("session_id 0 is never valid: the daemon rejects it")
        if self._last_published is not None:
            session, previous = self._last_published
            if session == sample.session_id and sample.seq <= previous:
                raise StatePublishError(
                    "seq %d does not increase within session %d (previous %d): the daemon "
                    "would reject it as a replay" % (sample.seq, session, previous)
                )
        self._state_publisher.send_copy(sample)
        self._state_notifier.notify()
        self._last_published = (sample.session_id, sample.seq)
        self._current_session = sample.session_id
        if sample.session_id == self.session_id:
            self._next_seq = sample.seq + 1

    def latest_command(self):
        """The command to apply now: the newest valid command, or zero current with the reason.

        Drains everything the daemon sent since the last call and stamps the newest with this
        driver's clock, so call it every cycle. Never raises (the motors must always get a
        current): receive errors are counted in ``receive_errors`` and the watchdog times out.
        """
        try:
            self._receive_into_newest()
        except Exception:
            self.receive_errors += 1
        return self._judge(monotonic_now_ns())

    def wait_command(self, timeout_s):
        """Waits up to ``timeout_s`` for a new command and returns it unjudged (it may be
        non-finite: apply ``latest_command``, not this); None on timeout."""
        return self._wait_where(timeout_s, lambda c: True)

    def wait_command_answering(self, seq, timeout_s):
        """Lockstep helper: waits up to ``timeout_s`` for a command answering sample ``seq`` (or
        a later one) of the current session, skipping older answers; None on timeout."""
        session = self._current_session
        return self._wait_where(
            timeout_s, lambda c: c.answers_session_id == session and c.answers_seq >= seq
        )

    def _wait_where(self, timeout_s, accept):
        def poll():
            c = self._receive_into_newest()
            return c if c is not None and accept(c) else None

        return ipc.wait_for(poll, self._command_listener, int(timeout_s * 1e9))

    def _receive_into_newest(self):
        got = ipc.receive_newest(self._command_subscriber, CurrentCommand)
        if got is not None:
            self._newest = (got, monotonic_now_ns())
        return got

    def _judge(self, now_ns):
        if self._newest is None:
            return CommandView(
                CurrentCommand.zero(Mode.Disarmed, FaultCode.None_),
                CommandSource.NEVER_RECEIVED,
                None,
                None,
            )
        command, received_ns = self._newest
        age_ns = max(0, now_ns - received_ns)
        answers = command.answers_session_id
        if age_ns > self.command_timeout_ns:
            source = CommandSource.TIMED_OUT
        elif not command.is_finite():
            source = CommandSource.NON_FINITE
        elif answers == 0 or answers != self._current_session:
            # 0 answers no sample: a zero command of a daemon that has nothing to answer.
            source = CommandSource.OTHER_SESSION
        else:
            source = CommandSource.FRESH
        applied = command if source is CommandSource.FRESH else CurrentCommand.zero(Mode.SafeStop)
        return CommandView(applied, source, command, age_ns)


def new_session_id():
    """A random, non-zero 64-bit session id from the OS's random source."""
    while True:
        session = secrets.randbits(64)
        if session != 0:
            return session
