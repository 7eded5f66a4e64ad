"""The balance_client package's Driver and Monitor against a stand-in daemon in this process,
so every branch of the watchdog and of the answer judgement is reached on purpose: a real
daemon sends NaN, a foreign session or silence only when something is broken.

Run by tests/tests/python_driver.rs with BALANCE_TEST_PREFIX set to the test's iceoryx2 prefix
(its files are removed by the test afterwards); `python3 test_driver_semantics.py` alone uses
a prefix of its own.
"""

import ctypes
import itertools
import math
import os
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

    def raw_subscriber(self, node, service, payload, q):
        return (
            node.service_builder(iox2.ServiceName.new(service))
            .publish_subscribe(payload)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .history_size(q.history_size)
            .enable_safe_overflow(q.enable_safe_overflow)
            .max_nodes(q.max_nodes)
            .open_or_create()
            .subscriber_builder()
            .create()
        )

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
        q = qos.STATE
        roomy = (
            node.service_builder(iox2.ServiceName.new(bc.ServiceNames(name).state))
            .publish_subscribe(bc.StateSample)
            .max_publishers(q.max_publishers)
            .max_subscribers(8)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .history_size(q.history_size)
            .enable_safe_overflow(q.enable_safe_overflow)
            .max_nodes(q.max_nodes)
            .create()
        )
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
        class Shorter(ctypes.Structure):
            _fields_ = [("seq", ctypes.c_uint64)]

            @staticmethod
            def type_name():
                return bc.StateSample.TYPE_NAME

        name = robot()
        node = self.raw_node()
        q = qos.STATE
        other = (
            node.service_builder(iox2.ServiceName.new(bc.ServiceNames(name).state))
            .publish_subscribe(Shorter)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .history_size(q.history_size)
            .enable_safe_overflow(q.enable_safe_overflow)
            .max_nodes(q.max_nodes)
            .create()
        )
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


class MonitorTest(unittest.TestCase):
    def test_setpoints_carry_increasing_seqs_and_verdicts_are_found(self):
        name = robot()
        names = bc.ServiceNames(name)
        c = Connector(name, settings())
        node = c.node("stats")
        setpoints_service = c.pubsub(node, names.setpoint, bc.Setpoint, qos.SETPOINT)
        setpoints = c.subscriber(setpoints_service, names.setpoint)
        telemetry_service = c.pubsub(node, names.telemetry, bc.Telemetry, qos.TELEMETRY)
        telemetry = c.publisher(telemetry_service, names.telemetry, "balanced daemon", "telemetry")
        event = c.event(node, names.telemetry_event, qos.EVENT)
        notifier = c.notifier(event, names.telemetry_event)

        monitor = bc.Monitor(name, settings())
        self.assertIsNone(monitor.latest_telemetry())
        sent = bc.Setpoint.reference(bc.TrajectoryWire.step(0.0, 0.5, 1.0), bc.TrajectoryWire.hold(0.0))
        seqs = [monitor.send_setpoint(sent), monitor.send_request(bc.Request.Arm)]
        self.assertLess(seqs[0], seqs[1])
        got = []
        deadline = time.monotonic() + 2
        while len(got) < 2 and time.monotonic() < deadline:
            s = ipc.receive_newest(setpoints, bc.Setpoint)
            got += [s] if s is not None else []
        self.assertEqual([s.seq for s in got][-1], seqs[1])
        self.assertEqual(got[-1].request, bc.Request.Arm)

        t = bc.Telemetry(seq=7, last_setpoint_seq=seqs[1], mode=int(bc.Mode.Balancing))
        t.verdicts[2] = bc.VerdictEntry(seq=seqs[1], request=1, verdict=int(bc.RequestVerdict.Accepted))
        t.controller_name[:3] = b"lqr"
        for _ in range(200):
            telemetry.send_copy(t)
            notifier.notify()
            if monitor.wait_telemetry(0.01) is not None:
                break
        verdict = monitor.wait_verdict(seqs[1], 1.0)
        self.assertEqual(verdict.kind, "verdict")
        self.assertEqual(verdict.entry.decode_verdict(), bc.RequestVerdict.Accepted)
        self.assertEqual(verdict.telemetry.controller(), "lqr")
        self.assertTrue(monitor.wait_setpoint_taken(seqs[1], 1.0))
        self.assertEqual(monitor.wait_verdict(seqs[0], 0.05).kind, "unrecorded")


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
