"""The released models: present, hashed, loadable by name, and reproducing their recorded Table I rows."""

from __future__ import annotations

import json
import math
import shutil

import pytest

from cchp.checkpoint import load_model, read
from cchp.checkpoint.release import ALIASES, INDEX, RELEASE_DIR, ROWS, released_file, resolve
from cchp.core.files import file_sha256
from cchp.checkpoint.release import release_index as index
from cchp.core.errors import DataError

ROOT = RELEASE_DIR.parents[2]


def test_every_row_is_released_weights_only_and_matches_both_hashes():
    doc = index()
    assert set(doc["models"]) == set(ROWS)
    total = 0
    for row in ROWS:
        entry = doc["models"][row]
        path = released_file(row)
        total += path.stat().st_size
        assert file_sha256(path) == entry["file_sha256"]
        ck = read(path)  # checks the content hash
        assert ck["content_sha256"] == entry["content_sha256"] and ck["train_state"] is None
        assert ck["model"] == row and ck["meta"]["recipe"] == "default"
        assert entry["meta"]["dataset"]["manifest"].startswith("sha256:")
        assert doc["dataset"]["generator"].startswith("cchp datasets synth")
        if row != "mc":
            assert entry["history"] and entry["train_wall_s"] > 0
    assert total < 12e6  # a few MB in all


def test_names_resolve_and_a_path_wins_over_a_name(tmp_path, monkeypatch):
    for name, row in ALIASES.items():
        assert resolve(name) == RELEASE_DIR / f"{row}.pt"
        assert load_model(name).name == row
    assert resolve("released") == RELEASE_DIR
    monkeypatch.chdir(tmp_path)
    (tmp_path / "default").write_text("not a checkpoint")
    assert resolve("default") == tmp_path / "default" or resolve("default").name == "default"
    with pytest.raises(DataError, match="not a cchp checkpoint|cannot read"):
        load_model("default")


def test_a_damaged_release_is_refused(tmp_path, monkeypatch):
    from cchp.checkpoint import release

    copy = tmp_path / "released"
    shutil.copytree(RELEASE_DIR, copy)
    data = bytearray((copy / "cchp.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (copy / "cchp.pt").write_bytes(bytes(data))
    with pytest.raises(DataError, match="does not match the hash"):
        released_file("cchp", folder=copy)
    monkeypatch.setattr(release, "RELEASE_DIR", tmp_path / "nowhere")
    with pytest.raises(DataError, match="no released models"):
        release.resolve("default")


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return set(a) == set(b) and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-4, abs_tol=1e-6)
    return a == b


def test_released_models_reproduce_their_recorded_table_rows_on_the_fixed_subset(cli, tmp_path):
    doc = index()
    sub = doc["subset"]
    r = cli("eval", ROOT / sub["path"], "--split", sub["split"], "--checkpoint", "released", "-o", tmp_path,
            "--seed", "0", "--threads", "1", timeout=300)
    assert r.code == 0, r.err
    rows = json.loads((tmp_path / "table.json").read_text())["rows"]
    recorded = sub["table"]["rows"]
    assert set(recorded) == set(ROWS)
    for row in ROWS:
        for cell, value in recorded[row].items():
            assert _close(rows[row][cell], value), (row, cell, rows[row][cell], value)


def test_run_and_eval_take_a_release_name(cli, tmp_path):
    assert (RELEASE_DIR / INDEX).exists()
    r = cli("eval", ROOT / index()["subset"]["path"], "--split", "release", "--checkpoint", "cchp=default",
            "--checkpoint", "mc=mc-default", "-o", tmp_path / "t", "--threads", "1", timeout=300)
    assert r.code == 0, r.err
    assert set(json.loads((tmp_path / "t" / "table.json").read_text())["rows"]) == {"cchp", "mc"}
