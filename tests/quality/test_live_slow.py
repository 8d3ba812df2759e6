"""The five-minute sitting at real time (slow): the default 32 cues, one simulated user two of whose clips
are performed the other way round, through the simulated cameras in real time; the odd clips are redone in
the same session, it ends within the five minutes, and the context loads in `cchp run` and `cchp live`."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quality.context import load_context

ODD = (20, 27)  # the second tz- and the second tz+ of the default protocol (seed 0)


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cchp.cli", *args], capture_output=True, text=True, timeout=900)


def _replay_as_files(rec_path: Path, d: Path, n: int = 150) -> list[str]:
    """The session's first ``n`` frames of each camera as blank image folders and OpenPose JSON folders of
    the 2D hand the recorder saw, with the rig's calibration: the rig options of `cchp live`."""
    import cv2

    from collect.streams import read_hand2d
    from collect.synth.rig import default_rig

    calib = default_rig()
    calib.save(d / "calib.json")
    args = []
    for cam in calib.cameras[:2]:
        _, uv, conf = read_hand2d(rec_path, cam.name)
        img, op = d / f"{cam.name}-img", d / f"{cam.name}-op"
        img.mkdir()
        op.mkdir()
        blank = np.zeros((cam.height, cam.width, 3), np.uint8)
        for i in range(n):
            cv2.imwrite(str(img / f"f{i:05d}.png"), blank)
            kp = np.concatenate([np.nan_to_num(uv[i]), conf[i][:, None]], axis=1)
            people = [{"hand_right_keypoints_2d": kp.ravel().tolist()}]
            (op / f"live_{i:012d}_keypoints.json").write_text(json.dumps({"people": people}))
        args.append((str(img), str(op)))
    return ["--cam0", args[0][0], "--cam1", args[1][0], "--calibration", str(d / "calib.json"),
            "--detector", f"openpose:{args[0][1]},{args[1][1]}"]


@pytest.mark.slow
def test_the_five_minute_sitting_at_real_time(tmp_path):
    from cchp.checkpoint import save
    from cchp.model import CCHP, CCHPConfig

    out = tmp_path / "NEW01"
    t0 = time.monotonic()
    r = _run("context", "new-user", "--live", "--simulate", "--sim-seed", "2", "--sim-improvise",
             ",".join(map(str, ODD)), "--no-page", "-o", str(out), "--json")
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    events = [json.loads(line) for line in r.stdout.splitlines()]
    s = events[-1]
    assert s["event"] == "summary" and s["complete"] and s["speed"] == 1.0
    assert s["clips_kept"] == 32 and s["clips_rejected"] == 0
    assert sorted(s["redo_cues"].values()) == list(ODD)  # the odd clips, and only they, cued again
    slots = {c["cue"]: c for c in s["clips"]}
    assert all(slots[i]["attempts"] == 2 and slots[i]["verdict"] == "kept" for i in ODD)
    assert s["total_s"] <= 300.0 and wall <= 300.0, (s["total_s"], wall)  # the five minutes
    assert len(load_context(out, accepted_only=True)) == 32

    save(tmp_path / "c.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    r = _run("run", "--checkpoint", str(tmp_path / "c.pt"), "--context", str(out), str(out / "session.mcap"), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    tw = np.array([json.loads(line)["twist"] for line in r.stdout.splitlines()])
    assert len(tw) == s["pairs"] and np.all(np.isfinite(tw))

    rig = _replay_as_files(out / "session.mcap", tmp_path)
    r = _run("live", "--checkpoint", str(tmp_path / "c.pt"), "--context", str(out), *rig, "--robot", "sim",
             "--no-view", "--stall-timeout", "0.2", "--max-linear", "0.02", "--max-angular", "0.1",  # untrained:
             "--json", "-o", str(tmp_path / "live.mcap"))  # slow, so the simulated box stays in its workspace
    assert r.returncode == 0, r.stderr[-2000:]
    live = json.loads(r.stdout.splitlines()[-1])
    assert live["event"] == "summary" and live["fault"] is None and live["sent"] == live["pairs"] > 100
