"""Trainer: p_TF schedule, resume == uninterrupted run, baselines train, early stopping, config errors."""

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.checkpoint import load_model, read
from cchp.core.errors import DataError
from cchp.data.split import load_split_data
from cchp.training import ContextSampler, SamplerConfig, TrainConfig, train

_spec = importlib.util.spec_from_file_location("h6_toy_clips_t", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=8, d_z=4, f_hand=(8, 8), f_phi=(8,), f_y=(8,), key_dim=4)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    torch.set_num_threads(1)
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toyt"), n_users=3, clips_per_user=8, n=12)
    return load_split_data(root, "toy")


def test_teacher_forcing_schedule():
    c = TrainConfig(p_tf_start=0.9, p_tf_hold_steps=600, p_tf_end=0.0, p_tf_decay_steps=600)
    assert c.p_tf(0) == c.p_tf(599) == 0.9
    assert c.p_tf(900) == pytest.approx(0.45) and c.p_tf(1200) == 0.0 and c.p_tf(5000) == 0.0
    const = TrainConfig(p_tf_start=0.5, p_tf_end=0.5)
    assert const.p_tf(0) == const.p_tf(10_000) == 0.5


def test_a_bad_config_is_a_data_error_and_cchp_train_words_it_as_a_usage_error(cli, tmp_path):
    with pytest.raises(DataError, match="a model is one of"):
        TrainConfig(model="gpt")
    with pytest.raises(DataError):
        SamplerConfig(p_match=1.5)
    with pytest.raises(DataError, match="model.ridge_dim is not a setting of lstm"):
        TrainConfig(model="lstm", model_overrides={"ridge_dim": 4})
    with pytest.raises(DataError, match="ridge_dim must be None or >= 1"):
        TrainConfig(model_overrides={"ridge_dim": -1})
    with pytest.raises(DataError, match="fixed by the model"):
        TrainConfig(model="ranp", model_overrides={"autoregressive": True})
    for flags, says in ((["--model", "gpt"], "a model is one of"), (["--p-match", "1.5"], "p_match must be in"),
                        (["--set", "model.autoregressive=true", "--model", "ranp"], "fixed by the model")):
        r = cli("train", str(tmp_path), "--split", "s", "-o", str(tmp_path / "m.pt"), *flags)
        assert r.code == 2 and len(r.err_lines) == 1 and says in r.err, r.err


_SAMPLER = {"batch_size", "context_clips", "p_match", "match_self", "remap_p", "noise_var"}


def _cfg(**kw):
    """A small run: sampler fields among ``kw`` go to its SamplerConfig."""
    base = dict(model="cchp", batch_size=4, context_clips=2, val_every=3, checkpoint_every=3, patience=50,
                model_overrides=TINY)
    kw = {**base, **kw}
    sampler = SamplerConfig(**{k: kw.pop(k) for k in list(kw) if k in _SAMPLER})
    return TrainConfig(**kw, sampler=sampler)


def test_resume_continues_exactly(data, tmp_path):
    full = train(data, _cfg(max_steps=6), tmp_path / "full.pt", show_progress=False)
    train(data, _cfg(max_steps=3), tmp_path / "part.pt", show_progress=False)
    resumed = train(data, _cfg(max_steps=6), tmp_path / "part.pt", resume=True, show_progress=False)
    assert resumed.steps == full.steps == 6
    a, b = read(tmp_path / "full.pt")["train_state"], read(tmp_path / "part.pt")["train_state"]
    for k, v in a["current"].items():
        torch.testing.assert_close(v, b["current"][k], rtol=0, atol=0)
    assert [h["val_mse"] for h in a["history"]] == [h["val_mse"] for h in b["history"]]


