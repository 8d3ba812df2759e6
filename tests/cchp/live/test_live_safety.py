"""Every fault of the live loop leaves the robot side at zero twist within 0.25 s: the hand lost, a camera
that stalls, the policy raising, the UDP receiver hearing nothing more, and `cchp live` killed (SIGKILL)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from cchp.checkpoint import load_model
from cchp.live import LiveConfig, LiveFault, SimRobot, UdpRobot, run_live
from cchp.policy.online import OnlinePolicy
from cchp.robot.udp import TwistReceiver
from collect import open_recording
from collect.cameras import VideoFileSource
from collect.detectors import SyntheticDetector

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

QUARTER_S = 250_000_000  # ns
CALM = dict(stall_timeout_s=0.2)  # where the test is not about stalls: a loaded machine may hold a frame 0.1 s


def _live_faults(path) -> list[dict]:
    return [m.data for m in open_recording(path).messages(topics=["/health"]) if m.data["source"] == "live"]


def test_a_lost_hand_brakes_to_zero_within_a_quarter_second_and_ends_the_run(scene, make_rig, mc_checkpoint, arm,
                                                                            tmp_path):
    rig = make_rig(SyntheticDetector(scene.calib, scene.hand[:scene.lost_at], noise_px=0.5))  # then no hand
    with TwistReceiver(arm) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
        s = run_live(tmp_path / "lost.mcap", rig, OnlinePolicy(load_model(mc_checkpoint)), robot,
                     LiveConfig(**CALM), keep_steps=True)
        time.sleep(0.05)
    assert s.fault is not None and s.fault.kind == "hand_lost" and s.fault.exit_code == 3
    gone = next(st for st in s.loop.steps if st.status != "ok" and st.t_ns > s.loop.steps[0].t_ns)
    assert arm.moved() and any(np.abs(st.twist).max() > 0.01 for st in s.loop.steps if st.t_ns < gone.t_ns)
    zero = arm.first_zero_after(gone.arrival_ns)
    assert zero is not None and zero - gone.arrival_ns <= QUARTER_S and arm.last() == (0.0,) * 6
    assert s.loop.steps[-1].flags == {"stop", "hand_lost"} and rx.stats.last.flags == {"stop", "hand_lost"}
    braking = [st for st in s.loop.steps if gone.t_ns <= st.t_ns < s.loop.steps[-1].t_ns]
    assert braking and all(st.flags == {"braking"} for st in braking)  # braked, then stopped
    speeds = [np.linalg.norm(st.twist[:3]) for st in braking]
    assert all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:]))
    assert s.pairs < 50  # ended at the fault, not at the end of the file (60 frames)
    (h,) = _live_faults(tmp_path / "lost.mcap")
    assert h["kind"] == "tracking_lost" and "hand_lost" in h["detail"]
    assert str(LiveFault(s.fault)).count("\n") == 0 and "hand lost" in str(LiveFault(s.fault))


class _StallingSource(VideoFileSource):
    """cam1 delivers STALL_AT frames, then nothing for 0.6 s, then says the camera stopped (a driver's timeout)."""

    STALL_AT = 40

    def _read(self):
        if self.name == "cam1" and self._index >= self.STALL_AT:
            time.sleep(0.6)
            self.end_reason = "camera stopped delivering (test)"
            return None
        return super()._read()


def test_a_stalled_camera_stops_the_simulated_arm_within_a_quarter_second(make_rig, mc_checkpoint, tmp_path):
    with SimRobot() as robot:
        s = run_live(tmp_path / "stall.mcap", make_rig(source=_StallingSource), OnlinePolicy(load_model(mc_checkpoint)),
                     robot, LiveConfig(stall_timeout_s=0.1), keep_steps=True)
        log = list(robot.log)
    assert s.fault is not None and s.fault.kind == "camera_stalled" and s.fault.exit_code == 4
    assert s.fault.reason.startswith("no frame pair for 0.100 s") and s.pairs <= _StallingSource.STALL_AT
    last = s.loop.steps[-1]
    assert last.sent_ns is not None and np.abs(last.twist).max() > 0.01  # moving when the camera stalled
    zero = next(t for t, tw in log if t > last.sent_ns and not tw.any())
    assert zero - last.sent_ns <= QUARTER_S
    assert all(not tw.any() for t, tw in log if t >= zero)  # and nothing moved it again
    (h,) = _live_faults(tmp_path / "stall.mcap")
    assert h["kind"] == "stall"


class _Raising:
    """A context-free model whose stepper raises ``error`` at frame ``at`` (motion cloning before)."""

    uses_context = False

    def __init__(self, model, at: int, error: Exception) -> None:
        self.model, self.at, self.error = model, at, error
        self.name, self.rate_hz = "raising", model.rate_hz

    def stepper(self, context=None):
        inner, outer = self.model.stepper(None), self

        class Stepper:
            n = 0

            def reset(self):
                inner.reset()

            def step(self, frame):
                Stepper.n += 1
                if Stepper.n > outer.at:
                    raise outer.error
                return inner.step(frame)

        return Stepper()


@pytest.mark.parametrize("error", [RuntimeError("weights on fire"), ValueError("shape mismatch")])
def test_a_policy_that_raises_stops_the_robot_at_once(make_rig, mc_checkpoint, arm, tmp_path, error):
    policy = OnlinePolicy(_Raising(load_model(mc_checkpoint), 30, error))
    with TwistReceiver(arm) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
        s = run_live(tmp_path / "raise.mcap", make_rig(), policy, robot, LiveConfig(**CALM), keep_steps=True)
        time.sleep(0.05)
    assert s.fault is not None and s.fault.kind == "policy_error" and s.fault.exit_code == 5
    bad = s.loop.steps[-1]
    assert bad.flags == {"stop", "policy_error"} and not bad.twist.any()
    assert np.abs(s.loop.steps[-2].twist).max() > 0.01 and arm.moved()
    zero = arm.first_zero_after(bad.arrival_ns)
    assert zero is not None and zero - bad.arrival_ns <= QUARTER_S and rx.stats.last.flags == {"stop", "policy_error"}
    if isinstance(error, RuntimeError):
        assert "RuntimeError: weights on fire" in s.fault.reason


class _Proxy:
    """Forwards datagrams to ``port`` until ``cut_after`` of them went through (the network then fails)."""

    def __init__(self, port: int, cut_after: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port, self.target, self.cut_after = self.sock.getsockname()[1], ("127.0.0.1", port), cut_after
        self.forwarded, self.cut_ns, self.done = 0, None, threading.Event()
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.done.is_set():
            try:
                data = self.sock.recv(128)
            except TimeoutError:
                continue
            if self.forwarded < self.cut_after:
                self.out.sendto(data, self.target)
                self.forwarded += 1
                if self.forwarded == self.cut_after:
                    self.cut_ns = time.monotonic_ns()

    def close(self) -> None:
        self.done.set()
        self.thread.join(2)
        self.sock.close()
        self.out.close()


def test_a_receiver_that_hears_nothing_more_stops_the_arm_by_its_deadman(make_rig, mc_checkpoint, arm, tmp_path):
    with TwistReceiver(arm) as rx:
        proxy = _Proxy(rx.port, cut_after=35)
        try:
            with UdpRobot("127.0.0.1", proxy.port, max_age_s=0.1) as robot:
                s = run_live(tmp_path / "cut.mcap", make_rig(), OnlinePolicy(load_model(mc_checkpoint)), robot,
                             LiveConfig(**CALM, ))
        finally:
            proxy.close()
        assert proxy.cut_ns is not None and s.fault is None  # the sender cannot tell: the receiver must
        with arm.lock:
            before = [tw for t, tw in arm.log if t <= proxy.cut_ns]
        assert any(before[-1])  # moving when the network failed
        zero = arm.first_zero_after(proxy.cut_ns)
        assert zero is not None and zero - proxy.cut_ns <= QUARTER_S and rx.stats.deadman_stops == 1


def test_a_killed_cchp_live_leaves_the_arm_stopped_by_the_receivers_deadman(scene, mc_checkpoint, arm, tmp_path):
    with TwistReceiver(arm) as rx:
        cmd = [sys.executable, "-m", "cchp.cli", "live", "--checkpoint", str(mc_checkpoint),
               "--cam0", str(scene.videos[0]), "--cam1", str(scene.videos[1]), "--calibration", str(scene.calibration),
               "--detector", "openpose:" + ",".join(map(str, scene.openpose)), "--realtime",
               "--robot", f"udp://127.0.0.1:{rx.port}", "--stall-timeout", "0.1", "-o", str(tmp_path / "k.mcap")]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while not arm.moved() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            assert arm.moved(), proc.stderr.read() if proc.poll() is not None else "no twist within 60 s"
            time.sleep(0.1)
            killed = time.monotonic_ns()
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.4)
        zero = arm.first_zero_after(killed)
        assert any(arm.log[-2][1]) or rx.stats.deadman_stops == 1
        assert zero is not None and zero - killed <= QUARTER_S
        assert rx.stats.deadman_stops == 1 and all(ev != "stop" for ev, _ in rx.stats.events)
    assert (tmp_path / "k.mcap").exists()  # what was written is kept (cchp collect recover restores it)
