"""CCHP / RANP: paper sizes, ELBO pieces, training lowers the loss, reload and the online kernel agree."""

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.checkpoint import load_model, save
from cchp.core.errors import DataError
from cchp.features.clips import Normaliser
from cchp.data.split import load_split_data
from cchp.model import CCHP, RANP, CCHPConfig, CCHPNet, Encoded, gaussian_kl
from cchp.model import decoder_step as step
from cchp.training import ContextSampler, SamplerConfig, TrainConfig, train

_spec = importlib.util.spec_from_file_location("h6_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    torch.set_num_threads(1)
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toy"), n_users=3, clips_per_user=8, n=20)
    return load_split_data(root, "toy")


def test_default_model_has_paper_sizes():
    m = CCHP()
    net = m.net
    lin = [l for l in net.f_hand if isinstance(l, torch.nn.Linear)]
    assert [(l.in_features, l.out_features) for l in lin] == [(326, 128), (128, 64), (64, 32)]
    assert net.cell.hidden_size == 128 and net.cell.input_size == 32 + 6
    assert net.z_mu.out_features == 32 and net.z_std.out_features == 32
    phi = [l for l in net.f_phi if isinstance(l, torch.nn.Linear)]
    assert len(phi) == 4 and all(l.out_features == 128 for l in phi)
    # f_y reads [r, ridge read-out, h, z] = 6 + 6 + 128 + 32; the paper's literal wiring (no ridge) 166
    assert [tuple(w.shape) for w in net.f_y.weights] == [(6, 172, 128), (6, 128, 64), (6, 64, 2)]
    assert tuple(CCHPNet(CCHPConfig(ridge_dim=None)).f_y.weights[0].shape) == (6, 166, 128)
    assert m.name == "cchp" and m.uses_context and RANP().net.cell.input_size == 32


def test_bad_config_is_refused():
    with pytest.raises(DataError):
        CCHPConfig(hidden=0)
    with pytest.raises(DataError):
        CCHP(CCHPConfig(autoregressive=False))


def test_kl_of_diagonal_gaussians_matches_torch():
    q = (torch.randn(3, 5), torch.rand(3, 5) + 0.1)
    p = (torch.randn(3, 5), torch.rand(3, 5) + 0.1)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(*q), torch.distributions.Normal(*p)).sum(-1)
    torch.testing.assert_close(gaussian_kl(q, p), ref)
    assert torch.allclose(gaussian_kl(q, q), torch.zeros(3), atol=1e-6)


def test_ranp_output_does_not_depend_on_previous_outputs(data):
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY, autoregressive=False))
    b = ContextSampler(data.train, data.train, Normaliser.fit(data.train), SamplerConfig(batch_size=2,
                       context_clips=2)).batch(noise=False)
    with torch.no_grad():
        mu1 = net.predict_batch(b)
        b2 = dict(b, y=b["y"] * 0 + 5)
        mu2, _, _ = net.decode(b2["feat"], *_ctx(net, b))
    torch.testing.assert_close(mu1, mu2)


def _ctx(net, b):
    pf, py, pm, idx = b["pool_feat"], b["pool_y"], b["pool_mask"], b["ctx_index"]
    h = net.encode_sequences(pf, py)
    bb, k = idx.shape
    tc = pf.shape[1]
    ctx = net.pack(h[idx].reshape(bb, k * tc, -1), py[idx].reshape(bb, k * tc, -1), pm[idx].reshape(bb, k * tc))
    ctx.ridge_w = net.pooled_context(h, b)[0].ridge_w
    return ctx, ctx.prior[0]


