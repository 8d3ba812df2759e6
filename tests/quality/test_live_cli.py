"""`cchp context new-user --live --simulate`: the whole sitting end to end (simulated user -> simulated cameras
in real time -> recorder -> cut, vet, redo -> context), accelerated; Ctrl-C; bad input in one line.

Accelerated: a 10-cue protocol of 1.5 s cues (not the 32 cues of 5 s) and the simulated cameras' clock at
2.5 x real time. The default 32 cues at real time are the slow test (test_live_slow.py).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cchp.cli import main
from collect.protocol import CueSpec, Protocol
from collect import open_recording
from collect.streams import read_cues
from quality.context import load_context

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

LABELS = ["tx+", "ry-", "tz+", "rx+", "ty-", "ry-", "tx+", "ty-", "rx+", "tz+"]
CLI = [sys.executable, "-m", "cchp.cli"]


def short_protocol(path: Path) -> Path:
    Protocol("short-10", tuple(CueSpec(i, lab, 1.5, 0.5) for i, lab in enumerate(LABELS)), countdown_s=0.5).save(path)
    return path


@pytest.fixture(scope="module")
def sitting(tmp_path_factory):
    """One accelerated sitting: cue 6 (the second tx+) performed the other way round."""
    import contextlib
    import io

    d = tmp_path_factory.mktemp("live")
    out = d / "NEW01"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["context", "new-user", "--live", "--simulate", "--sim-seed", "2", "--sim-improvise", "6",
                   "--speed", "2.5", "--protocol", str(short_protocol(d / "short.json")), "--budget-s", "40",
                   "--no-page", "-o", str(out), "--json"])
    return rc, [json.loads(line) for line in buf.getvalue().splitlines()], out


def test_the_odd_clip_is_redone_and_the_context_written(sitting):
    rc, events, out = sitting
    assert rc == 0
    summary = events[-1]
    assert summary["event"] == "summary" and summary["complete"] and summary["stop_reason"] == "protocol finished"
    # the odd clip is redone first; on a loaded machine dropped frames can leave the redo still disagreeing,
    # and the flow then redoes the other tx+ clip too (the only other clip it may touch)
    assert summary["clips_kept"] == 10 and summary["clips_redone"] >= 1 and summary["clips_rejected"] == 0
    assert summary["redo_cues"]["10"] == 6 and set(summary["redo_cues"].values()) <= {0, 6}
    assert summary["session_s"] <= 40.0
    redo = [e for e in events if e["event"] == "redo"]
    assert (redo[0]["cue"], redo[0]["label"], redo[0]["session_cue"]) == (6, "tx+", 10)
    assert all(e["label"] == "tx+" for e in redo)
    verdicts = [(e["cue"], e["verdict"]) for e in events if e["event"] == "verdict"]
    assert (6, "redo") in verdicts and verdicts.index((6, "redo")) < events.index(redo[0])
    ticks = [e for e in events if e["event"] == "status"]  # the status line as events
    assert ticks and {"fps", "drops", "box_rate", "hand_rate", "latency_ms", "time_left_s", "to_redo"} <= set(ticks[-1])
    assert set(ticks[-1]["fps"]) == {"cam0", "cam1"} and ticks[-1]["hand_rate"] > 0.5
    assert ticks[0]["time_left_s"] > ticks[-1]["time_left_s"] > 0
    saved = json.loads((out / "summary.json").read_text())
    assert saved["clips_kept"] == 10 and saved["recording"] == str(out / "session.mcap")
    m = json.loads((out / "manifest.json").read_text())
    src = {c["id"]: c["source"] for c in m["clips"]}
    assert src["NEW01-006"]["attempt"] >= 1 and src["NEW01-006"]["session_cue"] >= 10
    ctx = load_context(out, accepted_only=True)
    assert len(ctx) == 10 and all(x.shape[1:] == (21, 3) and y.shape[1] == 6 for x, y in ctx)


def test_the_raw_session_is_one_recording_with_the_redo_cue(sitting):
    _, events, out = sitting
    rec = open_recording(out / "session.mcap")
    assert rec.protocol.name == "short-10" and rec.metadata["session"]["user_id"] == "NEW01"
    starts = [(c.index, c.label) for c in read_cues(rec) if c.event == "start"]
    n_redo = len(starts) - len(LABELS)
    assert n_redo >= 1 and starts == [(i, lab) for i, lab in enumerate(LABELS)] + [(10 + k, "tx+") for k in range(n_redo)]
    cue_events = [(e["cue"], e["phase"], e["redo_of"]) for e in events if e["event"] == "cue"]
    assert len(cue_events) == 3 * (10 + n_redo)
    assert cue_events[30:33] == [(10, "countdown", 6), (10, "start", 6), (10, "end", 6)]


def test_cchp_run_uses_the_context(sitting, tmp_path, capsys):
    from cchp.checkpoint import save
    from cchp.model import CCHP, CCHPConfig

    _, _, out = sitting
    save(tmp_path / "c.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    capsys.readouterr()
    assert main(["run", "--checkpoint", str(tmp_path / "c.pt"), "--context", str(out), str(out / "session.mcap"),
                 "--json"]) == 0
    tw = np.array([json.loads(s)["twist"] for s in capsys.readouterr().out.strip().splitlines()])
    assert tw.shape[1] == 6 and len(tw) > 300 and np.all(np.isfinite(tw))


def test_ctrl_c_keeps_the_recording_and_writes_the_clips_that_passed(tmp_path):
    out = tmp_path / "ctx"
    proc = subprocess.Popen(CLI + ["context", "new-user", "--live", "--simulate", "--sim-seed", "2", "--speed", "2.5",
                                   "--protocol", str(short_protocol(tmp_path / "p.json")), "--no-page", "-o",
                                   str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    for line in proc.stdout:
        e = json.loads(line)
        if e["event"] == "verdict" and e["verdict"] == "kept":  # some clips passed: interrupt the sitting
            proc.send_signal(signal.SIGINT)
            break
    rest, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    summary = json.loads(rest.strip().splitlines()[-1])
    assert summary["event"] == "summary" and summary["stop_reason"] == "stopped" and not summary["complete"]
    assert 2 <= summary["clips_kept"] < 10 and summary["clips_not_performed"] > 0
    assert "stopping" in err and "clips that passed" in err
    assert len(load_context(out)) == summary["clips_kept"]
    rec = open_recording(out / "session.mcap")  # finished cleanly: no recover needed
    assert rec.protocol.name == "short-10"
    left = Protocol.load(out / "redo-protocol.json")
    assert len(left.cues) == 10 - summary["clips_kept"]


def _one_line(args, capsys, code):
    assert main(args) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    return err[0]


def test_bad_input_is_one_line(tmp_path, capsys):
    base = ["context", "new-user", "--live"]
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    assert "not an empty folder" in _one_line(base + ["--simulate", "-o", str(tmp_path / "full")], capsys, 1)
    (tmp_path / "rec.mcap").write_bytes(b"")
    assert "never overwritten" in _one_line(base + ["--simulate", "--recording-out", str(tmp_path / "rec.mcap"), "-o",
                                                    str(tmp_path / "a")], capsys, 1)
    assert "--recording" in _one_line(base + ["--recording", "x.mcap", "-o", str(tmp_path / "b")], capsys, 2)
    assert "--cam0" in _one_line(base + ["-o", str(tmp_path / "c")], capsys, 2)
    assert "--simulate" in _one_line(base + ["--speed", "3", "--cam0", "0", "--cam1", "1", "--calibration", "c.json",
                                            "--user", "U", "-o", str(tmp_path / "d")], capsys, 2)
    assert "calib" in _one_line(base + ["--cam0", "0", "--cam1", "1", "--calibration", str(tmp_path / "none.json"),
                                        "--user", "U", "-o", str(tmp_path / "e")], capsys, 1)
    assert "--live" in _one_line(["context", "new-user", "--simulate", "--speed", "2", "-o", str(tmp_path / "f")],
                                 capsys, 2)
    assert not any((tmp_path / n).exists() for n in "abcdef")
