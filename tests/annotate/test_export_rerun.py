"""export-rerun: the .rrd passes `rerun rrd verify` and holds the expected columns."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from annotate.derive import derive
from annotate.export_rerun import export_rerun
from cchp.core.errors import DataError


def _rerun_cli() -> str:
    exe = Path(sys.executable).parent / "rerun"
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if not found:
        pytest.skip("the rerun CLI is not installed")
    return found


def _chunks(rrd: Path) -> dict[str, int]:
    cli = _rerun_cli()
    env = {"PATH": "/usr/bin:/bin", "HOME": str(rrd.parent)}
    ok = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, env=env, timeout=60)
    assert ok.returncode == 0, ok.stderr
    out = subprocess.run([cli, "rrd", "print", "-v", str(rrd)], capture_output=True, text=True, env=env,
                         timeout=60).stdout
    rows: dict[str, int] = {}
    for n, entity in re.findall(r"with (\d+) rows .*? - (/\S+) - data columns", out):
        rows[entity] = rows.get(entity, 0) + int(n)
    return rows


def test_recording_export(small_recording, tmp_path):
    out = tmp_path / "rec.rrd"
    summary = export_rerun(small_recording.path, out)
    rows = _chunks(out)
    n = small_recording.t_ns.size
    assert rows["/world/hand"] == n == summary["frames"]
    assert rows["/cues"] == 3 * len(small_recording.protocol.cues)
    assert all(rows[f"/twist/{k}/{a}"] > 0.9 * n for k in "vw" for a in "xyz")
    assert rows["/world/box"] > 0.9 * n


def test_dataset_export_and_bad_source(small_recording, tmp_path):
    derive([small_recording.path], tmp_path / "ds")
    out = tmp_path / "ds.rrd"
    summary = export_rerun(tmp_path / "ds", out, user="U07")
    rows = _chunks(out)
    assert summary["clips"] == 4 and rows["/cues"] == 4
    assert rows["/twist/v/x"] == rows["/world/hand"] == summary["frames"]
    with pytest.raises(DataError, match="no clips"):
        export_rerun(tmp_path / "ds", tmp_path / "x.rrd", user="NOPE")
    with pytest.raises(DataError, match="neither"):
        export_rerun(tmp_path / "missing", tmp_path / "x.rrd")
