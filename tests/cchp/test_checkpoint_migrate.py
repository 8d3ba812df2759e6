"""Checkpoint version 3 and the migrations from versions 1 and 2: an old file, written in its layout by hand, loads
to the very model (weights, config, outputs) the same weights give through the current version."""

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.checkpoint import VERSION, load_model, migrate, read, save
from cchp.core.errors import DataError
from cchp.features.hand import FEATURE_VERSION
from cchp.model import CCHP, RANP, CCHPConfig, LSTMConfig, LSTMTwistModel, MotionCloning
from cchp.training import SamplerConfig, TrainConfig, infer_row

_spec = importlib.util.spec_from_file_location("migrate_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

V1_TRAIN = {"model": "cchp", "lr": 5e-4, "batch_size": 32, "max_steps": 1500, "max_minutes": None, "p_tf_start": 0.5,
            "p_tf_hold_steps": 600, "p_tf_end": 0.5, "p_tf_decay_steps": 300, "p_match": 0.5, "match_self": True,
            "context_clips": 6, "noise_var": 1e-6, "remap_p": 0.5, "val_fraction": 0.1, "val_every": 50,
            "patience": 8, "checkpoint_every": 50, "grad_clip": 10.0, "seed": 0, "threads": None,
            "model_overrides": {"hidden": 16}}


def write_v1(path, model, config: dict | None = None, train: dict | None = None) -> None:
    """A checkpoint as the code before the registry wrote it (cchp.checkpoint.migrations's docstring)."""
    meta = {"dataset": {"manifest": "sha256:0", "split": "sha256:1", "split_name": "toy"}, "train": train or V1_TRAIN}
    doc = {"format": "cchp.checkpoint", "version": 1, "model": model.name, "rate_hz": float(model.rate_hz),
           "meta": meta, "train_state": None, "state_dict": None, "mc": None, "config": None, "normaliser": None}
    if model.name == "mc":
        doc["mc"] = model.params.to_dict()
        doc["feature_version"] = FEATURE_VERSION
    else:
        doc["config"] = config if config is not None else model.config.to_dict()
        doc["normaliser"] = {**model.norm.to_dict(), "feature_version": FEATURE_VERSION}
        doc["state_dict"] = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    torch.save(doc, path)


def _models():
    clips = toy.make_clips(n_users=1, clips_per_user=4, n=30)
    torch.manual_seed(3)
    lstm = LSTMTwistModel.fresh(LSTMConfig(hidden=8, head=(4,)), toy.random_net_model(CCHP).norm)
    return {"cchp": toy.random_net_model(CCHP, seed=1), "ranp": toy.random_net_model(RANP, seed=2,
                                                                                      autoregressive=False),
            "lstm": lstm, "mc": MotionCloning.fit(clips)}


@pytest.mark.parametrize("name", ["cchp", "ranp", "lstm", "mc"])
def test_a_v1_checkpoint_loads_to_the_same_model_as_v2(name, tmp_path):
    model = _models()[name]
    write_v1(tmp_path / "v1.pt", model)
    save(tmp_path / "v2.pt", model)
    old, new = load_model(tmp_path / "v1.pt"), load_model(tmp_path / "v2.pt")
    assert old.name == new.name == name and type(old) is type(new)
    rng = np.random.default_rng(0)
    ctx, x = toy.random_context(rng), toy.walk(rng, 25)
    context = ctx if model.uses_context else None
    np.testing.assert_array_equal(old.predict(x, context), new.predict(x, context))
    np.testing.assert_array_equal(old.predict(x, context), model.predict(x, context))
    if name != "mc":
        assert old.config == new.config == model.config
        for k, v in model.net.state_dict().items():
            assert torch.equal(old.net.state_dict()[k], v)
        np.testing.assert_array_equal(old.norm.feat_std, model.norm.feat_std)
    doc = read(tmp_path / "v1.pt")
    assert doc["version"] == VERSION == 4 and doc["row"] is None and doc["feature_version"] == FEATURE_VERSION
    assert doc["meta"]["train"]["model"] == {"name": "cchp", "hidden": 16}
    assert doc["meta"]["train"]["sampler"]["p_match"] == 0.5 and doc["meta"]["train"]["train"]["lr"] == 5e-4


@pytest.mark.parametrize("missing, off", [
    (("ridge_dim", "ridge_in", "ridge_taps", "ridge_stride", "ridge_lambda", "ridge_prior", "ridge_residual",
      "ridge_ref_steps"), dict(ridge_dim=None, ridge_prior=False, ridge_residual=False)),  # before the read-out
    (("ridge_prior", "ridge_residual", "ridge_ref_steps"), dict(ridge_prior=False, ridge_residual=False)),
    (("ridge_ref_steps",), {}),  # the prior's weight the same against any context
])
def test_a_v1_config_without_the_later_fields_has_them_off(missing, off, tmp_path):
    model = toy.random_net_model(CCHP, seed=4, ridge_ref_steps=None, **off)
    v1_config = {k: v for k, v in model.config.to_dict().items() if k not in missing}
    write_v1(tmp_path / "v1.pt", model, config=v1_config)
    old = load_model(tmp_path / "v1.pt")
    assert old.config == model.config and old.config.ridge_ref_steps is None
    assert (old.net.ridge is None) == ("ridge_dim" in missing)
    x = toy.walk(np.random.default_rng(1), 20)
    ctx = toy.random_context(np.random.default_rng(2))
    np.testing.assert_array_equal(old.predict(x, ctx), model.predict(x, ctx))


def test_a_v1_checkpoint_names_its_row_from_its_settings(tmp_path):
    model = toy.random_net_model(CCHP, seed=5)
    write_v1(tmp_path / "v1.pt", model)  # V1_TRAIN: a constant p_TF of 0.5
    doc = read(tmp_path / "v1.pt")
    assert infer_row(doc["model"], doc["meta"]["train"]) == "cchp_tf0.5"
    write_v1(tmp_path / "plain.pt", model, train={**V1_TRAIN, "p_tf_start": 0.9, "p_tf_end": 0.0})
    assert infer_row("cchp", read(tmp_path / "plain.pt")["meta"]["train"]) == "cchp"
    assert infer_row("cchp", TrainConfig(sampler=SamplerConfig(p_match=0.1)).to_dict()) == "cchp_pm0.1"


def test_unknown_versions_and_other_feature_sets_are_refused(tmp_path):
    model = toy.random_net_model(CCHP, seed=6)
    save(tmp_path / "m.pt", model)
    doc = read(tmp_path / "m.pt")
    for version in (0, 5, "2"):
        torch.save({**doc, "version": version}, tmp_path / "bad.pt")
        with pytest.raises(DataError, match="unsupported checkpoint version"):
            read(tmp_path / "bad.pt")
    write_v1(tmp_path / "v1.pt", model)
    old = torch.load(tmp_path / "v1.pt", weights_only=True)
    old["normaliser"]["feature_version"] = "hand-v1"
    torch.save(old, tmp_path / "v1.pt")
    with pytest.raises(DataError, match="hand-v1.*retrain"):
        load_model(tmp_path / "v1.pt")
    with pytest.raises(DataError, match="inconsistent"):
        migrate({**old, "state_dict": None, "normaliser": None}, VERSION)


def test_v2_records_the_row_and_the_recipe_settings(tmp_path):
    model = CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4))
    save(tmp_path / "m.pt", model, row="cchp_pm1.0")
    doc = read(tmp_path / "m.pt")
    assert doc["row"] == "cchp_pm1.0" and doc["model"] == "cchp" and "state_dict" not in doc
    assert set(doc["config"]) == set(CCHPConfig().to_dict())  # complete: every field
    assert torch.load(tmp_path / "m.pt", weights_only=True)["version"] == 4


