"""The balance_client package's Driver and Monitor against a stand-in daemon in this process,
so every branch of the watchdog and of the answer judgement is reached on purpose: a real
daemon sends NaN, a foreign session or silence only when something is broken. The Monitor's
stand-in serves the operator channels from a thread of its own; test_monitor_daemon.py runs a
Monitor against the real daemon.

Run by tests/tests/python_driver.rs with BALANCE_TEST_PREFIX set to the test's iceoryx2 prefix
(its files are removed by the test afterwards); `python3 test_driver_semantics.py` alone uses
a prefix of its own.
"""

import ctypes
import itertools
import math
import os
import queue
import threading
import time
import unittest

import iceoryx2 as iox2

import balance_client as bc
from balance_client import ipc, replay
from balance_client.driver import CommandSource
from balance_client.ipc import Connector, qos

PREFIX = os.environ.get("BALANCE_TEST_PREFIX", "pysem%d_" % os.getpid())
_robots = itertools.count()


def robot():
    return "sem-%d-%d" % (os.getpid(), next(_robots))


def settings():
    return bc.IpcSettings(prefix=PREFIX)


def impostor(name, field):
    """A structure of the one `field` that claims the type name `name`: another layout
    under that name."""

    class Shorter(ctypes.Structure):
        _fields_ = [field]

        @staticmethod
        def type_name():
            return name

    return Shorter


