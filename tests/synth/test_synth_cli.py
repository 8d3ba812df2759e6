"""``cchp datasets synth`` on the command line."""

from __future__ import annotations

import json

from cchp.cli import main
from collect import open_recording


def test_synth_command_writes_recordings_and_clips(tmp_path, capsys):
    out, clips = tmp_path / "rec", tmp_path / "clips"
    code = main(["datasets", "synth", "-o", str(out), "--users", "2", "--clips-per-user", "1", "--seed", "3",
                 "--clips-out", str(clips), "--processes", "1", "--no-viewer-topics", "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert [u["user"] for u in res["users"]] == ["U01", "U02"]
    assert (clips / "manifest.json").exists()
    rec = open_recording(res["recordings"][0])
    assert "/hand/scene" not in rec.topics() and "/hand/keypoints" in rec.topics()


def test_synth_command_bad_input_is_one_line(tmp_path, capsys):
    assert main(["datasets", "synth", "-o", str(tmp_path), "--clips-per-user", "100"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--clips-per-user" in err[0]
    assert main(["datasets", "synth", "-o", str(tmp_path), "--processes", "0"]) == 2
