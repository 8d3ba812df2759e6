"""`cchp annotate ...`: JSON output, one-line errors with the right exit codes."""

from __future__ import annotations

import json

from cchp.cli import main


def test_derive_json_and_export(small_recording, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["annotate", "derive", str(small_recording.path), "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["clips"] == 4 and report["recordings"][0]["user"] == "U07"
    assert abs(report["recordings"][0]["lag"]["lag_s"] - small_recording.lag_s) < 1 / 30
    assert (out / "manifest.json").exists()
    assert main(["annotate", "export-rerun", str(out), "-o", str(tmp_path / "a.rrd"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["clips"] == 4


def test_bad_input_is_one_line_and_nonzero(recording_factory, tmp_path, capsys):
    no_cues = recording_factory(cues=False)
    assert main(["annotate", "derive", str(no_cues.path), "-o", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no cue" in err[0] and not (tmp_path / "d").exists()
    assert main(["annotate", "export-rerun", str(no_cues.path), "-o", str(tmp_path / "x.txt")]) == 2
    assert "rrd" in capsys.readouterr().err
    assert main(["annotate", "serve", str(tmp_path / "missing"), "--port", "70000"]) == 2
    assert main(["annotate", "derive", str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "d")]) == 1
    assert "not found" in capsys.readouterr().err