def test_resume_keeps_the_prior_weight_the_run_started_with(data, tmp_path):
    first = train(data, _cfg(max_steps=3), tmp_path / "m.pt", show_progress=False)
    assert first.model.config.ridge_ref_steps > 0
    # a run begun before round 8 saved no ridge_ref_steps (a version 1 file): resuming it must not start
    # weighing the prior anew
    doc = toy.as_v1(read(tmp_path / "m.pt"))
    doc["config"] = {k: v for k, v in doc["config"].items() if k != "ridge_ref_steps"}
    torch.save(doc, tmp_path / "m.pt")
    resumed = train(data, _cfg(max_steps=4), tmp_path / "m.pt", resume=True, show_progress=False)
    assert resumed.steps == 4 and resumed.model.config.ridge_ref_steps is None
    assert load_model(tmp_path / "m.pt").config.ridge_ref_steps is None


def test_resume_refuses_another_model(data, tmp_path):
    train(data, _cfg(max_steps=3), tmp_path / "m.pt", show_progress=False)
    with pytest.raises(DataError, match="cannot resume"):
        train(data, TrainConfig(model="lstm", max_steps=3, model_overrides=dict(hidden=8, head=(4,))),
              tmp_path / "m.pt", resume=True, show_progress=False)
    with pytest.raises(DataError, match="same settings"):
        train(data, _cfg(max_steps=4, model_overrides={**TINY, "d_z": 3}), tmp_path / "m.pt", resume=True,
              show_progress=False)


def test_early_stopping_keeps_the_best(data, tmp_path):
    cfg = _cfg(max_steps=200, val_every=1, patience=2, lr=0.5, p_tf_hold_steps=5, p_tf_decay_steps=5)
    res = train(data, cfg, tmp_path / "es.pt", show_progress=False)
    assert res.stopped == "early_stop" and cfg.schedule_end() + 2 <= res.steps < 200
    assert res.best_val == min(h["val_mse"] for h in res.history)


def test_no_early_stop_while_teacher_forcing_falls(data, tmp_path):
    cfg = _cfg(max_steps=30, val_every=1, patience=1, lr=0.5, p_tf_start=0.9, p_tf_hold_steps=20, p_tf_decay_steps=10)
    assert cfg.schedule_end() == 30 and _cfg(p_tf_start=0.9, p_tf_end=0.9, p_tf_hold_steps=20).schedule_end() == 0
    assert _cfg().schedule_end() == 0  # the default: p_TF 0 throughout, nothing to wait for
    assert TrainConfig(model="ranp").schedule_end() == 0
    res = train(data, cfg, tmp_path / "tf.pt", show_progress=False)
    assert res.stopped == "max_steps" and res.steps == 30


def test_lstm_and_mc_train_and_reload(data, tmp_path):
    r = train(data, _cfg(model="lstm", max_steps=4, val_every=2, model_overrides=dict(hidden=8, head=(4,))),
              tmp_path / "l.pt", show_progress=False)
    x = data.test_out[0].x
    np.testing.assert_array_equal(r.model.predict(x), load_model(tmp_path / "l.pt").predict(x))
    st = r.model.stepper()
    np.testing.assert_allclose(np.stack([st.step(f) for f in x]), r.model.predict(x), atol=1e-5)
    mc = train(data, TrainConfig(model="mc"), tmp_path / "mc.pt", show_progress=False).model
    np.testing.assert_allclose(load_model(tmp_path / "mc.pt").predict(x), mc.predict(x))


def test_remap_is_one_signed_permutation_per_user_and_block():
    from cchp.features.clips import random_remap

    rng = np.random.default_rng(0)
    for _ in range(20):
        a = random_remap(rng)
        assert a.shape == (6, 6) and np.all(a[:3, 3:] == 0) and np.all(a[3:, :3] == 0)
        np.testing.assert_array_equal(np.abs(a).sum(0), 1.0)
        np.testing.assert_array_equal(np.abs(a).sum(1), 1.0)
        np.testing.assert_allclose(a @ a.T, np.eye(6))