class StandInDaemon:
    """The daemon's side of a driver's services: reads state, publishes commands."""

    def __init__(self, robot_name):
        names = bc.ServiceNames(robot_name)
        c = Connector(robot_name, settings())
        self.node = c.node("control")
        state = c.pubsub(self.node, names.state, bc.StateSample, qos.STATE)
        self.state = c.subscriber(state, names.state)
        command = c.pubsub(self.node, names.command, bc.CurrentCommand, qos.COMMAND)
        self.command = c.publisher(command, names.command, "balanced daemon", "commands")
        event = c.event(self.node, names.command_event, qos.EVENT)
        self.notifier = c.notifier(event, names.command_event)
        self.keep = (state, command, event)

    def newest_sample(self, timeout_s=2.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = ipc.receive_newest(self.state, bc.StateSample)
            if got is not None:
                return got
            time.sleep(0.001)
        raise AssertionError("no state sample within %s s" % timeout_s)

    def answer(self, sample, i_left=1.5, i_right=-0.5, session=None, mode=bc.Mode.Balancing):
        c = bc.CurrentCommand(
            seq=sample.seq,
            answers_seq=sample.seq,
            answers_session_id=sample.session_id if session is None else session,
            answers_stamp_ns=sample.stamp_ns,
            issued_ns=bc.monotonic_now_ns(),
            i_left_a=i_left,
            i_right_a=i_right,
            mode=int(mode),
            fault=0,
        )
        # The first commands can be lost while the subscriber connects (history 0), so the
        # sender repeats until the driver has one.
        self.command.send_copy(c)
        self.notifier.notify()
        return c


def connected(driver_robot, timeout_ns=bc.DEFAULT_COMMAND_TIMEOUT_NS):
    daemon = StandInDaemon(driver_robot)
    driver = bc.Driver(driver_robot, settings(), command_timeout_ns=timeout_ns)
    return daemon, driver


def deliver(daemon, driver, sample, **answer):
    """Answers ``sample`` until the driver has received that answer; returns the view."""
    for _ in range(200):
        sent = daemon.answer(sample, **answer)
        got = driver.wait_command(0.01)
        if got is not None and got == sent:
            return driver.latest_command()
    raise AssertionError("the driver never received the command")


class DriverTest(unittest.TestCase):
    def test_session_ids_are_random_and_never_zero(self):
        ids = {bc.new_session_id() for _ in range(1000)}
        self.assertNotIn(0, ids)
        self.assertEqual(len(ids), 1000)

    def test_nothing_received_is_zero_current_disarmed(self):
        _, driver = connected(robot())
        view = driver.latest_command()
        self.assertIs(view.source, CommandSource.NEVER_RECEIVED)
        self.assertEqual(view.currents_a(), (0.0, 0.0))
        self.assertEqual(view.command.mode, bc.Mode.Disarmed)
        self.assertIsNone(view.received)

    def test_a_sample_carries_seq_from_1_the_session_and_a_monotonic_stamp(self):
        daemon, driver = connected(robot())
        before = bc.monotonic_now_ns()
        sent = driver.publish_state(bc.StateReading(pitch_rad=0.05, yaw_rate_rad_s=-0.2))
        got = daemon.newest_sample()
        self.assertEqual(got, sent)
        self.assertEqual(got.seq, 1)
        self.assertEqual(got.session_id, driver.session_id)
        self.assertEqual(got.flags, 0)
        self.assertGreaterEqual(got.stamp_ns, before)
        self.assertLessEqual(got.stamp_ns, bc.monotonic_now_ns())
        self.assertEqual((got.pitch_rad, got.yaw_rate_rad_s), (0.05, -0.2))
        self.assertEqual(driver.publish_state(bc.StateReading()).seq, 2)

    def test_a_fresh_finite_answer_to_this_session_is_applied_as_sent(self):
        daemon, driver = connected(robot())
        sample = driver.publish_state(bc.StateReading())
        view = deliver(daemon, driver, sample, i_left=1.25, i_right=-0.75)
        self.assertIs(view.source, CommandSource.FRESH)
        self.assertTrue(view.is_fresh())
        self.assertEqual(view.currents_a(), (1.25, -0.75))
        self.assertEqual(view.command, view.received)
        self.assertLessEqual(view.age_ns, driver.command_timeout_ns)

    def test_refused_commands_give_zero_current_and_say_why(self):
        daemon, driver = connected(robot())
        sample = driver.publish_state(bc.StateReading())
        for answer, source in [
            (dict(i_left=math.nan), CommandSource.NON_FINITE),
            (dict(i_right=math.inf), CommandSource.NON_FINITE),
            (dict(session=0), CommandSource.OTHER_SESSION),
            (dict(session=driver.session_id ^ 1), CommandSource.OTHER_SESSION),
        ]:
            view = deliver(daemon, driver, sample, **answer)
            self.assertIs(view.source, source, answer)
            self.assertEqual(view.currents_a(), (0.0, 0.0), answer)
            self.assertEqual(view.command.mode, bc.Mode.SafeStop, answer)
            self.assertIsNotNone(view.received, answer)

    def test_a_command_older_than_the_timeout_is_replaced_by_zero(self):
        daemon, driver = connected(robot(), timeout_ns=5_000_000)
        sample = driver.publish_state(bc.StateReading())
        self.assertIs(deliver(daemon, driver, sample).source, CommandSource.FRESH)
        time.sleep(0.010)
        view = driver.latest_command()
        self.assertIs(view.source, CommandSource.TIMED_OUT)
        self.assertEqual(view.currents_a(), (0.0, 0.0))
        self.assertGreater(view.age_ns, 5_000_000)
        self.assertEqual(view.received.i_left_a, 1.5)

    def test_samples_the_daemon_would_reject_are_refused_before_sending(self):
        daemon, driver = connected(robot())
        own = driver.publish_state(bc.StateReading())
        zero_session = own.copy()
        zero_session.seq = 10
        zero_session.session_id = 0
        with self.assertRaisesRegex(bc.StatePublishError, "session_id 0"):
            driver.publish_state_sample(zero_session)
        with self.assertRaisesRegex(bc.StatePublishError, "seq 1 does not increase"):
            driver.publish_state_sample(own)
        # A new session starts over, and then only its answers count.
        other = own.copy()
        other.session_id = own.session_id ^ 0xFFFF
        other.seq = 1
        driver.publish_state_sample(other)
        self.assertIs(deliver(daemon, driver, own).source, CommandSource.OTHER_SESSION)
        self.assertIs(deliver(daemon, driver, other).source, CommandSource.FRESH)

    def test_waiting_for_an_answer_skips_older_answers_and_times_out(self):
        daemon, driver = connected(robot())
        first = driver.publish_state(bc.StateReading())
        second = driver.publish_state(bc.StateReading())
        deliver(daemon, driver, first)
        started = time.monotonic()
        self.assertIsNone(driver.wait_command_answering(second.seq, 0.015))
        self.assertGreaterEqual(time.monotonic() - started, 0.015)
        daemon.answer(second, i_left=0.25)
        got = driver.wait_command_answering(second.seq, 2.0)
        self.assertEqual((got.answers_seq, got.i_left_a), (second.seq, 0.25))

    def test_one_driver_per_robot(self):
        name = robot()
        first = bc.Driver(name, settings())
        with self.assertRaisesRegex(bc.AlreadyPublishedError, "already publishes state samples"):
            bc.Driver(name, settings())
        first.close()

    def test_closing_a_driver_frees_its_publisher_slot(self):
        name = robot()
        with bc.Driver(name, settings()):
            pass
        bc.Driver(name, settings()).close()


class ConnectErrorTest(unittest.TestCase):
    def raw_node(self):
        return (
            iox2.NodeBuilder.new()
            .config(settings().to_config())
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )

    def test_bad_names_and_settings_name_the_value(self):
        with self.assertRaisesRegex(bc.InvalidRobotNameError, r"'a/b'.*1-64 characters"):
            bc.Driver("a/b", settings())
        with self.assertRaisesRegex(bc.IpcSettingsError, "root_path = 'relative/dir': must be an absolute path"):
            bc.Driver(robot(), bc.IpcSettings(prefix=PREFIX, root_path="relative/dir"))

    def raw_service(self, node, service, payload, q, max_subscribers=None):
        """A raw builder of `service` carrying `payload` with every QoS setting of `q`, as a
        process that made the service without the package would (with `max_subscribers`
        instead of q's, if given)."""
        return (
            node.service_builder(iox2.ServiceName.new(service))
            .publish_subscribe(payload)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers if max_subscribers is None else max_subscribers)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .history_size(q.history_size)
            .enable_safe_overflow(q.enable_safe_overflow)
            .max_nodes(q.max_nodes)
        )

    def raw_subscriber(self, node, service, payload, q):
        opened = self.raw_service(node, service, payload, q).open_or_create()
        return opened.subscriber_builder().create()

    def test_state_and_commands_admit_one_reader_each(self):
        # The daemon reads state, the driver reads commands; nobody else gets a subscriber,
        # and a process that took the slot first keeps the driver out, with the reason.
        name = robot()
        names = bc.ServiceNames(name)
        daemon, driver = connected(name)
        node = self.raw_node()
        for service, payload, q in (
            (names.state, bc.StateSample, qos.STATE),
            (names.command, bc.CurrentCommand, qos.COMMAND),
        ):
            with self.assertRaisesRegex(Exception, "ExceedsMaxSupportedSubscribers"):
                self.raw_subscriber(node, service, payload, q)
        driver.close()
        snooper = self.raw_subscriber(node, names.command, bc.CurrentCommand, qos.COMMAND)
        with self.assertRaisesRegex(
            bc.AlreadySubscribedError,
            "another process already reads the commands of robot %s" % name,
        ):
            bc.Driver(name, settings())
        del snooper, daemon

    def test_a_service_made_elsewhere_with_room_for_more_readers_is_a_qos_mismatch(self):
        # iceoryx2 alone would open it (8 >= 1); the package compares exactly.
        name = robot()
        node = self.raw_node()
        state = bc.ServiceNames(name).state
        roomy = self.raw_service(node, state, bc.StateSample, qos.STATE, max_subscribers=8).create()
        with self.assertRaisesRegex(bc.QosMismatchError, "max_subscribers=8"):
            bc.Driver(name, settings())
        del roomy

    def test_a_service_with_other_qos_is_a_qos_mismatch(self):
        name = robot()
        node = self.raw_node()
        other = (
            node.service_builder(iox2.ServiceName.new(bc.ServiceNames(name).state))
            .publish_subscribe(bc.StateSample)
            .max_publishers(1)
            .max_subscribers(2)
            .create()
        )
        with self.assertRaisesRegex(bc.QosMismatchError, "different QoS"):
            bc.Driver(name, settings())
        del other

    def test_another_layout_under_the_same_type_name_is_a_layout_mismatch(self):
        Shorter = impostor(bc.StateSample.TYPE_NAME, ("seq", ctypes.c_uint64))
        name = robot()
        node = self.raw_node()
        other = self.raw_service(node, bc.ServiceNames(name).state, Shorter, qos.STATE).create()
        with self.assertRaisesRegex(bc.LayoutMismatchError, "balanced.StateSample.v1"):
            bc.Driver(name, settings())
        del other

    def test_the_config_is_built_in_code_as_the_rust_side_builds_it(self):
        self.assertEqual(
            bc.IpcSettings().to_config().global_cfg.root_path.to_string(),
            iox2.config.default().global_cfg.root_path.to_string(),
        )
        self.assertEqual(bc.IpcSettings().to_config().global_cfg.prefix.to_string(), "iox2_")
        cfg = bc.IpcSettings(prefix="bal_test_", root_path="/tmp/balanced-test-root/").to_config()
        g = cfg.global_cfg
        self.assertEqual(g.prefix.to_string(), "bal_test_")
        self.assertEqual(g.root_path.to_string(), "/tmp/balanced-test-root/")
        self.assertTrue(g.node.cleanup_dead_nodes_on_creation)
        self.assertTrue(g.node.cleanup_dead_nodes_on_destruction)
        self.assertTrue(g.service.cleanup_dead_nodes_on_open)


