"""The operator side: read telemetry, send setpoints and requests (``client-lib/src/monitor.rs``).

Requests, their verdicts and ``status`` go over the monitor's own operator channel
(``operator.py``), so no number of idle monitors, viewers or hostile processes holding shared
slots keeps an operator from the daemon. The telemetry feed (the daemon's 10 Hz
publish-subscribe service) is a convenience for watching: when all its subscriber slots are
taken the monitor says who has it open (``Monitor.feed_refusal``) and asks the daemon for its
status over the channel instead.
"""

import time
from collections import deque, namedtuple

import iceoryx2 as iox2

from . import ipc
from .clock import monotonic_now_ns
from .ipc import ConnectError, Connector, IpcSettings, qos
from .messages import OperatorAnswer, OperatorRequest, Request, Setpoint, Telemetry
from .names import ServiceNames
from .operator import (
    POLL_S,
    SERVE_PATIENCE_NS,
    Awaited,
    OperatorClient,
    OperatorSendError,
    is_last_answer,
)

#: What became of one setpoint or request (``Monitor.wait_verdict``). ``kind`` is "verdict"
#: (``entry`` is the daemon's ``VerdictEntry``, under the daemon's own number for the request,
#: what its log and ``Telemetry.verdicts`` show; ``telemetry`` is the daemon's telemetry of
#: right after the verdict, so its mode is the request's effect) or "not taken" (no answer
#: within the timeout: the daemon has not acted on it yet, a bring-up pulse still runs, or the
#: daemon stopped; ``entry`` and ``telemetry`` are None).
VerdictWait = namedtuple("VerdictWait", "kind entry telemetry")

#: How long ``status`` waits for its answer when the caller does not say, s.
STATUS_PATIENCE_S = 0.2


def _ns(seconds):
    return max(0, int(seconds * 1e9))


class _FeedRefused(Exception):
    """The telemetry feed cannot be read; the message says why (who has the slots)."""


class _TelemetryFeed:
    """The daemon's telemetry service, read as a subscriber."""

    def __init__(self, c, node, names):
        try:
            self._service = c.pubsub(node, names.telemetry, Telemetry, qos.TELEMETRY)
        except ConnectError as e:
            raise _FeedRefused(str(e)) from None
        try:
            self.subscriber = self._service.subscriber_builder().create()
        except iox2.SubscriberCreateError as e:
            raise _FeedRefused(
                "%s: %s; %s" % (names.telemetry, e, ipc.subscriber_holders(self._service))
            ) from None
        try:
            self._event = c.event(node, names.telemetry_event, qos.EVENT)
            self.listener = c.listener(self._event, names.telemetry_event)
        except ConnectError as e:
            self.subscriber.delete()
            raise _FeedRefused(str(e)) from None

    def close(self):
        self.subscriber.delete()
        self.listener.delete()


