"""The context ridge read-out of CCHP / RANP (cchp.model: ridge_features, ridge_solve, the two context paths)."""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.core.errors import DataError
from cchp.features.clips import Normaliser, make_batch
from cchp.data.split import load_split_data
from cchp.model import CCHPConfig, CCHPNet, context_batch
from cchp.model import decoder_step as step
_spec = importlib.util.spec_from_file_location("ridge_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8, ridge_dim=5, ridge_taps=3,
            ridge_stride=2)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    torch.set_num_threads(1)
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toy"), n_users=3, clips_per_user=8, n=20)
    return load_split_data(root, "toy")


def test_ridge_features_are_causal_and_reach_taps_times_stride():
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY))
    feat = torch.randn(2, 30, net.config.n_features)
    phi = net.ridge_features(feat)
    assert phi.shape == (2, 30, 5 + 1) and torch.all(phi[..., -1] == 1)
    later = feat.clone()
    later[:, 20:] += 5.0
    moved = net.ridge_features(later)
    assert torch.equal(phi[:, :20], moved[:, :20])  # the future never leaks in
    early = feat.clone()
    early[:, 14] += 5.0  # taps t, t - 2, t - 4: frames 14, 16 and 18 see it, no other
    seen = (net.ridge_features(early) != phi).any(-1).any(0)
    assert torch.nonzero(seen)[:, 0].tolist() == [14, 16, 18]


def test_ridge_solve_equals_numpy_ridge_regression():
    torch.manual_seed(1)
    net = CCHPNet(CCHPConfig(**TINY, ridge_lambda=0.3, ridge_prior=False)).double()
    feat, y = torch.randn(1, 40, net.config.n_features, dtype=torch.float64), torch.randn(1, 40, 6, dtype=torch.float64)
    mask = torch.ones(1, 40, dtype=torch.float64)
    mask[0, 35:] = 0.0
    gram, cross = net.ridge_moments(feat, y, mask)
    w = net.ridge_solve(gram, cross, mask.sum(1))[0].detach().numpy()
    phi = net.ridge_features(feat)[0, :35].detach().numpy()
    yy = y[0, :35].numpy()
    # min mean |y - phi W|^2 + lambda |W|^2 as a stacked least-squares problem
    lam = float(net.ridge_log_lambda.detach().exp())  # 0.3 up to its float32 log
    assert abs(lam - 0.3) < 1e-6
    a = np.vstack([phi / np.sqrt(35), np.sqrt(lam) * np.eye(phi.shape[1])])
    b = np.vstack([yy / np.sqrt(35), np.zeros((phi.shape[1], 6))])
    ref = np.linalg.lstsq(a, b, rcond=None)[0]
    np.testing.assert_allclose(w, ref, rtol=1e-8, atol=1e-10)


def test_ridge_with_a_prior_map_equals_numpy_ridge_towards_it():
    torch.manual_seed(4)
    net = CCHPNet(CCHPConfig(**TINY, ridge_lambda=0.7, ridge_prior=True)).double()
    with torch.no_grad():
        net.ridge_w0.normal_(0.0, 1.0)
    feat, y = torch.randn(1, 30, net.config.n_features, dtype=torch.float64), torch.randn(1, 30, 6, dtype=torch.float64)
    mask = torch.ones(1, 30, dtype=torch.float64)
    gram, cross = net.ridge_moments(feat, y, mask)
    w = net.ridge_solve(gram, cross, mask.sum(1))[0].detach().numpy()
    phi, yy = net.ridge_features(feat)[0].detach().numpy(), y[0].numpy()
    lam, w0 = float(net.ridge_log_lambda.detach().exp()), net.ridge_w0.detach().numpy()
    # min mean |y - phi W|^2 + lambda |W - W0|^2: rows sqrt(lambda) I against sqrt(lambda) W0
    a = np.vstack([phi / np.sqrt(30), np.sqrt(lam) * np.eye(phi.shape[1])])
    b = np.vstack([yy / np.sqrt(30), np.sqrt(lam) * w0])
    np.testing.assert_allclose(w, np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-8, atol=1e-10)
    huge = net.ridge_solve(gram * 0.0, cross * 0.0, mask.sum(1))[0].detach().numpy()
    np.testing.assert_allclose(huge, w0, atol=1e-12)  # an empty context gives the prior map