class StandInOperators(threading.Thread):
    """The daemon's end of the robot's operator channels, on a thread of its own (``status``
    blocks the monitor's thread until its answer comes; iceoryx2 ports stay on the thread that
    made them, so this thread makes its own). It finds channels by listing the robot's services
    as the daemon does and answers each request with what ``answer(request)`` returns, in
    order; every request it took is put on ``requests``."""

    def __init__(self, robot_name, answer):
        super().__init__(daemon=True)
        self.robot = robot_name
        self.answer = answer
        self.requests = queue.Queue()
        self._stopping = threading.Event()
        self._ready = threading.Event()
        self.start()
        if not self._ready.wait(5):
            raise AssertionError("the stand-in operator server did not start")

    def stop(self):
        self._stopping.set()
        self.join(5)

    def run(self):
        names = bc.ServiceNames(self.robot)
        c = Connector(self.robot, settings())
        node = c.node("operators")
        prefix = names.operator_channel("")
        channels = {}
        taken = []  # every request stays active, answered or not, until the thread ends
        self._ready.set()
        while not self._stopping.is_set():
            for details in iox2.Service.list(c.config, iox2.ServiceType.Ipc):
                name = details.name().to_string()
                rr = details.messaging_pattern() == iox2.MessagingPattern.RequestResponse
                if rr and name.startswith(prefix) and name not in channels:
                    try:
                        f = c.request_response(node, name, bc.OperatorRequest, bc.OperatorResponse, qos.OPERATOR)
                    except bc.ConnectError:
                        continue  # still being created: the next pass opens it
                    channels[name] = (f, f.server_builder().create())
            for _, server in channels.values():
                active = server.receive()
                while active is not None:
                    request = bc.OperatorRequest.from_buffer_copy(active.payload().contents)
                    for response in self.answer(request):
                        active.send_copy(response)
                    taken.append(active)
                    self.requests.put(request)
                    active = server.receive()
            time.sleep(0.002)
        for active in taken:
            active.delete()
        for _, server in channels.values():
            server.delete()

    def taken(self, timeout_s=2.0):
        return self.requests.get(timeout=timeout_s)


