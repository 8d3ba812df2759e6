"""Two review sessions on one annotations file: no edit lost, undo stays within its session."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from annotate.review.store import AnnotationStore
from cchp.core.errors import DataError

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_review_writers", ROOT / "bench" / "bench_review_writers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_two_processes_editing_at_once_keep_every_edit():
    kept, _ = _bench().run(18, naive=False)
    assert kept == 36


def test_the_old_whole_file_save_loses_edits_which_is_what_the_lock_prevents():
    kept, _ = _bench().run(18, naive=True)
    assert kept < 36


def test_interleaved_sessions_see_each_other_and_undo_their_own(tmp_path):
    path = tmp_path / "annotations.json"
    a, b = AnnotationStore(path, {"kind": "dataset"}), AnnotationStore(path, {"kind": "dataset"})
    for i in range(18):
        a.edit(f"U01-{i:03d}", status="rejected")
        b.edit(f"U02-{i:03d}", label="tx+")
    doc = json.loads(path.read_text())
    assert len(doc["clips"]) == 36
    assert a.undo() == "U01-017" and b.undo() == "U02-017"  # each session undoes its own last edit
    b.refresh()
    assert b.entry("U01-016")["status"] == "rejected" and b.entry("U01-017")["status"] == "pending"
    a.edit("U03-000", status="accepted")
    b.edit("U03-000", note="seen by b")
    with pytest.raises(DataError, match="edited by another session"):
        a.undo()
    assert AnnotationStore(path, {}).entry("U03-000") == {"status": "accepted", "start_s": None, "end_s": None,
                                                          "label": None, "note": "seen by b"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["annotations.json"]