def test_orthogonal_remaps_mix_translation_and_rotation():
    """``orthogonal`` draws Haar-random 6 x 6 orthogonal maps (E[a_ij^2] = 1/6, zero mean), which couple the
    translation and rotation blocks; ``axes`` (the default) is the draw ``random_remap`` makes without a
    kind, from the same generator state."""
    from cchp.features.clips import random_remap

    rng = np.random.default_rng(1)
    maps = np.stack([random_remap(rng, "orthogonal") for _ in range(4000)])
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", maps, maps), np.broadcast_to(np.eye(6), maps.shape),
                               atol=1e-12)
    np.testing.assert_allclose((maps ** 2).mean(0), 1 / 6, atol=0.02)
    np.testing.assert_allclose(maps.mean(0), 0.0, atol=0.03)
    assert np.abs(maps[:, :3, 3:]).mean() > 0.25  # translation read from rotation, and back
    assert {round(d) for d in np.linalg.det(maps)} == {-1, 1}
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    np.testing.assert_array_equal(random_remap(a), random_remap(b, "axes"))
    for gone in ("shuffle", "mixed"):
        with pytest.raises(DataError, match="remap kind"):
            random_remap(rng, gone)
    with pytest.raises(DataError, match="remap_kind"):
        SamplerConfig(remap_kind="shuffle")


def test_remapped_batch_maps_targets_and_context_alike(data):
    from cchp.features.clips import Normaliser, make_batch, random_remap

    norm = Normaliser.fit(data.train)
    users = sorted({c.user for c in data.train})
    targets = [next(c for c in data.train if c.user == u) for u in users]
    contexts = [[c for c in data.train if c.user == t.user and c.id != t.id][:2] for t in targets]
    remap = random_remap(np.random.default_rng(3))
    a = make_batch(targets, contexts, norm)
    b = make_batch(targets, contexts, norm, remaps={users[0]: remap})
    torch.testing.assert_close(a["feat"], b["feat"])
    torch.testing.assert_close(a["pool_feat"], b["pool_feat"])
    np.testing.assert_allclose(b["y"][0].numpy(), a["y"][0].numpy() @ remap.T, atol=1e-6)
    torch.testing.assert_close(a["y"][1:], b["y"][1:])
    for p in a["ctx_index"][0].tolist():
        np.testing.assert_allclose(b["pool_y"][p].numpy(), a["pool_y"][p].numpy() @ remap.T, atol=1e-6)
    for p in a["ctx_index"][1:].flatten().tolist():
        if p >= 0:
            torch.testing.assert_close(a["pool_y"][p], b["pool_y"][p])
    # the sampler draws the same clips whatever remap_p is, and remaps keep each block's speed
    plain = ContextSampler(data.train, data.train, norm, SamplerConfig(batch_size=6, context_clips=2, remap_p=0.0),
                           seed=4)
    mapped = ContextSampler(data.train, data.train, norm, SamplerConfig(batch_size=6, context_clips=2, remap_p=1.0),
                            seed=4)
    a, b = plain.batch(noise=False), mapped.batch(noise=False)
    torch.testing.assert_close(a["feat"], b["feat"])
    assert not torch.allclose(a["y"], b["y"])
    for blk in (slice(0, 3), slice(3, 6)):
        torch.testing.assert_close(a["y"][..., blk].norm(dim=-1), b["y"][..., blk].norm(dim=-1))
    with pytest.raises(DataError, match="remap_p"):
        SamplerConfig(remap_p=1.5)
    # an orthogonal remap keeps each step's whole twist norm (normalised units), not each block's
    dense = ContextSampler(data.train, data.train, norm, SamplerConfig(batch_size=6, context_clips=2, remap_p=1.0,
                                                                       remap_kind="orthogonal"), seed=4)
    c = dense.batch(noise=False)
    torch.testing.assert_close(a["feat"], c["feat"])
    torch.testing.assert_close(a["y"].norm(dim=-1), c["y"].norm(dim=-1))
    assert not torch.allclose(a["y"][..., :3].norm(dim=-1), c["y"][..., :3].norm(dim=-1))
    with pytest.raises(DataError, match="remap_p"):
        _cfg(remap_p=-0.1)


