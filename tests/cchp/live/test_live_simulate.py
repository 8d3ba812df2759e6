"""`cchp live --simulate`: no cameras, a simulated user performing the new-user cues before two simulated
cameras, the released CCHP with the user's own context, the simulated Gen3; the recording validates, and
options that belong to cameras are refused in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cchp.cli import main

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)


def test_a_short_simulated_run_moves_the_arm_and_validates(tmp_path, capsys):
    out = tmp_path / "sim.mcap"
    # 8 s of capture at 4x real time: the lead-in and the first cue (ty+rz+) and into the second
    code = main(["live", "--simulate", "--speed", "4", "--max-seconds", "8", "--no-view", "--json", "-o", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    events = [json.loads(line) for line in cap.out.strip().splitlines()]
    s = events[-1]
    assert s["event"] == "summary" and s["fault"] is None and s["stop_reason"] == "max_seconds reached"
    # 240 pairs, less the frames a busy machine drops (counted on /health): 236-239 at load 4 on the 2 shared
    # cores; the bound only says the run got going, how many a machine keeps up with is not this test's
    assert s["robot"] == "sim" and s["sent"] == s["pairs"] > 60 and s["hand_seen_fraction"] > 0.9
    ctx = tmp_path / "sim-context"  # the simulated user's own context, made as context new-user --simulate makes it
    assert (ctx / "manifest.json").is_file() and f"context of the simulated user NEW01" in cap.err

    from collect import open_recording

    rec = open_recording(out)
    assert rec.metadata["session"]["user_id"] == "NEW01"
    live = rec.metadata["live"]
    assert live["checkpoint"] == "default" and live["context"] == str(ctx) and "speed 4" in live["simulated"]
    twists = np.array([[m.data["linear"][k] for k in "xyz"] for m in rec.messages(topics=["/live/twist"])])
    assert np.abs(twists).max() > 0.02  # the arm moved: the user's first gesture reached it

    assert main(["validate", str(out), "--no-mcap", "-o", str(tmp_path / "v"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] and doc["model"] == "cchp" and doc["policy"]["reproduced"]
    assert doc["arm"]["recorded_arm"]["agrees"] and doc["sent"]["speed_over_limit_steps"] == 0


@pytest.mark.parametrize("extra, words", [
    (["--simulate", "--cam0", "0"], "--simulate uses the simulated rig"),
    (["--simulate", "--calibration", "calib.json", "--realtime"], "drop --calibration/--realtime"),
    (["--simulate", "--detector", "openpose:a,b"], "drop --detector"),
    (["--simulate", "--speed", "0"], "--speed must be in (0, 20]"),
    (["--simulate", "--sim-family", "juggling"], "--sim-family 'juggling'"),
    (["--speed", "4"], "--speed goes with --simulate"),
    (["--simulate", "--robot", "udp://no-such-host.invalid:9870"], "--robot udp://no-such-host.invalid:9870"),
    (["--sim-seed", "3", "--cam0", "0", "--cam1", "1", "--calibration", "c.json"], "--sim-seed goes with --simulate"),
    ([], "cchp live needs --cam0, --cam1, --calibration"),
])
def test_options_that_do_not_go_together_are_one_line_and_exit_2(tmp_path, capsys, extra, words):
    out = tmp_path / "x.mcap"
    assert main(["live", *extra, "--no-view", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cchp: error:") and words in err[0], err
    assert not out.exists() and not (tmp_path / "x-context").exists()


def test_an_existing_context_folder_is_never_written_over(tmp_path, capsys):
    (tmp_path / "x-context").mkdir()
    assert main(["live", "--simulate", "--no-view", "-o", str(tmp_path / "x.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x-context exists" in err[0] and "--context" in err[0]
    assert not (tmp_path / "x.mcap").exists()


def test_sigterm_ends_a_simulated_run_with_the_arm_stopped_and_the_recording_finished(tmp_path, arm):
    import os
    import signal
    import subprocess
    import sys
    import time

    from cchp.robot.udp import TwistReceiver
    from collect import open_recording

    out = tmp_path / "term.mcap"
    with TwistReceiver(arm) as rx:
        proc = subprocess.Popen([sys.executable, "-m", "cchp.cli", "live", "--simulate", "--speed", "2", "--robot",
                                 f"udp://127.0.0.1:{rx.port}", "--stall-timeout", "0.2", "--json", "-o", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            for line in proc.stdout:
                e = json.loads(line)
                if e["event"] == "status" and arm.moved():  # the arm moves: stop it as a lab's kill would
                    proc.send_signal(signal.SIGTERM)
                    break
            rest, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.1)
        assert proc.returncode == 0, err
        assert not any(arm.last()) and rx.stats.deadman_stops == 0  # stopped by the sender, not the deadman
        assert any(ev == "stop" for ev, _ in rx.stats.events)
    s = json.loads(rest.strip().splitlines()[-1])
    assert s["event"] == "summary" and s["fault"] is None and s["stop_reason"] == "stopped"
    rec = open_recording(out)  # finished cleanly: no recover needed
    assert rec.topics()["/live/step"][1] == s["pairs"] > 30
