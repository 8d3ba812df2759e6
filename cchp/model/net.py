"""The CCHP network (paper section IV-C) and its context-aware sibling RANP, as one torch module.

Shapes: B batch, K context clips per batch element, T / Tc time steps, F = 198
features (:mod:`cchp.features`), D_y = 6 twist dimensions, H = 128 hidden.
All tensors here are *normalised* (features and twists divided by the train
statistics, see :class:`cchp.data.Normaliser`).

- encoder cell ``f_enc``: ``e = f_hand([feat_t, h_{t-1}])`` (198 + 128 = 326 ->
  128 -> 64 -> 32), then an LSTM cell on ``[e, y_{t-1}]`` (RANP: on ``e`` only).
- ``q(z | x, y)``: mean over time (and over all context clips) of
  ``[h_t, y_t]`` -> ``f_phi`` (134 -> 128 x 4) -> two heads (128 -> 32) for the
  mean and the standard deviation of a diagonal Gaussian.
- decoder cell: the same ``f_enc`` (shared weights) gives ``h_T``; dot-product
  attention of ``h_T`` over the context states ``h_C`` with values ``y_C``
  gives ``r``; six heads ``f_y`` (one per twist dimension, each
  ``[r, h_T, z]`` = 6 + 128 + 32 = 166 -> 128 -> 64 -> 2) give mean and std.
  The step is written once, in :mod:`cchp.model.decoder_step`.
- attention keys: ``key_dim=None`` uses ``h`` itself (the paper's literal
  form); the default ``key_dim=32`` uses one shared learned projection
  ``W h`` for keys and queries, which keeps a 9000-step context inside the
  CPU cache (the online step budget, see docs/model.md).
- ridge read-out (not in the paper; ``ridge_dim=None`` turns it off): a
  causal linear map of the hand features alone, ``phi_t`` (R = 64 of them,
  plus a 1) of the frames t, t-3, ..., t-24 (0.8 s at 30 Hz), regressed on
  the context's twists in closed form (ridge, learned lambda) for each
  context; its prediction ``phi_T W_C`` for the target goes to the heads
  beside the attention's ``r`` (f_y input 6 + 6 + 128 + 32 = 172). It is
  a per-user linear model of how this user's hand maps to the box, fitted
  on the user's own clips, which attention (a kernel smoother over the
  context steps) does not give when the context lacks the target's motion
  or the user's map is unlike the training users' (docs/model.md).
  Options: ``ridge_prior`` shrinks each context's map towards a learned
  ``W0`` instead of zero; ``ridge_residual`` makes the heads' mean a
  correction added to the read-out (``mu = phi_T W_C + f_y(...)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import torch
from torch import nn

from cchp.model.configs import CCHPConfig
from cchp.model.layers import GroupedMLP, mlp
from cchp.model.recurrence import Trace, encoder_recurrence
from cchp.features.clips import batch_rows
from cchp.model.decoder_step import (StepWeights, attend, attention_parts, decoder_loop, fed_twists, forcing_draws,
                                     heads, keys)
from cchp.model.threads import row_parallel


@dataclass
class Encoded:
    """A context, encoded: states h (B, L, H) (None where only keys are kept), keys (B, L, Dk), values
    y (B, L, D_y), mask (B, L) (1 on valid steps), the prior q(z | C) as (mu, std) (B, D_z), and the
    ridge read-out's weights (B, R + 1, D_y) (None: off). Normalised units."""

    h: torch.Tensor | None
    keys: torch.Tensor
    y: torch.Tensor
    mask: torch.Tensor
    prior: tuple[torch.Tensor, torch.Tensor] | None = None
    ridge_w: torch.Tensor | None = None


