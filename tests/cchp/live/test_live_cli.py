"""`cchp live` on the command line: a whole run with --json events, a fault's one line and exit code, bad
input refused in one line before anything moves, and the live page of the simulated arm."""

from __future__ import annotations

import json
import urllib.request

import numpy as np
import pytest

from cchp.cli import main

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)


def _rig_args(scene, openpose):
    return ["--cam0", str(scene.videos[0]), "--cam1", str(scene.videos[1]), "--calibration", str(scene.calibration),
            "--detector", "openpose:" + ",".join(map(str, openpose)), "--realtime"]


@pytest.fixture(scope="module")
def context_model(scene, tmp_path_factory):
    """A small untrained CCHP and a context data set of one user (U00) at 30 Hz, and the same at 15 Hz."""
    from annotate.dataset import Clip, write_dataset
    from cchp.checkpoint import save
    from cchp.model import CCHP, CCHPConfig

    d = tmp_path_factory.mktemp("live-context")
    n = 45
    clips = [Clip(f"U00-{i:03d}", "U00", "tx+", 1, scene.hand[:n].astype(np.float32), np.ones((n, 21), np.float32),
                  np.zeros((n, 6), np.float32), np.arange(n) / 30.0) for i in range(3)]
    write_dataset(d / "ctx", clips, rate_hz=30.0)
    write_dataset(d / "ctx15", clips, rate_hz=15.0)
    two = clips + [Clip(f"U01-{i:03d}", "U01", c.label, c.type, c.x, c.conf, c.y, c.t) for i, c in enumerate(clips)]
    write_dataset(d / "ctx2", two, rate_hz=30.0)
    ckpt = save(d / "cchp.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    return ckpt, d / "ctx", d / "ctx15", d / "ctx2"


def _events(out: str) -> list[dict]:
    return [json.loads(line) for line in out.strip().splitlines()]


def test_a_context_model_runs_to_the_end_of_the_files_with_json_events(scene, context_model, tmp_path, capsys):
    ckpt, ctx, _, _ = context_model
    out = tmp_path / "run.mcap"
    code = main(["live", "--checkpoint", str(ckpt), "--context", str(ctx), *_rig_args(scene, scene.openpose),
                 "--robot", "sim", "--no-view", "--stall-timeout", "0.2", "--json", "-o", str(out),
                 "--max-linear", "0.05", "--max-angular", "0.2"])  # an untrained model: keep the box in reach
    cap = capsys.readouterr()
    assert code == 0, cap.err
    events = _events(cap.out)
    assert events[-1]["event"] == "summary" and {e["event"] for e in events[:-1]} == {"status"}
    s = events[-1]
    assert s["fault"] is None and s["sent"] == s["pairs"] > 40 and s["robot"] == "sim"
    assert s["stop_reason"].endswith("end of file") and s["latency_ms"]["p99"] >= s["latency_ms"]["p50"] > 0
    st = events[0]
    assert set(st["fps"]) == {"cam0", "cam1"} and 0 <= st["hand_rate"] <= 1 and st["time_left_s"] is None
    from collect import open_recording

    rec = open_recording(out)
    assert rec.metadata["session"]["user_id"] == "U00" and rec.topics()["/live/twist"][1] == s["pairs"]
    # validated afterwards with what the command recorded: its checkpoint, its context, its limits
    assert main(["validate", str(out), "--no-mcap", "-o", str(tmp_path / "v"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] and doc["model"] == "cchp" and doc["replay"]["max_linear"] == 0.05
    assert doc["policy"]["reproduced"] and doc["policy"]["steps_compared"] == s["pairs"]
    assert doc["arm"]["recorded_arm"]["agrees"] and doc["sent"]["speed_over_limit_steps"] == 0


def test_a_fault_ends_with_one_line_and_its_exit_code(scene, mc_checkpoint, tmp_path, capsys):
    out = tmp_path / "lost.mcap"
    code = main(["live", "--checkpoint", str(mc_checkpoint), *_rig_args(scene, scene.openpose_lost), "--no-view",
                 "--stall-timeout", "0.2", "--max-seconds", "30", "--json", "-o", str(out)])
    cap = capsys.readouterr()
    assert code == 3 and "Traceback" not in cap.err
    last = cap.err.strip().splitlines()[-1]
    assert last.startswith("cchp: error: live loop stopped the robot: hand lost: no hand for more than")
    events = _events(cap.out)
    kinds = [e["event"] for e in events]
    (fault,) = [e for e in events if e["event"] == "fault"]
    assert kinds[-1] == "summary" and fault["kind"] == "hand_lost" and fault["exit_code"] == 3
    assert events[-1]["fault"]["kind"] == "hand_lost" and out.exists()
    assert 0 < events[0]["time_left_s"] <= 30


@pytest.mark.parametrize("case, code, words", [
    ("no checkpoint", 2, "--context"),  # the released CCHP by default, which reads a context
    ("missing checkpoint", 1, "no checkpoint at"),
    ("old features", 1, "hand-v1"),
    ("bad udp url", 2, "udp://HOST:PORT"),
    ("another robot", 2, "udp://HOST:PORT"),
    ("unknown host", 2, "--robot udp://no-such-host.invalid:9870"),
    ("context of another rate", 1, "15 Hz"),
    ("no context", 2, "--context"),
    ("several users", 2, "name one with --user"),
    ("no such user", 1, "NOBODY"),
    ("existing output", 1, "every session is kept"),
    ("stall timeout", 2, "stall timeout"),
    ("too fast", 2, "--max-linear must be in (0, 0.5] m/s"),
    ("model of another rate", 1, "trained at 15 Hz"),
])
def test_bad_input_is_one_line_and_a_non_zero_exit(scene, mc_checkpoint, context_model, tmp_path, capsys,
                                                   case, code, words):
    import torch

    from cchp.checkpoint import read
    from cchp.checkpoint.file import content_hash

    ckpt, _, ctx15, ctx2 = context_model
    out = tmp_path / "x.mcap"
    args = ["live", "--checkpoint", str(mc_checkpoint), *_rig_args(scene, scene.openpose), "--no-view", "-o", str(out)]
    if case == "no checkpoint":
        args = [a for a in args if a not in ("--checkpoint", str(mc_checkpoint))]
    elif case == "missing checkpoint":
        args[2] = str(tmp_path / "none.pt")
    elif case == "old features":
        doc = read(mc_checkpoint)
        doc["feature_version"] = "hand-v1"
        doc["content_sha256"] = content_hash(doc)
        torch.save(doc, tmp_path / "old.pt")
        args[2] = str(tmp_path / "old.pt")
    elif case == "bad udp url":
        args += ["--robot", "udp://127.0.0.1"]
    elif case == "another robot":
        args += ["--robot", "kinova"]
    elif case == "unknown host":
        args += ["--robot", "udp://no-such-host.invalid:9870"]
    elif case == "context of another rate":
        args[2] = str(ckpt)
        args += ["--context", str(ctx15)]
    elif case == "no context":
        args[2] = str(ckpt)
    elif case in ("several users", "no such user"):
        args[2] = str(ckpt)
        args += ["--context", str(ctx2)] + (["--user", "NOBODY"] if case == "no such user" else [])
    elif case == "existing output":
        out.write_bytes(b"an earlier session")
    elif case == "stall timeout":
        args += ["--stall-timeout", "0.5"]
    elif case == "too fast":
        args += ["--max-linear", "0.9"]
    elif case == "model of another rate":  # found at the first frame pair: the session's file is kept
        from cchp.checkpoint import save
        from cchp.model import MotionCloning, MotionCloningParams

        eye = tuple(map(tuple, np.eye(3)))
        args[2] = str(save(tmp_path / "mc15.pt", MotionCloning(MotionCloningParams(eye, 1.0, eye, 1.0, rate_hz=15.0))))
    assert main(args) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cchp: error:") and words in err[0], err
    assert case in ("existing output", "model of another rate") or not out.exists()
    if case == "existing output":
        assert out.read_bytes() == b"an earlier session"


def test_the_live_page_serves_the_arm_the_hand_and_the_twist(scene):
    import socket

    from cchp.live import LiveView, SimRobot
    from collect.box import BoxPose
    from collect.recorder import PairResult

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with SimRobot() as robot, LiveView(robot, (0.12, 0.12, 0.12), np.eye(3), port=port) as view:
        page = urllib.request.urlopen(view.url, timeout=10).read()
        assert b"<html" in page.lower()
        hand = scene.hand[0].copy()
        hand[3] = np.nan  # a missing keypoint collapses its bones
        box = BoxPose(np.array([0.0, 0.0, 0.2]), np.array([0, 0, 0, 1.0]), 2, 0.5, True)
        pair = PairResult(0, 0, hand, np.ones(21), box)
        view(pair, np.array([0.1, 0, 0, 0, 0, 0.2]), "ok")
        np.testing.assert_allclose(view._twist.points[0, 1] - view._twist.points[0, 0], [0.1, 0, 0], atol=1e-6)
        assert view._tracked.visible and "ok" in view._text.content
        segs = view._hand.points
        assert np.isfinite(segs).all() and not np.abs(segs[view._bones[:, 1] == 3]).any()
