"""derive with worker processes writes the data set that deriving one recording after another writes."""

from __future__ import annotations

import hashlib

import pytest

from annotate.derive import derive
from cchp.core.errors import DataError


def _files(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_workers_give_the_same_bytes_and_number_a_users_recordings_on(small_recording, recording_factory, tmp_path):
    paths = [small_recording.path, recording_factory("second.mcap", seed=4).path,
             recording_factory("third.mcap", seed=5).path]
    one = derive(paths, tmp_path / "one", processes=1)
    two = derive(paths, tmp_path / "two", processes=2)
    assert _files(tmp_path / "one") == _files(tmp_path / "two")
    assert [r["hash"] for r in one["recordings"]] == [r["hash"] for r in two["recordings"]]
    assert two["clips"] == 12


def test_a_bad_process_count_is_refused(small_recording, tmp_path):
    with pytest.raises(DataError, match="processes"):
        derive([small_recording.path], tmp_path / "ds", processes=0)
