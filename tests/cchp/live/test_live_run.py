"""`run_live` on rendered 30 Hz video files replayed as cameras: what reaches the robot, what is recorded."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.checkpoint import load_model
from cchp.live import LiveConfig, SimRobot, UdpRobot, run_live
from cchp.policy.online import OnlinePolicy
from cchp.robot.udp import TwistReceiver
from collect import open_recording, schemas

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

LIVE_TOPICS = ("/live/twist", "/live/twist_base", "/live/step")
# a loaded test machine may stall a 30 Hz loop for 0.1 s; the stall tests use the default
CALM = dict(stall_timeout_s=0.2)


def _policy(path):
    return OnlinePolicy(load_model(path))


def _messages(rec, topic):
    return [m.data for m in rec.messages(topics=[topic])]


def test_a_sim_run_records_hand_box_twists_and_the_arm_readable_by_open_recording(make_rig, mc_checkpoint, tmp_path):
    out = tmp_path / "live.mcap"
    cfg = LiveConfig(world_yaw_deg=90.0, **CALM)
    with SimRobot() as robot:
        q0 = robot.q.copy()
        s = run_live(out, make_rig(), _policy(mc_checkpoint), robot, cfg, keep_steps=True)
        moved = np.abs(robot.q - q0).max()
        assert not robot.commanded.any()  # the end of the file left the arm stopped
    assert s.fault is None and s.stop_reason.endswith("end of file") and s.sent == s.pairs > 40
    assert moved > 1e-3 and s.latency_ms["n"] == s.sent and s.latency_ms["p50"] > 0
    rec = open_recording(out)
    topics = rec.topics()
    for topic in ("/hand/keypoints", "/box/track", *LIVE_TOPICS, "/sim/joint_states", "/sim/box/pose"):
        assert topics[topic][1] == s.pairs, topic
    assert "/health" not in topics or not any(m["source"] == "live" for m in _messages(rec, "/health"))
    for topic in (*LIVE_TOPICS, "/sim/joint_states"):
        for m in _messages(rec, topic):
            schemas.validate(topics[topic][0], m)
    world = np.array([[m["linear"][k] for k in "xyz"] for m in _messages(rec, "/live/twist")])
    base = np.array([[m["linear"][k] for k in "xyz"] for m in _messages(rec, "/live/twist_base")])
    assert np.abs(world).max() > 0.02  # the hand moved the box
    np.testing.assert_allclose(base, np.stack([-world[:, 1], world[:, 0], world[:, 2]], axis=1), atol=1e-9)
    steps = _messages(rec, "/live/step")
    assert [m["seq"] for m in steps] == list(range(s.pairs))
    assert all(m["latency_ns"] > 0 and m["policy_status"] == "ok" for m in steps[1:])
    assert rec.metadata["session"]["handler_id"] == "live"
    live = rec.metadata["live"]
    assert live["robot"] == "sim" and live["model"] == "mc" and float(live["world_yaw_deg"]) == 90.0


def test_a_live_recording_replays_through_cchp_run_to_the_twists_it_sent(make_rig, mc_checkpoint, tmp_path, capsys):
    import json

    from cchp.cli import main

    out = tmp_path / "replay.mcap"
    with SimRobot() as robot:
        s = run_live(out, make_rig(), _policy(mc_checkpoint), robot, LiveConfig(**CALM), keep_steps=True)
    assert s.fault is None
    assert main(["run", "--checkpoint", str(mc_checkpoint), str(out), "--json"]) == 0
    again = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert [r["t_ns"] for r in again] == [st.t_ns for st in s.loop.steps]
    np.testing.assert_allclose([r["twist"] for r in again], np.stack([st.twist for st in s.loop.steps]), atol=1e-12)


def test_a_udp_run_sends_one_datagram_per_pair_and_a_stop_at_the_end(make_rig, mc_checkpoint, arm, tmp_path):
    seen = []

    def command(twist, datagram):
        arm(twist, datagram)
        seen.append(datagram)

    from cchp.policy.safety import SafetyConfig

    policy = OnlinePolicy(load_model(mc_checkpoint), safety=SafetyConfig(max_linear=0.05))
    with TwistReceiver(command) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
        s = run_live(tmp_path / "udp.mcap", make_rig(), policy, robot, LiveConfig(**CALM), keep_steps=True)
        for _ in range(50):
            if rx.stats.received >= s.sent + 3:
                break
            import time

            time.sleep(0.01)
    got = [d for d in seen if d is not None]
    assert s.fault is None and rx.stats.malformed == 0 and len(got) == s.sent + 3  # + the three stops
    assert [d.seq for d in got] == list(range(len(got)))
    assert [d.capture_ns for d in got[:-3]] == [st.t_ns for st in s.loop.steps]
    assert all(d.flags == {"stop"} and not any(d.twist) for d in got[-3:])
    assert all(d.max_age_s == 0.2 for d in got)
    sent = np.array([d.twist for d in got[:-3]])
    np.testing.assert_allclose(sent, np.stack([st.twist for st in s.loop.steps]), atol=1e-6)  # yaw 0: base = world
    assert np.abs(sent).max() > 0.02 and arm.last() == (0.0,) * 6
    speed = np.linalg.norm(sent[:, :3], axis=1)
    assert speed.max() <= 0.05 + 1e-6  # float32 on the wire
    limited = [d for d in got[:-3] if d.flags == {"limited"}]
    assert limited and all(np.linalg.norm(d.twist[:3]) > 0.0499 for d in limited)


def test_until_the_hand_is_seen_the_loop_sends_zero_twists_flagged_hand_lost(make_rig, mc_checkpoint, tmp_path):
    from collect.detectors import NoHandDetector

    with SimRobot() as robot:
        s = run_live(tmp_path / "nohand.mcap", make_rig(NoHandDetector()), _policy(mc_checkpoint), robot,
                     LiveConfig(**CALM), keep_steps=True)
        assert all(not tw.any() for _, tw in robot.log)
    assert s.fault is None and s.sent == s.pairs > 40 and s.hand_seen_fraction == 0
    assert all(st.flags == {"hand_lost"} and not st.twist.any() for st in s.loop.steps)


def test_the_config_refuses_a_stall_timeout_the_quarter_second_cannot_hold():
    from cchp.core.errors import DataError

    for bad in (0.0, 0.25, float("nan")):
        with pytest.raises(DataError, match="stall timeout"):
            LiveConfig(stall_timeout_s=bad)


@pytest.mark.parametrize("how", ["max_seconds", "stop"])
def test_a_time_limit_or_a_stop_ends_the_session_with_the_robot_stopped(make_rig, mc_checkpoint, tmp_path, how):
    import threading

    stop = threading.Event()
    cfg = LiveConfig(max_seconds=1.0 if how == "max_seconds" else None, **CALM)
    with SimRobot() as robot:
        if how == "stop":
            threading.Timer(1.0, stop.set).start()  # what the first Ctrl-C or SIGTERM does
        s = run_live(tmp_path / f"{how}.mcap", make_rig(), _policy(mc_checkpoint), robot, cfg, stop=stop,
                     keep_steps=True)
        log = list(robot.log)
    assert s.fault is None and s.stop_reason == {"max_seconds": "max_seconds reached", "stop": "stopped"}[how]
    assert 20 <= s.sent < 50 and any(tw.any() for _, tw in log)
    last_sent = max(st.sent_ns for st in s.loop.steps if st.sent_ns is not None)
    zero = next(t for t, tw in log if t >= last_sent and not tw.any())
    assert zero - last_sent <= 250_000_000 and not log[-1][1].any()
