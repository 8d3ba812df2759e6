"""Motion cloning: the Procrustes fit recovers a known gain and (mirrored) frame; stepper == predict."""

import importlib.util
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.model import MotionCloning
from cchp.model.motion_cloning import causal_mean, procrustes
from cchp.core.errors import DataError

_spec = importlib.util.spec_from_file_location("h6_toy_clips_b", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.booleans(), st.floats(0.1, 5.0))
def test_procrustes_recovers_gain_and_frame(seed, mirror, gain):
    rng = np.random.default_rng(seed)
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if (np.linalg.det(q) < 0) != mirror:
        q[:, 0] *= -1
    hand = rng.normal(size=(50, 3))
    q_fit, g_fit = procrustes(hand, gain * hand @ q.T)
    np.testing.assert_allclose(q_fit, q, atol=1e-8)
    assert g_fit == pytest.approx(gain, rel=1e-8)


def test_causal_mean():
    a = np.arange(10.0)[:, None]
    np.testing.assert_allclose(causal_mean(a, 3)[:, 0], [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8])


def test_fit_on_one_user_matches_its_mapping_and_stepper_agrees():
    clips = [c for c in toy.make_clips(n_users=1, clips_per_user=8, n=40)]
    mc = MotionCloning.fit(clips, window=5)
    rmse = np.sqrt(np.mean([(mc.predict(c.x) - c.y) ** 2 for c in clips]))
    unfitted = np.sqrt(np.mean([(MotionCloning().predict(c.x) - c.y) ** 2 for c in clips]))
    assert rmse < 0.6 * unfitted
    st = mc.stepper()
    x = clips[0].x
    np.testing.assert_allclose(np.stack([st.step(f) for f in x]), mc.predict(x), atol=1e-5)
    assert not mc.uses_context and mc.name == "mc"


def test_fit_needs_clips():
    with pytest.raises(DataError):
        MotionCloning.fit([])


def test_mc_checkpoint_reloads_and_refuses_other_features(tmp_path):
    import torch

    from cchp.checkpoint import load_model, read, save

    clips = toy.make_clips(n_users=1, clips_per_user=4, n=30)
    mc = MotionCloning.fit(clips)
    save(tmp_path / "mc.pt", mc)
    np.testing.assert_array_equal(load_model(tmp_path / "mc.pt").predict(clips[0].x), mc.predict(clips[0].x))
    from cchp.checkpoint.file import content_hash

    doc = read(tmp_path / "mc.pt")
    doc["feature_version"] = "hand-v1"  # as a checkpoint trained on the older feature set would say
    doc["content_sha256"] = content_hash(doc)
    torch.save(doc, tmp_path / "old.pt")
    with pytest.raises(DataError, match="hand-v1.*retrain"):
        load_model(tmp_path / "old.pt")
