"""`cchp validate LIVE.mcap`: a recorded live session checked after the fact: its sent twists replayed on the
simulated Gen3 (agreeing with the arm the session drove), its policy re-run on the recorded hand (giving the
twists sent again), its limits, its faults; and one line for what is not a live recording."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from cchp.checkpoint import load_model
from cchp.cli import main
from cchp.live import LiveConfig, SimRobot, UdpRobot, run_live
from cchp.policy.online import OnlinePolicy
from cchp.robot.udp import TwistReceiver
from collect import open_recording
from collect.detectors import SyntheticDetector

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

CALM = dict(stall_timeout_s=0.2)


@pytest.fixture(scope="module")
def sim_session(scene, mc_checkpoint, tmp_path_factory):
    """A --robot sim session over the scene (world yaw 90 deg), naming its checkpoint as cchp live does."""
    import time

    from collect.box import default_box
    from collect.cameras import VideoFileSource
    from collect.cli_rig import Rig

    out = tmp_path_factory.mktemp("live-validate") / "live.mcap"
    start = time.time_ns()  # the make_rig fixture's rig, made once for the module
    rig = Rig(scene.calib, default_box(), tuple(VideoFileSource(p, f"cam{i}", start_ns=start, realtime=True)
                                                for i, p in enumerate(scene.videos)),
              SyntheticDetector(scene.calib, scene.hand, noise_px=0.5))
    with SimRobot() as robot:
        s = run_live(out, rig, OnlinePolicy(load_model(mc_checkpoint)), robot, LiveConfig(world_yaw_deg=90.0, **CALM),
                     keep_steps=True, metadata={"checkpoint": str(mc_checkpoint), "context": "", "user": "unknown"})
    assert s.fault is None
    return out, s


def _validate(capsys, *argv) -> tuple[int, dict | None, str]:
    code = main(["validate", *map(str, argv), "--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return code, (json.loads(cap.out) if code == 0 else None), cap.err


def test_a_sim_session_validates_its_replay_agrees_with_the_arm_and_the_policy_gives_the_twists_again(
        sim_session, tmp_path, capsys):
    out, s = sim_session
    code, doc, err = _validate(capsys, out, "-o", tmp_path / "v")
    assert code == 0 and doc["format"] == "cchp.validate-live" and doc["ok"] is True
    assert doc["steps"] == s.pairs and doc["robot"] == "sim" and doc["rate_hz"] == 30.0
    sent = doc["sent"]
    assert sent["twists_sent"] == s.sent and sent["faults"] == [] and sent["end"]["status"] == "ok"
    assert sent["speed_over_limit_steps"] == 0 and sent["acceleration_over_limit_steps"] == 0
    assert 0.02 < sent["max_speed_m_s"] <= 0.25 and sent["latency_ms"]["n"] == s.sent
    arm = doc["arm"]
    assert arm["safe"] and arm["steps"] == s.pairs and arm["self_collision_steps"] == 0
    assert arm["recorded_arm"]["states"] == s.sent and arm["recorded_arm"]["agrees"]  # same controller, same arm
    assert arm["recorded_arm"]["max_joint_error_rad"] < 1e-9
    pol = doc["policy"]
    assert pol["checked"] and pol["reproduced"] and pol["steps_compared"] == s.pairs
    assert pol["max_linear_difference_m_s"] < 1e-9 and pol["status_mismatches"] == 0
    report = json.loads((tmp_path / "v" / "report.json").read_text())
    assert report["ok"] is True and report["outputs"]["mcap"] == str(tmp_path / "v" / "sim.mcap")
    sim = open_recording(tmp_path / "v" / "sim.mcap")
    assert sim.topics()["/sim/joint_states"][1] == s.pairs + 1
    # the replay's last joint state is the arm the session left
    last_live = [m.data["position"] for m in open_recording(out).messages(topics=["/sim/joint_states"])][-1]
    last_sim = [m.data["position"] for m in sim.messages(topics=["/sim/joint_states"])][-1]
    np.testing.assert_allclose(last_sim, last_live, atol=1e-9)


def test_another_policy_does_not_reproduce_the_session_and_the_report_says_so(sim_session, tmp_path, capsys):
    from cchp.checkpoint import save
    from cchp.model import MotionCloning, MotionCloningParams

    out, _ = sim_session
    eye = tuple(map(tuple, np.eye(3)))
    other = save(tmp_path / "mc2.pt", MotionCloning(MotionCloningParams(eye, 2.0, eye, 2.0)))
    code, doc, _ = _validate(capsys, out, "--checkpoint", other, "--no-mcap", "-o", tmp_path / "v")
    assert code == 0 and doc["ok"] is False
    assert doc["policy"]["checked"] and not doc["policy"]["reproduced"] and doc["policy"]["steps_differing"] > 10
    assert doc["arm"]["recorded_arm"]["agrees"]  # what was sent still replays as it ran
    code = main(["validate", str(out), "--checkpoint", str(other), "--no-mcap", "-o", str(tmp_path / "t")])
    assert code == 0 and "NOT REPRODUCED" in capsys.readouterr().out


def test_a_tighter_controller_or_a_different_start_changes_the_replay_not_the_verdict_on_what_was_sent(
        sim_session, tmp_path, capsys):
    out, _ = sim_session
    code, doc, _ = _validate(capsys, out, "--max-linear", "0.01", "--no-policy", "--no-mcap", "-o", tmp_path / "v")
    assert code == 0 and doc["replay"]["max_linear"] == 0.01
    assert doc["arm"]["limit_hits"]["linear_clipped"] > 0 and not doc["arm"]["recorded_arm"]["agrees"]
    assert doc["policy"] == {"checked": False, "why": "not asked (--no-policy)"}
    code, doc, _ = _validate(capsys, out, "--start", "0.55", "0.05", "0.4", "--no-policy", "--no-mcap",
                             "-o", tmp_path / "w")
    assert code == 0 and doc["arm"]["recorded_arm"] is None and doc["arm"]["safe"]  # another start: not compared


def test_a_udp_session_with_a_lost_hand_validates_with_its_fault_and_its_stop_excluded(scene, make_rig, mc_checkpoint,
                                                                                       tmp_path, capsys):
    out = tmp_path / "lost.mcap"
    rig = make_rig(SyntheticDetector(scene.calib, scene.hand[:scene.lost_at], noise_px=0.5))
    with TwistReceiver(lambda twist, datagram: None) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
        s = run_live(out, rig, OnlinePolicy(load_model(mc_checkpoint)), robot, LiveConfig(**CALM), keep_steps=True)
    assert s.fault is not None and s.fault.kind == "hand_lost"
    code, doc, _ = _validate(capsys, out, "--no-mcap", "-o", tmp_path / "v")  # no checkpoint recorded
    assert code == 0 and doc["robot"].startswith("udp://") and doc["arm"]["recorded_arm"] is None
    assert doc["policy"] == {"checked": False, "why": "the recording names no checkpoint: pass --checkpoint"}
    assert doc["sent"]["flags"]["stop"] == 1 and doc["sent"]["flags"]["braking"] >= 1
    assert len(doc["sent"]["faults"]) == 1 and "hand_lost" in doc["sent"]["faults"][0]
    assert doc["sent"]["acceleration_over_limit_steps"] == 0  # braking within the limits; the stop is not counted
    code, doc, _ = _validate(capsys, out, "--checkpoint", mc_checkpoint, "--no-mcap", "-o", tmp_path / "w")
    pol = doc["policy"]
    assert code == 0 and pol["reproduced"] and pol["steps_compared"] == s.pairs - 1  # all but the stop
    assert doc["ok"] is True


def _one_line(capsys, argv, code, words):
    assert main(["validate", *map(str, argv)]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cchp: error:") and "Traceback" not in err[0], err
    assert all(w in err[0] for w in words), err[0]


def test_what_is_not_a_whole_live_recording_gets_one_line_and_exit_1(sim_session, tmp_path, capsys):
    from collect import RecordingWriter

    out, _ = sim_session
    plain = tmp_path / "plain.mcap"  # a recording, but not of cchp live
    with RecordingWriter(plain) as w:
        w.write("/health", "cchp.Health", {"timestamp": {"sec": 0, "nsec": 0}, "source": "cam0", "kind": "stall",
                                           "count": 1, "detail": "", "version": 1}, 1)
    _one_line(capsys, [plain, "-o", tmp_path / "o1"], 1, ["not a cchp live recording", "/live/twist"])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    _one_line(capsys, [cut, "-o", tmp_path / "o2"], 1, ["truncated", "cchp collect recover"])
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a recording\n")
    _one_line(capsys, [junk, "-o", tmp_path / "o3"], 1, ["not an MCAP recording"])
    _one_line(capsys, [tmp_path / "missing.mcap", "-o", tmp_path / "o4"], 1, ["not found"])
    shutil.copy(out, tmp_path / "ok.mcap")
    _one_line(capsys, [tmp_path / "ok.mcap", "--split", "paper", "-o", tmp_path / "o5"], 2, ["--split"])
    _one_line(capsys, [tmp_path / "ok.mcap", "--checkpoint", "mc", "-o", tmp_path / "o6"], 2, ["--checkpoint mc"])
    _one_line(capsys, [tmp_path / "ok.mcap", "--checkpoint", tmp_path / "none.pt", "-o", tmp_path / "o7"], 1,
              ["--no-policy"])
    _one_line(capsys, [tmp_path, "-o", tmp_path / "o8"], 2, ["--split is required"])


def test_a_recording_from_before_the_release_cut_keeps_its_limits():
    import json

    from cchp.live.validate import session_safety

    old = {"max_lin": 0.2, "max_ang": 0.5, "max_lin_acc": 0.9, "max_ang_acc": 3.0, "hand_timeout_s": 0.25,
           "max_abs_coord_m": 5.0, "rate_hz": 30.0}
    s = session_safety({"safety": json.dumps(old)})
    assert (s.max_linear, s.max_angular, s.max_linear_acc, s.max_angular_acc) == (0.2, 0.5, 0.9, 3.0)