@pytest.mark.parametrize("make, over", [(CCHP, {}), (RANP, dict(autoregressive=False))])
@pytest.mark.parametrize("version", [2, 3])
def test_a_v2_or_v3_checkpoint_loads_unchanged(make, over, version, tmp_path):
    from cchp.checkpoint.file import content_hash

    model = toy.random_net_model(make, seed=7, **over)
    save(tmp_path / "m.pt", model)
    doc = torch.load(tmp_path / "m.pt", weights_only=True)
    if version == 3:  # version 3 wrote ridge_fixed, None unless set
        doc["config"] = {**doc["config"], "ridge_fixed": None}
    doc["version"] = version
    doc["content_sha256"] = content_hash(doc)
    torch.save(doc, tmp_path / "old.pt")
    old = load_model(tmp_path / "old.pt")
    assert old.config == model.config and read(tmp_path / "old.pt")["version"] == 4
    rng = np.random.default_rng(3)
    ctx, x = toy.random_context(rng), toy.walk(rng, 20)
    np.testing.assert_array_equal(old.predict(x, ctx), model.predict(x, ctx))


def test_a_v3_checkpoint_trained_with_fixed_ridge_features_is_refused_in_one_line(tmp_path, cli):
    from cchp.checkpoint.file import content_hash

    save(tmp_path / "m.pt", toy.random_net_model(CCHP, seed=8))
    doc = torch.load(tmp_path / "m.pt", weights_only=True)
    doc["config"] = {**doc["config"], "ridge_fixed": 128}
    doc["version"] = 3
    doc["content_sha256"] = content_hash(doc)
    torch.save(doc, tmp_path / "fixed.pt")
    with pytest.raises(DataError, match="ridge_fixed=128.*retrain"):
        load_model(tmp_path / "fixed.pt")
    before = (tmp_path / "fixed.pt").read_bytes()
    r = cli("eval", str(tmp_path), "--split", "none", "--checkpoint", str(tmp_path / "fixed.pt"))
    assert r.code == 1 and len(r.err_lines) == 1 and "ridge_fixed" in r.err
    assert (tmp_path / "fixed.pt").read_bytes() == before