def test_ref_steps_make_the_prior_worth_a_fixed_number_of_steps():
    torch.manual_seed(6)
    cfg = dict(**TINY, ridge_lambda=0.7, ridge_prior=True)
    plain = CCHPNet(CCHPConfig(**cfg)).double()
    ref = CCHPNet(CCHPConfig(**cfg, ridge_ref_steps=30.0)).double()
    with torch.no_grad():
        plain.ridge_w0.normal_(0.0, 1.0)
    ref.load_state_dict(plain.state_dict())
    feat, y = torch.randn(2, 60, plain.config.n_features, dtype=torch.float64), torch.randn(2, 60, 6, dtype=torch.float64)
    mask = torch.ones(2, 60, dtype=torch.float64)
    mask[0, 30:] = 0.0  # context 0: 30 steps (= ridge_ref_steps), context 1: 60 steps
    gram, cross = plain.ridge_moments(feat, y, mask)
    n = mask.sum(1)
    w_plain, w_ref = plain.ridge_solve(gram, cross, n).detach().numpy(), ref.ridge_solve(gram, cross, n).detach().numpy()
    np.testing.assert_allclose(w_ref[0], w_plain[0], rtol=1e-10, atol=1e-12)  # at n = n_ref: the plain form
    # at n = 60: min sum |y - phi W|^2 + lambda n_ref |W - W0|^2 (the penalty does not grow with the context)
    phi, yy = plain.ridge_features(feat)[1].detach().numpy(), y[1].numpy()
    lam, w0 = float(plain.ridge_log_lambda.detach().exp()), plain.ridge_w0.detach().numpy()
    a = np.vstack([phi, np.sqrt(lam * 30.0) * np.eye(phi.shape[1])])
    b = np.vstack([yy, np.sqrt(lam * 30.0) * w0])
    np.testing.assert_allclose(w_ref[1], np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-8, atol=1e-10)
    assert not np.allclose(w_ref[1], w_plain[1])
    with pytest.raises(DataError, match="ridge_ref_steps"):
        CCHPConfig(ridge_ref_steps=0.0)


def test_residual_heads_add_their_output_to_the_ridge_read_out():
    torch.manual_seed(5)
    plain = CCHPNet(CCHPConfig(**TINY, ridge_residual=False))
    res = CCHPNet(CCHPConfig(**TINY, ridge_residual=True))
    res.load_state_dict(plain.state_dict())
    r, h, z = torch.randn(7, 12), torch.randn(7, 16), torch.randn(7, 4)
    (m0, s0), (m1, s1) = step.heads(plain.step_weights(), r, h, z), step.heads(res.step_weights(), r, h, z)
    torch.testing.assert_close(m1, m0 + r[:, 6:])  # r = [attention's 6, the ridge's 6]
    torch.testing.assert_close(s1, s0)
    assert not CCHPNet(CCHPConfig(**{**TINY, "ridge_dim": None}, ridge_residual=True)).ridge_residual


def test_pooled_batch_and_encoded_context_give_the_same_ridge_weights(data):
    torch.manual_seed(2)
    net = CCHPNet(CCHPConfig(**TINY))
    norm = Normaliser.fit(data.train)
    target = data.train[0]
    ctx = [c for c in data.train if c.user == target.user and c.id != target.id][:3]
    batch = make_batch([target], [ctx], norm)
    with torch.no_grad():
        pooled, _, _ = net.pooled_context(net.encode_sequences(batch["pool_feat"], batch["pool_y"]), batch)
        enc = net.encode_context(*context_batch([(c.x, c.y) for c in ctx], norm, data.rate_hz))
    torch.testing.assert_close(pooled.ridge_w, enc.ridge_w, rtol=1e-4, atol=1e-5)


def test_ridge_readout_reaches_the_heads_and_gets_gradients(data):
    torch.manual_seed(3)
    net = CCHPNet(CCHPConfig(**TINY))
    norm = Normaliser.fit(data.train)
    targets = data.train[:4]
    ctxs = [[c for c in data.train if c.user == t.user and c.id != t.id][:3] for t in targets]
    loss, _ = net.loss(make_batch(targets, ctxs, norm), 0.5, torch.Generator().manual_seed(0))
    loss.backward()
    assert net.ridge.weight.grad.abs().sum() > 0 and net.ridge_log_lambda.grad.abs() > 0


def test_configs_round_trip_strictly_and_bad_ridge_sizes_are_refused():
    assert CCHPConfig.from_dict(CCHPConfig().to_dict()) == CCHPConfig()
    assert CCHPConfig.from_dict(CCHPConfig(f_hand=(8, 4), ridge_dim=None).to_dict()).f_hand == (8, 4)
    # a field missing (a checkpoint written before it existed) is the migration's to fill, not a silent default
    with pytest.raises(DataError, match="missing field.*ridge_ref_steps"):
        CCHPConfig.from_dict({k: v for k, v in CCHPConfig().to_dict().items() if k != "ridge_ref_steps"})
    with pytest.raises(DataError, match="unknown field"):
        CCHPConfig.from_dict({**CCHPConfig().to_dict(), "depth": 3})
    for bad in (dict(ridge_dim=0), dict(ridge_in=0), dict(ridge_taps=0), dict(ridge_stride=0), dict(ridge_lambda=0.0)):
        with pytest.raises(DataError):
            CCHPConfig(**bad)


def test_spd_solve_equals_numpy_and_gives_nan_for_a_broken_system():
    from cchp.model.net import spd_solve

    rng = np.random.default_rng(5)
    z = rng.normal(size=(2, 40, 7))
    g = torch.from_numpy(np.einsum("bti,btj->bij", z, z) / 40)
    c = torch.from_numpy(rng.normal(size=(2, 7, 6)))
    x = spd_solve(g, torch.tensor(0.3, dtype=torch.float64), c).numpy()
    ref = np.linalg.solve(g.numpy() + 0.3 * np.eye(7), c.numpy())
    np.testing.assert_allclose(x, ref, rtol=1e-10, atol=1e-12)
    bad = g.clone()
    bad[1, 2, 2] = float("nan")
    out = spd_solve(bad, torch.tensor(0.3, dtype=torch.float64), c)
    assert torch.isnan(out[1]).all() and torch.allclose(out[0], torch.from_numpy(ref[0]))
