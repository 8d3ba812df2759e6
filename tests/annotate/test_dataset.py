"""The clip data set folder: round trip, plain-numpy readability, bad input."""

import json

import numpy as np
import pytest

from annotate.dataset import Clip, ClipDataset, Split, write_dataset
from cchp.core.errors import DataError


def _clip(i, user="U01", n=10):
    rng = np.random.default_rng(i)
    x = rng.normal(size=(n, 21, 3)).astype(np.float32)
    x[0, 3] = np.nan
    return Clip(f"{user}-{i:03d}", user, "tx+", 1, x, np.ones((n, 21)), rng.normal(size=(n, 6)),
                np.arange(n) / 30.0, source={"recording": "sha256:00", "t0_ns": 5})


def test_roundtrip_and_plain_numpy(tmp_path):
    clips = [_clip(i) for i in range(3)] + [_clip(9, "U02", n=4)]
    write_dataset(tmp_path, clips, users={"U01": {"style": "mimic"}})
    ds = ClipDataset(tmp_path)
    assert ds.user_ids() == ["U01", "U02"] and len(ds) == 4
    back = ds.clip("U01-001")
    np.testing.assert_array_equal(back.x, clips[1].x)
    assert back.source["t0_ns"] == 5 and ds.users["U01"] == {"style": "mimic"}
    m = json.loads((tmp_path / "manifest.json").read_text())
    arr = np.load(tmp_path / m["clips"][0]["file"])
    assert arr["U01-000.x"].shape == (10, 21, 3) and arr["U01-000.y"].dtype == np.float32


def test_bad_clips_rejected():
    with pytest.raises(DataError, match="shape"):
        Clip("a", "U", "tx+", 1, np.zeros((5, 20, 3)), np.zeros((5, 21)), np.zeros((5, 6)), np.arange(5.0))
    with pytest.raises(DataError, match="empty"):
        Clip("a", "U", "tx+", 1, np.zeros((0, 21, 3)), np.zeros((0, 21)), np.zeros((0, 6)), np.zeros(0))
    with pytest.raises(DataError, match="increase"):
        Clip("a", "U", "tx+", 1, np.zeros((3, 21, 3)), np.zeros((3, 21)), np.zeros((3, 6)), np.array([0, 1, 1.0]))


def test_duplicate_ids_rejected(tmp_path):
    with pytest.raises(DataError, match="duplicate"):
        write_dataset(tmp_path, [_clip(1), _clip(1)])


def test_not_a_dataset(tmp_path):
    with pytest.raises(DataError, match="no manifest"):
        ClipDataset(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(DataError):
        ClipDataset(tmp_path)


def test_split_roundtrip_and_unknown_ids(tmp_path):
    write_dataset(tmp_path, [_clip(i) for i in range(2)])
    ds = ClipDataset(tmp_path)
    s = Split("default", 0, ("U01",), (), ("U01-000",), ("U01-001",), ())
    ds.save_split(s)
    assert ds.load_split("default") == s
    ds.save_split(Split("bad", 0, ("U01",), (), ("nope",), (), ()))
    with pytest.raises(DataError, match="not in the data set"):
        ds.load_split("bad")
    with pytest.raises(DataError, match="no split"):
        ds.load_split("missing")