def test_training_lowers_loss_and_reloads_identically(data, tmp_path):
    cfg = TrainConfig(model="cchp", max_steps=25, val_every=25, lr=3e-3, p_tf_hold_steps=10, p_tf_decay_steps=20,
                      sampler=SamplerConfig(batch_size=6, context_clips=2), model_overrides=TINY)
    norm = Normaliser.fit(data.train)
    batch = ContextSampler(data.train, data.train, norm, SamplerConfig(batch_size=6, context_clips=2, remap_p=0.0,
                                                                       match_self=False), seed=5).batch(noise=False)
    torch.manual_seed(0)
    before = CCHPNet(CCHPConfig(**TINY)).loss(batch, 1.0, torch.Generator().manual_seed(1))[0].item()
    res = train(data, cfg, tmp_path / "m.pt", show_progress=False)
    after = res.model.net.loss(batch, 1.0, torch.Generator().manual_seed(1))[0].item()
    assert after < before - 0.5
    c = data.test_in[0]
    ctx = [(o.x, o.y) for o in data.train if o.user == c.user][:2]
    m2 = load_model(tmp_path / "m.pt")
    np.testing.assert_array_equal(res.model.predict(c.x, ctx), m2.predict(c.x, ctx))
    assert m2.meta["dataset"]["manifest"].startswith("sha256:")
    st = m2.stepper(ctx)
    online = np.stack([st.step(f) for f in c.x])
    np.testing.assert_allclose(online, m2.predict(c.x, ctx), atol=1e-5)


def test_context_is_required_and_checked():
    m = CCHP(CCHPConfig(**TINY))
    with pytest.raises(DataError, match="context"):
        m.predict(np.zeros((5, 21, 3), np.float32), None)
    with pytest.raises(DataError, match=r"\(n, 21, 3\)"):
        m.predict(np.zeros((5, 21, 3), np.float32), [(np.zeros((4, 20, 3)), np.zeros((4, 6)))])


def test_save_load_untrained_round_trip(tmp_path):
    m = CCHP(CCHPConfig(**TINY))
    save(tmp_path / "u.pt", m)
    m2 = load_model(tmp_path / "u.pt")
    for k, v in m.net.state_dict().items():
        assert torch.equal(v, m2.net.state_dict()[k])


def test_bad_checkpoint_is_a_clear_error(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="cannot read checkpoint"):
        load_model(tmp_path / "bad.pt")
    with pytest.raises(DataError, match="no checkpoint"):
        load_model(tmp_path / "missing.pt")


def test_ranp_parallel_decoder_equals_online_kernel():
    rng = np.random.default_rng(0)
    m = RANP(CCHPConfig(**TINY, autoregressive=False))
    ctx = [(rng.normal(0.3, 0.05, (12, 21, 3)).astype(np.float32), rng.normal(0, .1, (12, 6)).astype(np.float32))
           for _ in range(2)]
    x = rng.normal(0.3, 0.05, (15, 21, 3)).astype(np.float32)
    st = m.stepper(ctx)
    np.testing.assert_allclose(np.stack([st.step(f) for f in x]), m.predict(x, ctx), atol=1e-5)


def _reference_decode(net, feat, ctx, z, y_true, p_tf, gen):
    """The decoder written plainly: one step at a time, masked softmax, teacher forcing drawn after each step."""
    b, t_len, _ = feat.shape
    state = (feat.new_zeros(b, net.config.hidden), feat.new_zeros(b, net.config.hidden))
    y_prev, proj, means, stds = feat.new_zeros(b, 6), net.feat_proj(feat), [], []
    ridge = net.ridge_features(feat) @ ctx.ridge_w if net.ridge is not None else None  # (B, T, 6)
    w_step = net.step_weights()
    for t in range(t_len):
        state = step.cell(w_step, proj[:, t], y_prev, state)[:2]
        q = net.keys_of(state[0])
        scores = (ctx.keys * q[:, None, :]).sum(-1) / q.shape[-1] ** 0.5
        w = torch.softmax(scores.masked_fill(ctx.mask <= 0, float("-inf")), dim=1)
        r = (w[:, :, None] * ctx.y).sum(1)
        mu, sd = step.heads(w_step, r if ridge is None else torch.cat([r, ridge[:, t]], 1), state[0], z)
        means.append(mu)
        stds.append(sd)
        use = torch.rand(b, 1, generator=gen) < p_tf
        y_prev = torch.where(use, y_true[:, t], mu.detach())
    return torch.stack(means, 1), torch.stack(stds, 1)