def telemetry(**fields):
    t = bc.Telemetry(**fields)
    t.controller_name[:3] = b"lqr"
    return t


def verdict(request, code, daemon_seq, answer=bc.OperatorAnswer.Verdict, mode=bc.Mode.Balancing):
    """The stand-in's answer to a setpoint request: ``code`` under ``daemon_seq``."""
    return bc.OperatorResponse(
        operator_seq=request.setpoint.seq,
        daemon_seq=daemon_seq,
        answer=int(answer),
        verdict=int(code),
        telemetry=telemetry(seq=daemon_seq, last_setpoint_seq=daemon_seq, mode=int(mode)),
    )


class MonitorTest(unittest.TestCase):
    def serve(self, name, answer):
        operators = StandInOperators(name, answer)
        self.addCleanup(operators.stop)
        return operators

    def monitor(self, name):
        monitor = bc.Monitor(name, settings())
        self.addCleanup(monitor.close)
        return monitor

    def test_without_a_daemon_a_request_is_not_served_and_the_knocks_hold_no_notifier(self):
        name = robot()
        names = bc.ServiceNames(name)
        c = Connector(name, settings())
        node = c.node("stats")
        knock_service = c.event(node, names.operator_event, qos.OPERATOR_EVENT)
        knocks = c.listener(knock_service, names.operator_event)
        monitor = self.monitor(name)
        self.assertRegex(
            monitor._operator.service, r"^balanced/%s/operator/%d-\d+-[0-9a-f]+$" % (name, os.getpid())
        )
        started = time.monotonic()
        not_served = r"no daemon served this operator's channel within \d+ ms"
        with self.assertRaisesRegex(bc.NotServedError, not_served) as e:
            monitor.send_request(bc.Request.Arm)
        waited = time.monotonic() - started
        self.assertGreaterEqual(e.exception.waited_ms, 1000)
        self.assertGreaterEqual(waited, 1.0)
        self.assertLess(waited, 3.0)
        # It knocked while it waited, and let go of each notifier at once.
        self.assertGreater(len(knocks.try_wait()), 0)
        self.assertEqual(knock_service.dynamic_config.number_of_notifiers, 0)
        started = time.monotonic()
        self.assertIsNone(monitor.status(0.1))
        self.assertLess(time.monotonic() - started, 1.0)
        self.assertIsNone(monitor.latest_telemetry())

    def test_setpoints_carry_increasing_seqs_and_verdicts_come_under_the_daemons_number(self):
        def answer(request):
            code = bc.RequestVerdict.Accepted if request.setpoint.request else bc.RequestVerdict.OutsideEnvelopeX
            return [verdict(request, code, 40 + request.setpoint.request)]

        name = robot()
        operators = self.serve(name, answer)
        monitor = self.monitor(name)
        sent = bc.Setpoint.reference(bc.TrajectoryWire.step(0.0, 0.5, 1.0), bc.TrajectoryWire.hold(0.0))
        seqs = [monitor.send_setpoint(sent), monitor.send_request(bc.Request.Arm)]
        self.assertLess(seqs[0], seqs[1])
        got = [operators.taken(), operators.taken()]
        self.assertEqual([r.decode_ask() for r in got], [bc.OperatorAsk.Setpoint] * 2)
        self.assertEqual([r.setpoint.seq for r in got], seqs)
        self.assertEqual(got[0].setpoint.x_trajectory, sent.x_trajectory)
        self.assertEqual(got[1].setpoint.request, bc.Request.Arm)

        # Asked in the other order: each answer is found by the operator's seq.
        arm = monitor.wait_verdict(seqs[1], 1.0)
        self.assertEqual(arm.kind, "verdict")
        self.assertEqual((arm.entry.seq, arm.entry.request), (41, int(bc.Request.Arm)))
        self.assertEqual(arm.entry.decode_verdict(), bc.RequestVerdict.Accepted)
        self.assertEqual(arm.telemetry.controller(), "lqr")
        self.assertEqual(arm.telemetry.decode_mode(), bc.Mode.Balancing)
        refused = monitor.wait_verdict(seqs[0], 1.0)
        self.assertEqual((refused.entry.seq, refused.entry.request), (40, int(bc.Request.None_)))
        self.assertEqual(refused.entry.decode_verdict(), bc.RequestVerdict.OutsideEnvelopeX)
        # Each answer is handed out once; none comes for a seq never sent.
        self.assertEqual(monitor.wait_verdict(seqs[1], 0.05), ("not taken", None, None))
        self.assertEqual(monitor.wait_verdict(seqs[1] + 1, 0.05).kind, "not taken")
        # No feed publisher: the newest telemetry is the one the newest answer carried.
        self.assertEqual(monitor.latest_telemetry().seq, 41)

    def test_status_is_asked_on_the_channel(self):
        def answer(request):
            return [
                bc.OperatorResponse(
                    answer=int(bc.OperatorAnswer.Status),
                    telemetry=telemetry(
                        seq=7,
                        counters=bc.Counters(requests_received=3, requests_answered=2),
                        mode=int(bc.Mode.Armed),
                    ),
                )
            ]

        name = robot()
        operators = self.serve(name, answer)
        monitor = self.monitor(name)
        t = monitor.status(1.0)
        self.assertEqual(operators.taken().decode_ask(), bc.OperatorAsk.Status)
        self.assertEqual((t.seq, t.counters.requests_received, t.counters.requests_answered), (7, 3, 2))
        self.assertEqual(t.decode_mode(), bc.Mode.Armed)
        self.assertEqual(monitor.latest_telemetry().seq, 7)

    def test_an_accepted_bringup_is_answered_twice_a_refused_one_once(self):
        def answer(request):
            if request.setpoint.request == bc.Request.BringUpLeft:
                return [
                    verdict(request, bc.RequestVerdict.Accepted, 5, mode=bc.Mode.BringUp),
                    verdict(
                        request,
                        bc.RequestVerdict.BringUpAsDocumented,
                        5,
                        bc.OperatorAnswer.BringUpResult,
                        bc.Mode.Disarmed,
                    ),
                ]
            return [verdict(request, bc.RequestVerdict.BringUpNeedsDisarmed, 6)]

        name = robot()
        self.serve(name, answer)
        monitor = self.monitor(name)
        seq = monitor.send_request(bc.Request.BringUpLeft)
        first = monitor.wait_verdict(seq, 1.0)
        self.assertEqual(first.entry.decode_verdict(), bc.RequestVerdict.Accepted)
        self.assertEqual(first.telemetry.decode_mode(), bc.Mode.BringUp)
        result = monitor.wait_verdict(seq, 1.0)
        self.assertEqual(result.entry.seq, 5)
        self.assertTrue(result.entry.decode_verdict().is_bringup_result())
        self.assertEqual(result.telemetry.decode_mode(), bc.Mode.Disarmed)
        seq = monitor.send_request(bc.Request.BringUpRight)
        refused = monitor.wait_verdict(seq, 1.0)
        self.assertFalse(refused.entry.decode_verdict().is_bringup_result())
        self.assertEqual(monitor.wait_verdict(seq, 0.05).kind, "not taken")
        # Every request got its last answer: none is left waiting.
        self.assertEqual(monitor._awaited, [])

    def test_a_fifth_unanswered_request_is_refused_at_the_sender(self):
        name = robot()
        operators = self.serve(name, lambda request: [])
        monitor = self.monitor(name)
        for _ in range(bc.qos.OPERATOR.max_active_requests_per_client):
            monitor.send_request(bc.Request.Disarm)
        with self.assertRaisesRegex(bc.BusyError, "most unanswered requests outstanding"):
            monitor.send_request(bc.Request.Disarm)
        for _ in range(4):
            operators.taken()
        self.assertRaises(queue.Empty, operators.requests.get, timeout=0.1)

    def test_with_every_feed_slot_taken_telemetry_comes_from_status_requests(self):
        def answer(request):
            return [bc.OperatorResponse(answer=int(bc.OperatorAnswer.Status), telemetry=telemetry(seq=9))]

        name = robot()
        names = bc.ServiceNames(name)
        c = Connector(name, settings())
        node = c.node("idle")
        feed = c.pubsub(node, names.telemetry, bc.Telemetry, qos.TELEMETRY)
        idle = [c.subscriber(feed, names.telemetry) for _ in range(qos.TELEMETRY.max_subscribers)]
        self.serve(name, answer)
        monitor = self.monitor(name)
        self.assertIn("its 8 subscriber slots are all taken", monitor.feed_refusal)
        self.assertIn("pid %d (balanced-idle-%s, this process)" % (os.getpid(), name), monitor.feed_refusal)
        self.assertEqual(monitor.wait_telemetry(1.0).seq, 9)
        self.assertEqual(monitor.latest_telemetry().seq, 9)
        for subscriber in idle:
            subscriber.delete()
        # With a slot free, a new monitor reads the feed.
        self.assertIsNone(self.monitor(name).feed_refusal)

    def test_a_channel_with_another_layout_is_a_layout_mismatch(self):
        Shorter = impostor(bc.OperatorRequest.TYPE_NAME, ("ask", ctypes.c_uint32))
        name = robot()
        c = Connector(name, settings())
        node = c.node("other")
        service = bc.ServiceNames(name).operator_channel(bc.new_operator_id())
        q = qos.OPERATOR
        other = c.request_response(node, service, bc.OperatorRequest, bc.OperatorResponse, q)
        with self.assertRaisesRegex(bc.LayoutMismatchError, "balanced.OperatorRequest.v1"):
            c.request_response(node, service, Shorter, bc.OperatorResponse, q)
        with self.assertRaisesRegex(bc.QosMismatchError, "different QoS"):
            c.request_response(node, service, bc.OperatorRequest, bc.OperatorResponse, q._replace(max_servers=2))
        del other


class ReplayStampTest(unittest.TestCase):
    def test_the_stamp_of_every_row_time_is_the_integer_the_simulator_started_from(self):
        for period in (1_000_000, 250_000, 333_333):
            for k in itertools.chain(range(0, 30_000, 7), [10**6 - 1]):
                ns = k * period
                self.assertEqual(replay.stamp_ns_of(float(ns) * 1e-9, "row"), ns)

    def test_a_time_that_is_no_whole_nanosecond_is_refused(self):
        with self.assertRaisesRegex(replay.ReplayError, "not a whole number of nanoseconds"):
            replay.stamp_ns_of(0.0010000004, "f.csv:3")
        with self.assertRaisesRegex(replay.ReplayError, "f.csv:4: t = nan"):
            replay.stamp_ns_of(math.nan, "f.csv:4")


if __name__ == "__main__":
    unittest.main(verbosity=2)