class CCHPNet(nn.Module):
    """CCHP (or RANP) as a torch module; see the module docstring for the wiring."""

    def __init__(self, config: CCHPConfig | None = None) -> None:
        super().__init__()
        c = self.config = config or CCHPConfig()
        self.f_hand = mlp([c.n_features + c.hidden, *c.f_hand], last_relu=True)
        lstm_in = c.f_hand[-1] + (c.d_y if c.autoregressive else 0)
        self.cell = nn.LSTMCell(lstm_in, c.hidden)  # its weights; the arithmetic is cchp.model.decoder_step.cell
        self.f_phi = mlp([c.hidden + c.d_y, *c.f_phi], last_relu=True)
        self.z_mu = nn.Linear(c.f_phi[-1], c.d_z)
        self.z_std = nn.Linear(c.f_phi[-1], c.d_z)
        self.key = nn.Linear(c.hidden, c.key_dim, bias=False) if c.key_dim else None
        self.ridge: nn.Conv1d | None = None
        self.ridge_w0: nn.Parameter | None = None
        self.ridge_residual = bool(c.ridge_dim and c.ridge_residual)  # the heads add a correction to it
        if c.ridge_dim:  # no bias on the projection: frames before a clip stay zero through it
            self.ridge_proj = nn.Linear(c.n_features, c.ridge_in, bias=False)
            self.ridge = nn.Conv1d(c.ridge_in, c.ridge_dim, c.ridge_taps, dilation=c.ridge_stride)
            self.ridge_log_lambda = nn.Parameter(torch.tensor(math.log(c.ridge_lambda)))
            # the map every context shrinks towards (learned; zeros = the plain ridge)
            self.ridge_w0 = nn.Parameter(torch.zeros(c.ridge_width + 1, c.d_y)) if c.ridge_prior else None
        self.f_y = GroupedMLP(c.d_y, [c.n_read + c.hidden + c.d_z, *c.f_y, 2])

    def step_weights(self) -> StepWeights:
        """The decoder step's weights (:class:`cchp.model.decoder_step.StepWeights`), taken once per sequence."""
        return StepWeights.of(self)

    # encoder -----------------------------------------------------------------
    def feat_proj(self, feat: torch.Tensor) -> torch.Tensor:
        """The feature part of f_hand's first layer (plus its bias) for all steps: (..., F) -> (..., L1)."""
        lin = cast(nn.Linear, self.f_hand[0])
        return nn.functional.linear(feat, lin.weight[:, : self.config.n_features], lin.bias)

    def encode_sequences(self, feat: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Run ``f_enc`` over sequences with their true twists: feat (N, T, F), y (N, T, D_y) -> h (N, T, H)."""
        return self.encode_prev(feat, shift(y))

    def encode_prev(self, feat: torch.Tensor, y_prev: torch.Tensor, trace: Trace | None = None) -> torch.Tensor:
        """Run ``f_enc`` given the twist fed back at each step: feat (N, T, F), y_prev (N, T, D_y) -> h (N, T, H).

        The function of :func:`cchp.model.decoder_step.cell` over the steps, computed by
        :func:`cchp.model.recurrence.encoder_recurrence` (the parts that do not depend on h are
        taken for all steps here). ``trace``: this run's activations when already computed
        (:func:`cchp.model.decoder_step.fed_twists`); only the backward then steps.
        """
        cell, e_dim = self.cell, self.config.f_hand[-1]
        first = cast(nn.Linear, self.f_hand[0])
        gates_in = cell.bias_ih + cell.bias_hh
        if self.config.autoregressive:
            gates_in = nn.functional.linear(y_prev, cell.weight_ih[:, e_dim:], gates_in)
        else:
            gates_in = gates_in.expand(*feat.shape[:2], gates_in.shape[0])
        hand: list[tuple[torch.Tensor, torch.Tensor]] = [
            (m.weight, m.bias) for m in list(self.f_hand)[2:] if isinstance(m, nn.Linear)]
        w_rec = torch.cat([first.weight[:, self.config.n_features:], cell.weight_hh])
        return encoder_recurrence(self.feat_proj(feat), gates_in, w_rec, cell.weight_ih[:, :e_dim], hand, trace)

    def latent(self, h: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked mean of ``[h, y]`` over axis 1 -> ``f_phi`` -> (mu, std), each (B, D_z)."""
        m = mask.unsqueeze(-1)
        return self.latent_of_mean((torch.cat([h, y], dim=-1) * m).sum(1) / m.sum(1).clamp_min(1.0))

    def latent_of_mean(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``f_phi`` of the mean ``[h, y]`` (B, H + D_y) -> (mu, std), each (B, D_z)."""
        g = self.f_phi(s)
        return self.z_mu(g), 0.1 + 0.9 * torch.sigmoid(self.z_std(g))

    def keys_of(self, h: torch.Tensor) -> torch.Tensor:
        """Attention keys of states h (..., H) -> (..., Dk) (:func:`cchp.model.decoder_step.keys`)."""
        return keys(None if self.key is None else self.key.weight, h)

    # ridge read-out --------------------------------------------------------------
    def ridge_features(self, feat: torch.Tensor) -> torch.Tensor:
        """Causal linear features of the hand alone: feat (N, T, F) -> phi (N, T, R + 1), a trailing 1
        (R = ``config.ridge_dim``).

        phi_t is one linear map of the frames t, t - s, ..., t - (taps - 1) s
        (s = ``ridge_stride``; frames before the clip count as the train mean, 0).
        The learned part projects each frame to ``ridge_in`` values, then a
        causal dilated convolution mixes the taps (4.5x cheaper than one map of
        all 9 x 198).
        """
        c = self.config
        pad = c.ridge_reach - 1
        assert self.ridge is not None  # called only with the ridge on
        u = self.ridge_proj(feat).transpose(1, 2)
        phi = self.ridge(nn.functional.pad(u, (pad, 0))).transpose(1, 2)
        return torch.cat([phi, phi.new_ones(*phi.shape[:2], 1)], dim=-1)

    def ridge_moments(self, feat: torch.Tensor, y: torch.Tensor, mask: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per clip: feat (N, T, F), y (N, T, D_y), mask (N, T) -> sum phi phi^T (N, R+1, R+1), sum phi y^T
        (N, R+1, D_y) over the valid steps."""
        phi = self.ridge_features(feat)
        pm = (phi * mask[..., None]).transpose(1, 2)
        return pm @ phi, pm @ y

    def ridge_solve(self, gram: torch.Tensor, cross: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
        """The context's ridge regression of y on phi: (B, R+1, R+1), (B, R+1, D_y), steps (B,) -> W
        (B, R+1, D_y) minimising mean |y - phi W|^2 + lambda |W - W0|^2 (lambda learned; W0 learned
        with ``ridge_prior``, else 0).

        With ``ridge_ref_steps`` (n_ref) the penalty is lambda n_ref / n: the prior is worth n_ref
        steps of data whatever the context's length n, so a longer context (a five-minute new-user
        session) leans on its own fit more, as a Bayesian ridge would; at n = n_ref it is the plain
        form above. Without it the prior keeps the same weight against a context of any length."""
        lam = self.ridge_log_lambda.exp().clamp_min(1e-4)
        if self.config.ridge_ref_steps is not None:
            lam = lam * (self.config.ridge_ref_steps / n.clamp_min(1.0))[:, None, None]
        inv_n = 1.0 / n.clamp_min(1.0)[:, None, None]
        g, c = (gram * inv_n).double(), (cross * inv_n).double()
        if self.ridge_w0 is not None:
            w0 = self.ridge_w0.double()
            return (w0 + spd_solve(g, lam.double(), c - g @ w0)).to(gram.dtype)
        return spd_solve(g, lam.double(), c).to(gram.dtype)

    def ridge_readout(self, feat: torch.Tensor, ctx: Encoded) -> torch.Tensor | None:
        """The ridge's prediction for a target from its hand alone: feat (B, T, F) -> (B, T, D_y) (None: off)."""
        if self.ridge is None:
            return None
        assert ctx.ridge_w is not None  # solved by the encoder whenever the ridge is on
        return torch.bmm(self.ridge_features(feat), ctx.ridge_w)

    # decoder -----------------------------------------------------------------
    def decode(self, feat: torch.Tensor, ctx: Encoded, z: torch.Tensor, y_true: torch.Tensor | None = None,
               p_tf: float = 0.0, generator: torch.Generator | None = None, return_attention: bool = False
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Decode a target: feat (B, T, F), z (B, D_z) -> mean, std (B, T, D_y) [, attention (B, T, L)].

        With ``y_true`` (B, T, D_y), the previous twist fed back at step t is
        the true one with probability ``p_tf`` (teacher forcing), else the
        model's own (detached) mean; without it, always the model's own.
        CCHP steps :func:`cchp.model.decoder_step.decoder_loop`; RANP, whose outputs
        do not feed back, attends and predicts all steps at once.
        """
        if not self.config.autoregressive:
            b, t_len, _ = feat.shape
            h = self.encode_prev(feat, feat.new_zeros(b, t_len, self.config.d_y))
            return self.heads_parallel(h, ctx, z, return_attention, self.ridge_readout(feat, ctx))
        w = self.step_weights()
        out = decoder_loop(w, self.feat_proj(feat), ctx, z, self.ridge_readout(feat, ctx), y_true, p_tf, generator,
                           attention=return_attention)
        return out["mean"], out["std"], out["attention"]

    def heads_parallel(self, h: torch.Tensor, ctx: Encoded, z: torch.Tensor, return_attention: bool = False,
                       rl: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Attention and heads (:mod:`cchp.model.decoder_step`) for all steps of decoder states h (B, T, H) (and the
        ridge read-out rl (B, T, D_y) when on) -> mean, std (B, T, D_y) [, weights (B, T, L)]."""
        b, t_len, _ = h.shape
        w = self.step_weights()
        kt, bias = attention_parts(ctx)
        r, att = attend(keys(w.key, h), kt, bias, ctx.y)
        if rl is not None:
            r = torch.cat([r, rl], dim=-1)
        zz = z[:, None, :].expand(b, t_len, z.shape[-1])
        mu, sd = heads(w, r.reshape(b * t_len, -1), h.reshape(b * t_len, -1), zz.reshape(b * t_len, -1))
        shape = (b, t_len, self.config.d_y)
        return mu.reshape(shape), sd.reshape(shape), (att if return_attention else None)

    # whole model ---------------------------------------------------------------
    def encode_context(self, feat: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> Encoded:
        """Context clips feat (B, K, Tc, F), y (B, K, Tc, D_y), mask (B, K, Tc) -> :class:`Encoded`."""
        b, k, tc, f = feat.shape
        h = self.encode_sequences(feat.reshape(b * k, tc, f), y.reshape(b * k, tc, -1))
        enc = self.pack(h.reshape(b, k * tc, -1), y.reshape(b, k * tc, -1), mask.reshape(b, k * tc))
        if self.ridge is not None:
            gram, cross = self.ridge_moments(feat.reshape(b * k, tc, f), y.reshape(b * k, tc, -1),
                                             mask.reshape(b * k, tc))
            n = mask.reshape(b, -1).sum(1)
            enc.ridge_w = self.ridge_solve(gram.reshape(b, k, *gram.shape[1:]).sum(1),
                                           cross.reshape(b, k, *cross.shape[1:]).sum(1), n)
        return enc

    def pack(self, h: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> Encoded:
        """Context states h (B, L, H), twists y (B, L, D_y), mask (B, L) -> :class:`Encoded` with keys and
        prior (no ridge weights)."""
        return Encoded(h, self.keys_of(h), y, mask, self.latent(h, y, mask))

    def predict_batch(self, batch: dict) -> torch.Tensor:
        """Free-running means (B, T, D_y) of a pooled batch (:func:`cchp.data.make_batch`), z the mean of
        q(z | C), normalised units."""
        ctx, _, _ = self.pooled_context(self.encode_sequences(batch["pool_feat"], batch["pool_y"]), batch)
        assert ctx.prior is not None
        return self.decode(batch["feat"], ctx, ctx.prior[0])[0]

    def loss(self, batch: dict[str, torch.Tensor], p_tf: float, generator: torch.Generator | None = None,
             draws: tuple[torch.Tensor, torch.Tensor | None] | None = None, steps: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
        """Negative ELBO per target step (and its terms) of a training batch (:func:`cchp.data.make_batch`).

        The same value and gradients as encoding the context and the targets,
        drawing z from the posterior and running :meth:`decode` with teacher
        forcing, computed in four passes: (1) one recurrent pass over the pool
        clips and the targets with their true twists (contexts, posterior, z);
        (2) without grad, the twists the decoder feeds back (the draws of
        :meth:`decode`, :func:`cchp.model.decoder_step.fed_twists`), keeping the cell's
        activations under them; (3) the recurrence over the targets with the
        fed-back twists, its forward taken from (2), so only its backward
        steps; (4) attention and heads for all steps at once.

        ``draws``: the batch's random numbers made beforehand, (z's noise (B, D_z), the forcing draws
        (T, B, 1) or None), instead of drawing them from ``generator``; ``steps``: what the sums are
        divided by instead of this batch's target steps (:meth:`backward_in_parts` passes both).
        """
        pf, py, tf, ty, tm = batch["pool_feat"], batch["pool_y"], batch["feat"], batch["y"], batch["mask"]
        n_pool, t_len = pf.shape[0], tf.shape[1]
        length = max(pf.shape[1], t_len)
        h = self.encode_prev(torch.cat([pad_t(pf, length), pad_t(tf, length)]),
                             shift(torch.cat([pad_t(py, length), pad_t(ty, length)])))
        ctx, post = self._context_and_posterior(h, batch)
        eps, forcing = draws if draws is not None else (torch.randn(post[0].shape, generator=generator), None)
        z = post[0] + post[1] * eps
        if self.config.autoregressive:
            fed, trace = fed_twists(self, tf, ctx, z, ty, p_tf, generator, keep=True, forcing=forcing)
            h_dec = self.encode_prev(tf, fed, trace)
        else:  # RANP: the cell takes no twist, so the decoder's target states are the encoder's
            h_dec = h[n_pool:, :t_len]
        mu, sd, _ = self.heads_parallel(h_dec, ctx, z, False, self.ridge_readout(tf, ctx))
        nll = (0.5 * ((ty - mu) / sd) ** 2 + torch.log(sd) + 0.5 * math.log(2 * math.pi)).sum(-1)
        steps = tm.sum().clamp_min(1.0) if steps is None else steps
        nll_step = (nll * tm).sum() / steps
        assert ctx.prior is not None
        kl = gaussian_kl(post, ctx.prior).sum() / steps
        total = nll_step + self.config.kl_weight * kl
        mse = (((ty - mu) ** 2).sum(-1) * tm).sum() / steps
        return total, {"loss": float(total.detach()), "nll": float(nll_step.detach()), "kl": float(kl.detach()),
                       "mse": float(mse.detach())}

    def backward_in_parts(self, batch: dict[str, torch.Tensor], p_tf: float,
                          generator: torch.Generator | None = None) -> dict[str, float]:
        """``loss(batch, p_tf, generator)[0].backward()``, its terms returned, with the targets split in two
        (:func:`cchp.model.threads.row_parallel`), each half with its own contexts
        (:func:`cchp.features.clips.batch_rows`) on its own thread: the targets share nothing but the
        weights, so the halves' gradients add up to the whole's (to float rounding), and two cores share
        every part of the step. The random numbers are drawn first, in :meth:`loss`'s order.
        """
        b, t_len = batch["feat"].shape[:2]
        eps = torch.randn(b, self.config.d_z, generator=generator)
        forcing = forcing_draws(t_len, b, p_tf, generator) if self.config.autoregressive else None
        steps = batch["mask"].sum().clamp_min(1.0)

        def half(rows: slice) -> dict[str, float]:
            loss, terms = self.loss(batch_rows(batch, rows), p_tf, None,
                                    (eps[rows], None if forcing is None else forcing[:, rows]), steps)
            loss.backward()
            return terms

        parts = row_parallel(half, b, batch["feat"])
        return {k: sum(t[k] for t in parts) for k in parts[0]}

    def pooled_context(self, h_pool: torch.Tensor, batch: dict) -> tuple[Encoded, torch.Tensor, torch.Tensor]:
        """Pool clip states (P, Tc, H) -> each target's context (with its prior q(z | C)), and the
        context's masked sums of ``[h, y]`` (B, H + D_y) and step counts (B,).

        Keys and sums are taken per pool clip and then gathered, so a clip
        shared by several contexts is processed once; the context's states
        themselves are not gathered (``Encoded.h`` is None).
        """
        py, pm, idx = batch["pool_y"], batch["pool_mask"], batch["ctx_index"]
        tc = py.shape[1]
        b, k = idx.shape
        safe = idx.clamp_min(0)
        valid = (idx >= 0).float()
        h_p = h_pool[:, :tc]
        keys_c = self.keys_of(h_p)[safe].reshape(b, k * tc, -1)
        y_c = py[safe].reshape(b, k * tc, -1)
        m_c = (pm[safe] * valid[:, :, None]).reshape(b, k * tc)
        clip_sum = (torch.cat([h_p, py], dim=-1) * pm[..., None]).sum(1)  # (P, H + D_y)
        c_sum = (clip_sum[safe] * valid[..., None]).sum(1)
        c_n = (pm.sum(1)[safe] * valid).sum(1)
        prior = self.latent_of_mean(c_sum / c_n.clamp_min(1.0)[:, None])
        enc = Encoded(None, keys_c, y_c, m_c, prior)
        if self.ridge is not None:  # per pool clip, then gathered and summed per context
            gram, cross = self.ridge_moments(batch["pool_feat"][:, :tc], py, pm)
            v = valid[..., None, None]
            enc.ridge_w = self.ridge_solve((gram[safe] * v).sum(1), (cross[safe] * v).sum(1), c_n)
        return enc, c_sum, c_n

    def _context_and_posterior(self, h_all: torch.Tensor, batch: dict) -> tuple[Encoded, tuple]:
        """States of [pool clips; targets] (P + B, T, H) -> each target's context and q(z | C, T)."""
        ty, tm = batch["y"], batch["mask"]
        n_pool = batch["pool_y"].shape[0]
        ctx, c_sum, c_n = self.pooled_context(h_all[:n_pool], batch)
        h_t = h_all[n_pool:, : ty.shape[1]]
        t_sum = (torch.cat([h_t, ty], dim=-1) * tm[..., None]).sum(1)
        post = self.latent_of_mean((c_sum + t_sum) / (c_n + tm.sum(1)).clamp_min(1.0)[:, None])
        return ctx, post


def spd_solve(g: torch.Tensor, lam: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """(g + lam I)^-1 c for Gram matrices g (B, R, R), lam > 0 (scalar or (B, 1, 1)), c (B, R, D), by Cholesky
    (float64 here). Not ``torch.linalg.solve``: its batched LU (MKL, two threads) failed on some well-
    conditioned 193 x 193 systems ("Pivots given to lu_solve must all be greater or equal to 1"). A system
    that is not positive definite (non-finite features, a diverged training) gives NaN weights, as a
    failed solve did before, for the caller's checks (the safety filter stops on them)."""
    a = g + lam * torch.eye(g.shape[-1], dtype=g.dtype)
    chol, info = torch.linalg.cholesky_ex(a)
    x = torch.cholesky_solve(c, chol)
    return torch.where((info > 0)[:, None, None], torch.full_like(x, float("nan")), x)


def shift(y: torch.Tensor) -> torch.Tensor:
    """The twist fed back at each step when it is the true one: y (N, T, D) -> zeros then y[:, :-1]."""
    return torch.cat([y.new_zeros(y.shape[0], 1, y.shape[2]), y[:, :-1]], dim=1)


def gaussian_kl(q: tuple[torch.Tensor, torch.Tensor], p: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians given as (mu, std) (B, D) -> (B,)."""
    (mq, sq), (mp, sp) = q, p
    return (torch.log(sp / sq) + (sq**2 + (mq - mp) ** 2) / (2 * sp**2) - 0.5).sum(-1)


def pad_t(x: torch.Tensor, length: int) -> torch.Tensor:
    """Zero-pad axis 1 of x (N, T, ...) to ``length``."""
    if x.shape[1] == length:
        return x
    pad = x.new_zeros(x.shape[0], length - x.shape[1], *x.shape[2:])
    return torch.cat([x, pad], dim=1)
