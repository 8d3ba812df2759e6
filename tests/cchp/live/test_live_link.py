"""The link and the watchdog on their own: one latched stop, a stall told from an ending, failing robots."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cchp.live import Fault, RobotLink, Watchdog

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

MOVE = np.array([0.05, 0, 0, 0, 0, 0.1])


class FakeRobot:
    name = "fake"

    def __init__(self, fail_send: bool = False, fail_stop: bool = False) -> None:
        self.calls: list[tuple[str, frozenset]] = []
        self.fail_send, self.fail_stop = fail_send, fail_stop

    def send(self, twist, capture_ns, flags):
        if self.fail_send:
            raise ConnectionRefusedError("arm offline")
        self.calls.append(("send", frozenset(flags)))

    def stop(self, flags):
        self.calls.append(("stop", frozenset(flags)))
        if self.fail_stop:
            raise OSError("network unreachable")

    def state_messages(self, t_ns):
        return []


def _fault(kind="hand_lost"):
    return Fault(kind, "test", 1, time.monotonic_ns())


def test_the_first_fault_stops_once_and_nothing_is_sent_after_it():
    robot = FakeRobot()
    link = RobotLink(robot, 0.1)
    assert link.send(MOVE, 1, frozenset()) is not None
    assert link.stop(_fault()) is not None and link.stop(_fault("policy_error")) is None
    assert link.send(MOVE, 2, frozenset()) is None
    link.finish()
    assert robot.calls == [("send", frozenset()), ("stop", frozenset({"stop", "hand_lost"}))]
    assert link.fault.kind == "hand_lost"


def test_a_late_twist_is_a_stall_unless_the_session_is_ending():
    for ending, expect in ((False, "camera_stalled"), (True, None)):
        robot = FakeRobot()
        link = RobotLink(robot, 0.02, ending=lambda e=ending: e)
        link.send(MOVE, 1, frozenset())
        time.sleep(0.05)
        assert link.send(MOVE, 2, frozenset()) is None  # never resumed after the receiver's deadman
        assert (link.fault.kind if link.fault else None) == expect and robot.calls[-1][0] == "stop"
        assert [c for c, _ in robot.calls] == ["send", "stop"] and link.finished == ending


def test_a_failing_robot_is_a_robot_error_and_a_failing_stop_is_said():
    link = RobotLink(FakeRobot(fail_send=True), 0.1)
    assert link.send(MOVE, 1, frozenset()) is None and link.fault.kind == "robot_error"
    assert "ConnectionRefusedError: arm offline" in link.fault.reason
    link = RobotLink(FakeRobot(fail_stop=True), 0.1)
    link.stop(_fault())
    assert link.fault.kind == "hand_lost"
    assert "sending the stop failed too (OSError: network unreachable)" in link.fault.reason
    link = RobotLink(FakeRobot(fail_stop=True), 0.1)
    link.finish()
    assert link.fault.kind == "robot_error" and "final stop failed" in link.fault.reason


def test_the_watchdog_stops_the_robot_when_no_twist_comes():
    robot = FakeRobot()
    link = RobotLink(robot, 0.05)
    with Watchdog(link, 0.05, start_s=0.1) as dog:
        dog.acknowledge()
        time.sleep(0.2)
    assert link.fault.kind == "camera_stalled" and link.fault.reason.startswith("no frame pair within 0.100 s")
    robot = FakeRobot()
    link = RobotLink(robot, 0.05)
    with Watchdog(link, 0.05, start_s=1.0) as dog:
        dog.acknowledge()
        link.send(MOVE, 1, frozenset())
        sent = time.monotonic()
        while link.fault is None and time.monotonic() - sent < 1:
            time.sleep(0.001)
        stopped = time.monotonic() - sent
    assert link.fault.kind == "camera_stalled" and 0.05 <= stopped <= 0.25
    assert robot.calls == [("send", frozenset()), ("stop", frozenset({"stop", "camera_stalled"}))]