def test_noisy_perturbation_is_rigid_about_the_wrist(data):
    from cchp.features.clips import hand_noise

    x = data.train[0].x
    xn = hand_noise(x, 0.0, 0.025, np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(xn - xn[:, :1], axis=-1), np.linalg.norm(x - x[:, :1], axis=-1),
                               atol=1e-5)


def test_a_removed_setting_reads_when_off_and_is_refused_when_on():
    on = {"sampler": {"hand_jitter": 0.5}}
    assert TrainConfig.from_dict({"sampler": {"hand_jitter": 0.0, "p_match": 0.3}}).sampler.p_match == 0.3
    with pytest.raises(DataError, match="hand_jitter=0.5 is a setting this toolkit no longer has"):
        TrainConfig.from_dict(on)
    with pytest.raises(TypeError):
        SamplerConfig(hand_jitter=0.5)


def test_remap_trains_context_models_only(data, tmp_path):
    res = train(data, _cfg(max_steps=3, remap_p=1.0), tmp_path / "c.pt", show_progress=False)
    assert read(tmp_path / "c.pt")["meta"]["train"]["sampler"]["remap_p"] == 1.0 and res.steps == 3
    lstm = train(data, _cfg(model="lstm", max_steps=3, remap_p=1.0, model_overrides={"hidden": 8}),
                 tmp_path / "l.pt", show_progress=False)
    assert lstm.steps == 3


def test_match_share_tells_when_p_match_cannot_act(data, capsys, tmp_path):
    from cchp.features.clips import ClipArrays, Normaliser

    norm = Normaliser.fit(data.train)
    x, y = data.train[0].x, data.train[0].y
    once = [ClipArrays(f"a{i}", "U1", f"m{i}", x, y) for i in range(4)]
    twice = once + [ClipArrays("b0", "U1", "m0", x, y)]
    assert ContextSampler(once, once, norm, SamplerConfig()).match_share() == 0.0
    assert ContextSampler(twice, twice, norm, SamplerConfig()).match_share() == pytest.approx(2 / 5)
    labels = {(c.user, c.label) for c in data.train}
    share = ContextSampler(data.train, data.train, norm, SamplerConfig()).match_share()
    assert (share == 0.0) == (len(labels) == len(data.train))
    train(data, _cfg(model="ranp", max_steps=1, match_self=False), None)
    warned = "p_M" in capsys.readouterr().err
    assert warned == (share == 0.0)


def test_match_self_puts_the_target_in_its_context_only_when_no_twin_exists(data):
    from cchp.features.clips import ClipArrays, Normaliser

    norm = Normaliser.fit(data.train)
    x, y = data.train[0].x, data.train[0].y
    once = [ClipArrays(f"a{i}", "U1", f"m{i}", x, y) for i in range(8)]
    twin = ClipArrays("b0", "U1", "m0", x, y)

    def contexts(clips, **cfg):
        s = ContextSampler(clips, clips, norm, SamplerConfig(context_clips=3, **{"match_self": False, **cfg}), seed=1)
        return list(zip(clips, s._contexts(clips, "U1")))

    for t, ctx in contexts(once, p_match=1.0):  # the paper's sampler: no twin, no match
        assert all(c.label != t.label for c in ctx)
    for t, ctx in contexts(once, p_match=1.0, match_self=True):
        assert ctx[0] is t and all(c.label != t.label for c in ctx[1:]) and len(ctx) == 3
    for t, ctx in contexts(once, p_match=0.0, match_self=True):
        assert t not in ctx
    for t, ctx in contexts(once + [twin], p_match=1.0, match_self=True):
        if t.label == "m0":  # a real twin exists: it, not the target, is the match
            assert ctx[0] is not t and ctx[0].label == "m0"