class Monitor:
    """An operator's connection to a daemon: telemetry in, setpoints and requests out, each
    request answered on the monitor's own channel.

    A request is sent only once the daemon serves the channel (``send_setpoint`` waits up to
    1 s for that, else raises ``NotServedError``), so no request is left behind for a daemon
    started later: an old "arm" never acts. iceoryx2 ports are bound to the thread that created
    them: use the monitor on that thread.
    """

    def __init__(self, robot_name, ipc_settings=None):
        """Creates this monitor's operator channel and subscribes to the telemetry feed where a
        slot is free; works whether or not the daemon runs."""
        self.names = ServiceNames(robot_name)
        c = Connector(robot_name, ipc_settings or IpcSettings())
        self._node = c.node("monitor")
        #: Why this monitor reads no telemetry feed (every subscriber slot was taken, naming
        #: the processes that have the service open), or None when it is subscribed. Without
        #: the feed, telemetry comes from status requests on the monitor's own channel.
        self.feed_refusal = None
        try:
            self._feed = _TelemetryFeed(c, self._node, self.names)
        except _FeedRefused as e:
            self._feed = None
            self.feed_refusal = str(e)
        self._operator = OperatorClient(c, self._node, self.names)
        self._awaited = []
        # Answers received and not yet handed out, oldest first: (operator seq, entry, telemetry).
        self._answers = deque()
        self._latest = None
        self._last_seq = 0

    def close(self):
        """Releases the ports and the node (ports first); the monitor is unusable afterwards."""
        for awaited in self._awaited:
            awaited.close()
        self._awaited = []
        if self._feed is not None:
            self._feed.close()
        self._feed = None
        self._operator.close()
        self._node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def status(self, timeout_s=STATUS_PATIENCE_S):
        """The daemon's telemetry as of now, asked on this monitor's own channel (never through
        a shared slot); None when no daemon served the channel, or answered, within
        ``timeout_s`` each."""
        timeout_ns = _ns(timeout_s)
        try:
            pending = self._operator.send(OperatorRequest.status(), timeout_ns)
        except OperatorSendError:
            return None
        awaited = Awaited(0, Request.None_, pending)
        try:
            deadline = monotonic_now_ns() + timeout_ns
            while True:
                for response in awaited.responses():
                    if response.answer == OperatorAnswer.Status:
                        self._latest = response.telemetry.copy()
                        return self._latest
                if monotonic_now_ns() >= deadline:
                    return None
                time.sleep(POLL_S)
        finally:
            awaited.close()

    def latest_telemetry(self):
        """The newest telemetry seen so far (kept across calls), or None if none arrived: from
        the feed, or, without one, a status request."""
        if self._feed is None:
            self.status(STATUS_PATIENCE_S)
        else:
            t = ipc.receive_newest(self._feed.subscriber, Telemetry)
            if t is not None:
                self._latest = t
        return self._latest

    def wait_telemetry(self, timeout_s):
        """Waits up to ``timeout_s`` for telemetry newer than any seen; None on timeout. Without
        a feed it asks for a status."""
        if self._feed is None:
            return self.status(timeout_s)

        def poll():
            t = ipc.receive_newest(self._feed.subscriber, Telemetry)
            if t is not None:
                self._latest = t
            return t

        # Telemetry comes a few times a second: no reason to spin for it.
        return ipc.wait_for(poll, self._feed.listener, _ns(timeout_s), spin_ns=0)

    def send_setpoint(self, setpoint):
        """Sends a setpoint on this monitor's channel once the daemon serves it (waiting up to
        1 s, else ``NotServedError``; ``BusyError`` when four requests are still unanswered).
        ``seq`` is set to CLOCK_MONOTONIC ns (strictly increasing for this monitor), by which
        ``wait_verdict`` finds its answer; returns it."""
        seq = max(monotonic_now_ns(), self._last_seq + 1)
        s = setpoint.copy()
        s.seq = seq
        pending = self._operator.send(OperatorRequest.for_setpoint(s), SERVE_PATIENCE_NS)
        self._awaited.append(Awaited(seq, s.request, pending))
        self._last_seq = seq
        return seq

    def send_request(self, request):
        """Sends a mode request (``messages.Request``; the daemon ignores the trajectories of a
        request); returns the seq used."""
        return self.send_setpoint(Setpoint.mode_request(request))

    def _collect(self):
        """Moves every answer that arrived into ``_answers``, and lets go of the requests whose
        every answer came."""
        still = []
        for awaited in self._awaited:
            finished = False
            for response in awaited.responses():
                self._latest = response.telemetry.copy()
                self._answers.append(
                    (awaited.operator_seq, response.entry(awaited.request), self._latest)
                )
                finished = finished or is_last_answer(response, awaited.request)
            if finished:
                awaited.close()
            else:
                still.append(awaited)
        self._awaited = still

    def wait_verdict(self, seq, timeout_s):
        """Waits up to ``timeout_s`` for the daemon's next answer to setpoint or request ``seq``
        (what ``send_setpoint`` returned); see ``VerdictWait``. A bring-up request accepted is
        answered twice (the verdict, then the pulse's result,
        ``RequestVerdict.is_bringup_result``): call again for the second."""
        deadline = monotonic_now_ns() + _ns(timeout_s)
        while True:
            self._collect()
            for i, (operator_seq, entry, telemetry) in enumerate(self._answers):
                if operator_seq == seq:
                    del self._answers[i]
                    return VerdictWait("verdict", entry, telemetry)
            if monotonic_now_ns() >= deadline:
                return VerdictWait("not taken", None, None)
            time.sleep(POLL_S)
