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