@pytest.mark.parametrize("p_tf", [0.0, 0.6, 1.0])
def test_decoder_has_the_reference_values_and_gradients(p_tf):
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY))
    b, t_len, length = 3, 12, 17
    feat, y = torch.randn(b, t_len, net.config.n_features), torch.randn(b, t_len, 6)
    z = torch.randn(b, TINY["d_z"], requires_grad=True)
    h_c = torch.randn(b, length, TINY["hidden"], requires_grad=True)
    y_c, mask = torch.randn(b, length, 6), torch.ones(b, length)
    mask[1, 9:] = 0.0
    ridge_w = torch.randn(b, net.config.ridge_width + 1, 6, requires_grad=True)

    def run(decoder):
        net.zero_grad()
        z.grad = h_c.grad = ridge_w.grad = None
        ctx = Encoded(h_c, net.keys_of(h_c), y_c, mask, ridge_w=ridge_w)
        mu, sd = decoder(feat, ctx, z, y, p_tf, torch.Generator().manual_seed(5))[:2]
        (mu.sin().sum() + sd.log().sum()).backward()
        grads = [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in net.parameters()]
        return [mu.detach(), sd.detach(), z.grad.clone(), h_c.grad.clone(), ridge_w.grad.clone(), *grads]

    ref = run(lambda *a: _reference_decode(net, *a))
    for a, r in zip(run(net.decode), ref):
        torch.testing.assert_close(a, r, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("autoregressive", [True, False])
def test_training_loss_equals_the_plain_composition(data, autoregressive):
    """net.loss (three passes, per-clip sums) == encode, gather, posterior, step-by-step decoder, ELBO."""
    import math

    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY, autoregressive=autoregressive))
    with torch.no_grad():
        net.ridge_w0.normal_(0.0, 0.3)  # the learned prior map (zeros at init would hide it)
    norm = Normaliser.fit(data.train)
    batch = ContextSampler(data.train, data.train, norm, SamplerConfig(0.5, 2, 6, 0.0, 0.0, False), seed=3).batch()

    def reference(gen):
        pf, py, pm, idx = batch["pool_feat"], batch["pool_y"], batch["pool_mask"], batch["ctx_index"]
        tf, ty, tm = batch["feat"], batch["y"], batch["mask"]
        b, k, tc = idx.shape[0], idx.shape[1], pf.shape[1]
        h_pool, h_t = net.encode_sequences(pf, py), net.encode_sequences(tf, ty)
        keep = (idx >= 0).float()[:, :, None]
        h_c = h_pool[idx.clamp_min(0)].reshape(b, k * tc, -1)
        y_c = py[idx.clamp_min(0)].reshape(b, k * tc, -1)
        m_c = (pm[idx.clamp_min(0)] * keep).reshape(b, k * tc)
        ctx = net.pack(h_c, y_c, m_c)
        # the ridge read-out's weights, written plainly, shrunk towards the prior map W0:
        # W0 + (Phi^T M Phi / n + lambda I)^-1 (Phi^T M Y / n - Phi^T M Phi / n W0)
        phi = net.ridge_features(pf[idx.clamp_min(0)].reshape(b * k, tc, -1)).reshape(b, k * tc, -1)
        pm_ = phi * m_c[..., None]
        n = m_c.sum(1)[:, None, None]
        eye = torch.eye(phi.shape[-1])
        gram = pm_.transpose(1, 2) @ phi / n
        ctx.ridge_w = net.ridge_w0 + torch.linalg.solve(gram + net.ridge_log_lambda.exp() * eye,
                                                        pm_.transpose(1, 2) @ y_c / n - gram @ net.ridge_w0)
        post = net.latent(torch.cat([h_c, h_t], 1), torch.cat([y_c, ty], 1), torch.cat([m_c, tm], 1))
        z = post[0] + post[1] * torch.randn(post[0].shape, generator=gen)
        if autoregressive:
            mu, sd = _reference_decode(net, tf, ctx, z, ty, 0.5, gen)
        else:
            mu, sd, _ = net.decode(tf, ctx, z)
        nll = (0.5 * ((ty - mu) / sd) ** 2 + torch.log(sd) + 0.5 * math.log(2 * math.pi)).sum(-1)
        steps = tm.sum()
        return (nll * tm).sum() / steps + gaussian_kl(post, ctx.prior).sum() / steps

    def grads(loss):
        net.zero_grad()
        loss.backward()
        return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in net.parameters()]

    ref = reference(torch.Generator().manual_seed(9))
    g_ref = grads(ref)
    got, _ = net.loss(batch, 0.5, torch.Generator().manual_seed(9))
    g_got = grads(got)
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
    for a, r in zip(g_got, g_ref):
        torch.testing.assert_close(a, r, rtol=1e-4, atol=1e-6)
