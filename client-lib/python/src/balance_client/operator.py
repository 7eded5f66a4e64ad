"""An operator's own channel to the daemon, the client end (``client-lib/src/operator.rs``).

A shared service has a fixed number of ports, and iceoryx2 cannot take a port back from a live
process: eight idle monitors once held every slot of the old shared setpoint service, and no
operator could disarm a balancing robot. So every operator opens a request-response service of
its own, ``balanced/<robot>/operator/<id>`` (one client: it; one server: the daemon), and the
daemon finds new channels by listing the robot's services. Listing is a directory scan the
daemon makes every 200 ms, so an operator also knocks: it opens ``balanced/<robot>/operator-event``,
notifies once and lets go of notifier and service at once, so that knocking holds no slot
either. A knock that could not be made (every notifier slot taken at that instant) costs
latency, never the request.

A request is sent only once the daemon serves the channel: iceoryx2 delivers a request to the
servers connected when it is sent, so one sent earlier would never be answered, and none is
left behind for a daemon started later (an old "arm" never acts). Every request gets a
response: a status, or the control loop's verdict with the telemetry of right after it (an
accepted bring-up request a second one, the pulse's result). A channel's backlog is bounded by
``qos.OPERATOR.max_active_requests_per_client``; one more fails here (``BusyError``), so the
sender always knows.
"""

import time

import iceoryx2 as iox2

from .clock import monotonic_now_ns
from .ipc import ConnectError, qos
from .messages import OperatorAnswer, OperatorRequest, OperatorResponse, Request, RequestVerdict
from .names import new_operator_id

#: How long an operator waits for the daemon to open its channel before a request counts as
#: not served: the daemon's 200 ms scan interval and a knock's round, with room for a loaded
#: machine (``operator::SERVE_PATIENCE``).
SERVE_PATIENCE_NS = 1_000_000_000
#: How often a waiting operator knocks again: a knock reaches only a listener that exists (a
#: daemon starting up has none yet) and needs a notifier slot free at that instant.
KNOCK_INTERVAL_NS = 50_000_000
#: The poll slice while waiting for the daemon to serve or answer: the daemon answers from its
#: statistics thread, which runs every few milliseconds, so finer polling buys nothing.
POLL_S = 0.001


class OperatorSendError(Exception):
    """A setpoint or request was not sent to the daemon (``MessagePublishError``)."""


class NotServedError(OperatorSendError):
    """No daemon opened this operator's channel within the patience: none runs for the robot,
    prefix and root, or it is stopped. Nothing was sent."""

    def __init__(self, waited_ms):
        self.waited_ms = waited_ms
        super().__init__("no daemon served this operator's channel within %d ms" % waited_ms)


class BusyError(OperatorSendError):
    """This operator already has as many requests unanswered as its channel allows
    (``qos.OPERATOR``): this one was not sent. Wait for an answer, then send again."""

    def __init__(self):
        super().__init__(
            "not sent: this operator already has its most unanswered requests outstanding"
        )


class OperatorClient:
    """An operator's end of its channel (the client). Like every port, use it on the thread
    that created it."""

    def __init__(self, connector, node, names):
        """Creates this operator's channel under ``node``; works whether or not the daemon runs."""
        self._connector = connector
        self._node = node
        self.service = names.operator_channel(new_operator_id())
        self._factory = connector.request_response(
            node, self.service, OperatorRequest, OperatorResponse, qos.OPERATOR
        )
        self._client = connector.client(self._factory, self.service)
        self._knock_service = names.operator_event

    def close(self):
        """Releases the client port; the channel goes with it (the daemon closes its end)."""
        if self._client is not None:
            self._client.delete()
        self._client = None
        self._factory = None
        self._node = None

    def knock(self):
        """Tells the daemon a channel wants serving: notify once on the robot's operator event,
        holding the notifier and the service only for that. Best effort: the daemon also scans
        on its own."""
        try:
            event = self._connector.event(self._node, self._knock_service, qos.OPERATOR_EVENT)
            notifier = event.notifier_builder().create()
        except (ConnectError, iox2.NotifierCreateError):
            return
        try:
            notifier.notify()
        except iox2.NotifierNotifyError:
            pass
        finally:
            notifier.delete()
            del event

    def served(self):
        """Whether the daemon has opened its end of this channel."""
        return self._factory.dynamic_config.number_of_servers > 0

    def send(self, request, patience_ns):
        """Sends ``request`` (an ``OperatorRequest``) once the daemon serves this channel,
        waiting up to ``patience_ns`` for it and knocking meanwhile; returns the iceoryx2
        ``PendingResponse`` its answers arrive on. Raises ``NotServedError`` when no daemon
        served the channel in time, ``BusyError`` when the backlog is full."""
        started = monotonic_now_ns()
        deadline = started + max(0, int(patience_ns))
        next_knock = started
        while True:
            now = monotonic_now_ns()
            if self.served():
                pending = self._send_once(request)
                if pending.number_of_server_connections > 0:
                    return pending
                # The daemon let the channel go between the check and the send (it closes the
                # least recently active one when it needs the place): ask again.
                pending.delete()
            if now >= deadline:
                raise NotServedError((now - started) // 1_000_000)
            if now >= next_knock:
                self.knock()
                next_knock = now + KNOCK_INTERVAL_NS
            time.sleep(POLL_S)

    def _send_once(self, request):
        try:
            uninit = self._client.loan_uninit()
        except iox2.LoanError as e:
            raise OperatorSendError("cannot loan a request on %s: %s" % (self.service, e)) from None
        try:
            return uninit.write_payload(request).send()
        except iox2.RequestSendError as e:
            if "ExceedsMaxActiveRequests" in str(e):
                raise BusyError() from None
            raise OperatorSendError("cannot send on %s: %s" % (self.service, e)) from None


class Awaited:
    """One request an operator waits on: its own seq, the ``Request`` code it carried, and the
    pending response its answers arrive on."""

    def __init__(self, operator_seq, request, pending):
        self.operator_seq = operator_seq
        self.request = int(request)
        self._pending = pending

    def responses(self):
        """Copies of the responses that arrived since the last call, each released at once so
        the daemon's response slot is free again."""
        out = []
        while True:
            response = self._pending.receive()
            if response is None:
                return out
            out.append(OperatorResponse.from_buffer_copy(response.payload().contents))
            response.delete()

    def close(self):
        """Tells the daemon nobody waits for more answers to this request."""
        if self._pending is not None:
            self._pending.delete()
        self._pending = None


def is_last_answer(response, request):
    """Whether ``response`` is the last one its request (``Request`` code ``request``) gets: a
    bring-up request accepted gets its pulse's result after the verdict."""
    bringup = request in (Request.BringUpLeft, Request.BringUpRight)
    accepted = response.verdict == RequestVerdict.Accepted
    if response.answer == OperatorAnswer.Verdict:
        return not (bringup and accepted)
    return True
