"""Checkpoints carry a content hash of their weights and settings, checked on every load."""

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.checkpoint import load_model, save
from cchp.core.errors import DataError
from cchp.model import CCHP, MotionCloning

_spec = importlib.util.spec_from_file_location("integrity_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)


def _flip_a_weight_byte(path: pathlib.Path, model) -> None:
    """Flip one byte in the middle of the largest weight tensor's stored bytes (a bit rot, a bad copy)."""
    name, t = max(model.net.state_dict().items(), key=lambda kv: kv[1].numel())
    raw = bytearray(path.read_bytes())
    at = raw.find(t.detach().contiguous().numpy().tobytes())
    assert at >= 0, f"the bytes of {name} are not stored as they are"
    raw[at + t.numel() * t.element_size() // 2] ^= 0x40
    path.write_bytes(bytes(raw))


def test_a_flipped_weight_byte_is_refused_in_one_line(tmp_path, cli):
    model = toy.random_net_model(CCHP, seed=1)
    path = save(tmp_path / "m.pt", model)
    load_model(path)  # intact: loads
    _flip_a_weight_byte(path, model)
    assert torch.load(path, weights_only=True)["format"] == "cchp.checkpoint"  # torch alone would take it
    with pytest.raises(DataError, match="is damaged"):
        load_model(path)
    before = path.read_bytes()
    r = cli("run", "--checkpoint", path, tmp_path / "none.mcap")
    assert r.code == 1 and len(r.err_lines) == 1 and "is damaged" in r.err and path.read_bytes() == before


def test_changed_settings_are_refused_and_motion_cloning_is_hashed_too(tmp_path):
    clips = toy.make_clips(n_users=1, clips_per_user=4, n=30)
    path = save(tmp_path / "mc.pt", MotionCloning.fit(clips))
    doc = torch.load(path, weights_only=True)
    doc["rate_hz"] = 15.0
    torch.save(doc, path)
    with pytest.raises(DataError, match="is damaged"):
        load_model(path)


def test_saving_and_loading_gives_identical_outputs(tmp_path):
    model = toy.random_net_model(CCHP, seed=2)
    back = load_model(save(tmp_path / "m.pt", model))
    rng = np.random.default_rng(0)
    ctx, x = toy.random_context(rng), toy.walk(rng, 25)
    np.testing.assert_array_equal(model.predict(x, ctx), back.predict(x, ctx))


def test_a_hash_key_changed_or_dropped_is_refused_in_one_line(tmp_path, cli):
    """Two flipped bytes: one in the weights, one in the name of the hash's key (which then reads as missing)."""
    model = toy.random_net_model(CCHP, seed=3)
    path = save(tmp_path / "m.pt", model)
    _flip_a_weight_byte(path, model)
    raw = bytearray(path.read_bytes())
    at = raw.find(b"content_sha256")
    assert at >= 0 and raw.find(b"content_sha256", at + 1) < 0
    raw[at + len("content_sha25")] ^= 0x01  # content_sha256 -> content_sha257
    path.write_bytes(bytes(raw))
    doc = torch.load(path, weights_only=True)
    assert "content_sha256" not in doc and "content_sha257" in doc  # torch alone would take it
    before = path.read_bytes()
    r = cli("run", "--checkpoint", path, tmp_path / "none.mcap")
    assert r.code == 1 and len(r.err_lines) == 1 and "is damaged: it holds keys no version 4 checkpoint has" in r.err
    assert path.read_bytes() == before
    del doc["content_sha257"]  # the key dropped altogether
    torch.save(doc, path)
    with pytest.raises(DataError, match="a version 4 checkpoint carries a content hash and this one has none"):
        load_model(path)


#: two files of the first release (18 December 2026, checkpoint version 2), kept after release v2 replaced it
V1_FILES = pathlib.Path(__file__).resolve().parents[1] / "data" / "release-v1"
V1_RECORD = pathlib.Path(__file__).resolve().parents[2] / "notes" / "releases" / "v1-release.json"


def test_the_first_release_s_version_2_checkpoints_still_load():
    import hashlib
    import json

    from cchp.checkpoint.file import read
    from cchp.checkpoint.release import resolve

    record = json.loads(V1_RECORD.read_text())["models"]
    for row in ("cchp", "mc"):
        path = V1_FILES / f"{row}.pt"
        assert "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest() == record[row]["file_sha256"]
        doc = torch.load(path, weights_only=True)
        assert doc["version"] == 2 and doc["content_sha256"] == record[row]["content_sha256"]
        assert read(path)["version"] == 4  # migrated on read, the file untouched
        assert load_model(path).name == row
    for name in ("cchp-default", "ranp-default", "lstm-default", "mc-default"):  # today's release
        assert torch.load(resolve(name), weights_only=True)["version"] == 4
        load_model(name)


def test_a_version_2_key_renamed_is_refused(tmp_path):
    doc = torch.load(V1_FILES / "mc.pt", weights_only=True)
    doc["content_sha2v6"] = doc.pop("content_sha256")
    torch.save(doc, tmp_path / "mc.pt")
    with pytest.raises(DataError, match="is damaged: it holds keys no version 2 checkpoint has"):
        load_model(tmp_path / "mc.pt")