def test_match_self_reaches_training_and_silences_the_warning(data, capsys, tmp_path):
    from cchp import checkpoint

    res = train(data, _cfg(max_steps=1, match_self=True), tmp_path / "m.pt")
    assert res.steps == 1 and "p_M" not in capsys.readouterr().err
    assert checkpoint.read(tmp_path / "m.pt")["meta"]["train"]["sampler"]["match_self"] is True


# fine-tuning (--init) ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """Another toy data set (other users, other scales): the data a fine-tuning adapts to."""
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toyo"), n_users=3, clips_per_user=8, n=12, seed=5)
    return load_split_data(root, "toy")


def test_a_fine_tuning_starts_from_the_checkpoints_weights_and_normaliser(data, other, tmp_path):
    base = train(data, _cfg(max_steps=3), tmp_path / "base.pt", show_progress=False)
    tuned = train(other, _cfg(max_steps=3, lr=1e-12), tmp_path / "tuned.pt", show_progress=False,
                  init=tmp_path / "base.pt")
    fresh = train(other, _cfg(max_steps=3, lr=1e-12), tmp_path / "fresh.pt", show_progress=False)
    start = base.model.net.state_dict()
    for k, v in tuned.model.net.state_dict().items():  # a vanishing rate: still the weights it started from
        torch.testing.assert_close(v, start[k], rtol=1e-6, atol=1e-9, msg=k)
    assert not all(torch.equal(v, start[k]) for k, v in fresh.model.net.state_dict().items())
    assert np.array_equal(tuned.model.norm.feat_mean, base.model.norm.feat_mean)
    assert not np.array_equal(fresh.model.norm.feat_mean, base.model.norm.feat_mean)
    init = read(tmp_path / "tuned.pt")["meta"]["init"]
    assert init["file"] == str(tmp_path / "base.pt") and init["file_sha256"].startswith("sha256:")


def test_a_fine_tuning_refuses_a_checkpoint_it_cannot_start_from(data, tmp_path):
    train(data, _cfg(max_steps=3), tmp_path / "base.pt", show_progress=False)
    lstm = TrainConfig(model="lstm", max_steps=3, model_overrides=dict(hidden=8, head=(4,)))
    with pytest.raises(DataError, match="cannot start a lstm training"):
        train(data, lstm, tmp_path / "l.pt", show_progress=False, init=tmp_path / "base.pt")
    with pytest.raises(DataError, match="other model settings than this run: d_z 3 \\(it has 4\\)"):
        train(data, _cfg(max_steps=3, model_overrides={**TINY, "d_z": 3}), tmp_path / "d.pt", show_progress=False,
              init=tmp_path / "base.pt")
    with pytest.raises(DataError, match="fitted in closed form"):
        train(data, TrainConfig(model="mc"), tmp_path / "mc.pt", show_progress=False, init=tmp_path / "base.pt")
    with pytest.raises(DataError, match="resumed run"):
        train(data, _cfg(max_steps=4), tmp_path / "base.pt", resume=True, show_progress=False,
              init=tmp_path / "base.pt")


def test_cchp_train_init_default_fine_tunes_the_released_model(cli, tmp_path):
    """--init default starts from the released CCHP; --init with --resume is a usage error."""
    root, _ = toy.make_dataset(tmp_path / "toy", n_users=3, clips_per_user=8, n=12)
    r = cli("train", root, "--split", "toy", "--init", "default", "--steps", "1", "--batch-size", "4",
            "--set", "context_clips=2", "-o", tmp_path / "m.pt", "--json", timeout=300)
    assert r.code == 0, r.err
    meta = read(tmp_path / "m.pt")["meta"]
    assert meta["init"]["row"] == "cchp" and meta["init"]["file"].endswith(".pt")
    r = cli("train", root, "--split", "toy", "--init", "default", "--resume", "-o", tmp_path / "m.pt")
    assert r.code == 2 and len(r.err_lines) == 1 and "--init" in r.err
