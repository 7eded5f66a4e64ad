"""Service names, built from the robot name exactly as ``client-lib/src/names.rs`` builds them."""

import itertools
import os
import re

from .clock import monotonic_now_ns

#: Longest accepted robot name, in characters.
MAX_ROBOT_NAME_LEN = 64

_ROBOT_NAME = re.compile(r"[A-Za-z0-9_-]{1,%d}" % MAX_ROBOT_NAME_LEN)


class InvalidRobotNameError(ValueError):
    """A robot name that cannot be part of a service name."""

    def __init__(self, name):
        self.name = name
        super().__init__(
            "invalid robot name %r: expected 1-%d characters of A-Z, a-z, 0-9, '_' or '-'"
            % (name, MAX_ROBOT_NAME_LEN)
        )


class ServiceNames:
    """The iceoryx2 service names of one robot: ``balanced/<robot>/<channel>``.

    Every publish-subscribe service has an event service (``...-event``) that the publisher
    notifies after each send, so a receiver can sleep instead of polling. Each operator has a
    request-response channel of its own, ``operator_channel(id)``, and knocks on
    ``operator_event`` for the daemon to find it. The character set is restricted because the
    name becomes part of file names under /dev/shm.
    """

    def __init__(self, robot_name):
        if not isinstance(robot_name, str) or not _ROBOT_NAME.fullmatch(robot_name):
            raise InvalidRobotNameError(robot_name)
        self.robot = robot_name
        n = "balanced/%s/%%s" % robot_name
        self.state = n % "state"
        self.state_event = n % "state-event"
        self.command = n % "command"
        self.command_event = n % "command-event"
        self.telemetry = n % "telemetry"
        self.telemetry_event = n % "telemetry-event"
        self.trace = n % "trace"
        self.trace_event = n % "trace-event"
        self.operator_event = n % "operator-event"

    def operator_channel(self, channel_id):
        """``balanced/<robot>/operator/<id>``: one operator's channel (``channel_id`` is the
        operator's own, ``new_operator_id()``; an empty one gives the prefix every channel of
        this robot starts with, which is how the daemon finds them)."""
        return "balanced/%s/operator/%s" % (self.robot, channel_id)


_operator_ids = itertools.count()


def new_operator_id():
    """A channel id no other operator has: ``<pid>-<counter>-<CLOCK_MONOTONIC ns, hex>``, as
    the Rust side builds it (a per-process counter for several monitors in one process, the
    clock for a pid reused after a crash whose channel is not cleaned up yet)."""
    return "%d-%d-%x" % (os.getpid(), next(_operator_ids), monotonic_now_ns())
