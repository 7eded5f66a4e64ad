"""The operator side: read telemetry, send setpoints and requests (``client-lib/src/monitor.rs``)."""

from collections import namedtuple

from . import ipc
from .clock import monotonic_now_ns
from .ipc import Connector, IpcSettings, qos
from .messages import Setpoint, Telemetry
from .names import ServiceNames

#: What became of one setpoint or request (``Monitor.wait_verdict``). ``kind`` is "verdict"
#: (``entry`` is the daemon's ``VerdictEntry``), "unrecorded" (taken, but its verdict was
#: pushed out of telemetry by newer requests: accepted or refused, nobody can tell) or
#: "not taken" (no telemetry within the timeout showed it taken). ``telemetry`` is the message
#: that decided (None for "not taken").
VerdictWait = namedtuple("VerdictWait", "kind entry telemetry")


class Monitor:
    """An operator's connection to a daemon: telemetry in, setpoints and requests out.

    Setpoints have no history: one sent while no daemon runs is lost, by design (a daemon
    started later must not act on an old "arm"). A setpoint lives in this monitor's shared
    memory until the daemon takes it, and iceoryx2 discards it if the monitor goes first, so
    call ``wait_setpoint_taken`` before exiting.
    """

    def __init__(self, robot_name, ipc_settings=None):
        self.names = ServiceNames(robot_name)
        c = Connector(robot_name, ipc_settings or IpcSettings())
        self._node = c.node("monitor")
        telemetry = c.pubsub(self._node, self.names.telemetry, Telemetry, qos.TELEMETRY)
        self._telemetry_subscriber = c.subscriber(telemetry, self.names.telemetry)
        event = c.event(self._node, self.names.telemetry_event, qos.EVENT)
        self._telemetry_listener = c.listener(event, self.names.telemetry_event)
        # No setpoint event service: the daemon polls setpoints once per control cycle.
        setpoint = c.pubsub(self._node, self.names.setpoint, Setpoint, qos.SETPOINT)
        self._setpoint_publisher = c.publisher(setpoint, self.names.setpoint, "operator", "setpoints")
        self._services = (telemetry, event, setpoint)
        self._latest = None
        self._last_seq = 0

    def close(self):
        for port in (self._telemetry_subscriber, self._telemetry_listener, self._setpoint_publisher):
            port.delete()
        self._services = ()
        self._node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def latest_telemetry(self):
        """The newest telemetry seen so far (kept across calls), or None if none arrived."""
        t = ipc.receive_newest(self._telemetry_subscriber, Telemetry)
        if t is not None:
            self._latest = t
        return self._latest

    def wait_telemetry(self, timeout_s):
        """Waits up to ``timeout_s`` for telemetry newer than any seen; None on timeout."""

        def poll():
            t = ipc.receive_newest(self._telemetry_subscriber, Telemetry)
            if t is not None:
                self._latest = t
            return t

        # Telemetry comes a few times a second: no reason to spin for it.
        return ipc.wait_for(poll, self._telemetry_listener, int(timeout_s * 1e9), spin_ns=0)

    def send_setpoint(self, setpoint):
        """Sends a setpoint with ``seq`` set to CLOCK_MONOTONIC ns (strictly increasing for this
        monitor, so setpoints of several operators order by time); returns that seq."""
        seq = max(monotonic_now_ns(), self._last_seq + 1)
        s = setpoint.copy()
        s.seq = seq
        self._setpoint_publisher.send_copy(s)
        self._last_seq = seq
        return seq

    def send_request(self, request):
        """Sends a mode request (``messages.Request``); returns the seq used."""
        return self.send_setpoint(Setpoint.mode_request(request))

    def wait_setpoint_taken(self, seq, timeout_s):
        """True once telemetry shows the daemon took setpoint ``seq`` from its queue; False on
        timeout (no daemon runs, or it publishes no telemetry)."""
        deadline = monotonic_now_ns() + int(timeout_s * 1e9)
        while True:
            t = self.latest_telemetry()
            if t is not None and t.last_setpoint_seq >= seq:
                return True
            now = monotonic_now_ns()
            if now >= deadline:
                return False
            self.wait_telemetry((deadline - now) / 1e9)

    def wait_verdict(self, seq, timeout_s):
        """Waits up to ``timeout_s`` for the daemon's verdict on ``seq`` in telemetry.

        "unrecorded" needs the request taken without a verdict in two successive telemetry
        messages (the second rules out a verdict still on its way) or in the last one seen.
        """
        deadline = monotonic_now_ns() + int(timeout_s * 1e9)
        taken_without_verdict = None
        while True:
            t = self.latest_telemetry()
            if t is not None:
                entry = t.verdict_for(seq)
                if entry is not None:
                    return VerdictWait("verdict", entry, t)
                if t.last_setpoint_seq >= seq:
                    first = taken_without_verdict
                    if first is None:
                        taken_without_verdict = t
                    elif first.seq != t.seq or first.uptime_ns != t.uptime_ns:
                        return VerdictWait("unrecorded", None, t)
            now = monotonic_now_ns()
            if now >= deadline:
                if taken_without_verdict is not None:
                    return VerdictWait("unrecorded", None, self._latest)
                return VerdictWait("not taken", None, None)
            self.wait_telemetry((deadline - now) / 1e9)
