"""The bundled sample (datasets/sample) is what its README says."""

from __future__ import annotations

from pathlib import Path

from annotate.dataset import ClipDataset
from collect import open_recording

SAMPLE = Path(__file__).resolve().parents[2] / "datasets" / "sample"


def test_sample_is_small_readable_and_its_clips_name_their_recordings():
    files = [p for p in SAMPLE.rglob("*") if p.is_file()]
    assert sum(p.stat().st_size for p in files) < 5 * 2**20
    ds = ClipDataset(SAMPLE / "clips")
    assert ds.user_ids() == ["U01", "U02", "U03"] and len(ds) == 9
    hashes = {}
    for user in ds.user_ids():
        rec = open_recording(SAMPLE / "recordings" / f"{user}.mcap")
        rec.verify()
        assert rec.metadata["session"]["synthetic"] == "true"
        hashes[user] = rec.content_hash()
    for clip in ds.clips():
        assert clip.source["recording"] == hashes[clip.user]
    assert [ds.users[u]["consistent"] for u in ds.user_ids()] == [True, True, False]
