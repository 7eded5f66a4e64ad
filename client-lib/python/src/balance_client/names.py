"""Service names, built from the robot name exactly as ``client-lib/src/names.rs`` builds them."""

import re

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
    notifies after each send, so a receiver can sleep instead of polling. The character set
    is restricted because the name becomes part of file names under /dev/shm.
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
        self.setpoint = n % "setpoint"
        self.telemetry = n % "telemetry"
        self.telemetry_event = n % "telemetry-event"
        self.trace = n % "trace"
        self.trace_event = n % "trace-event"
