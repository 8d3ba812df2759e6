"""The CCHP network (paper section IV-C) and its context-aware sibling RANP.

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
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from cchp.core.errors import DataError
from cchp.features import N_FEATURES
from cchp.recurrence import Trace, encoder_recurrence
from cchp.teacher import fed_twists


@dataclass(frozen=True)
class CCHPConfig:
    """Sizes and wiring of CCHP (``autoregressive=False`` gives RANP)."""

    n_features: int = N_FEATURES
    d_y: int = 6
    hidden: int = 128
    d_z: int = 32
    f_hand: tuple[int, ...] = (128, 64, 32)
    f_phi: tuple[int, ...] = (128, 128, 128, 128)
    f_y: tuple[int, ...] = (128, 64)
    key_dim: int | None = 32
    autoregressive: bool = True
    min_std: float = 0.01
    kl_weight: float = 1.0
    ridge_dim: int | None = 64
    ridge_in: int = 32
    ridge_taps: int = 9
    ridge_stride: int = 3
    ridge_lambda: float = 1.0
    ridge_prior: bool = True
    ridge_residual: bool = True
    ridge_ref_steps: float | None = None

    def __post_init__(self) -> None:
        sizes = (self.n_features, self.d_y, self.hidden, self.d_z, *self.f_hand, *self.f_phi, *self.f_y)
        if any(int(s) != s or s < 1 for s in sizes):
            raise DataError(f"CCHP sizes must be positive integers, got {sizes}")
        if not (self.f_hand and self.f_phi and self.f_y):
            raise DataError("f_hand, f_phi and f_y need at least one layer each")
        if self.key_dim is not None and self.key_dim < 1:
            raise DataError("key_dim must be None or a positive integer")
        if not (0 < self.min_std < 1) or self.kl_weight < 0:
            raise DataError("min_std must be in (0, 1) and kl_weight >= 0")
        if self.ridge_dim is not None and (self.ridge_dim < 1 or self.ridge_in < 1 or self.ridge_taps < 1
                                           or self.ridge_stride < 1 or not self.ridge_lambda > 0):
            raise DataError("ridge_dim must be None or >= 1, ridge_in, ridge_taps and ridge_stride >= 1, "
                            "ridge_lambda > 0")
        if self.ridge_ref_steps is not None and not self.ridge_ref_steps > 0:
            raise DataError("ridge_ref_steps must be None or > 0 steps")
        object.__setattr__(self, "f_hand", tuple(self.f_hand))
        object.__setattr__(self, "f_phi", tuple(self.f_phi))
        object.__setattr__(self, "f_y", tuple(self.f_y))

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "CCHPConfig":
        """The inverse of :meth:`to_dict`; a config saved before the ridge read-out (or one of its
        options) existed has none (the option off)."""
        return cls(**{"ridge_dim": None, "ridge_prior": False, "ridge_residual": False, "ridge_ref_steps": None,
                      **d})

    @property
    def n_read(self) -> int:
        """Width of the context read-outs the heads take: attention's r, plus the ridge's when on."""
        return self.d_y * (2 if self.ridge_dim else 1)

    @property
    def ridge_reach(self) -> int:
        """Frames of history the ridge features see (the current one included)."""
        return (self.ridge_taps - 1) * self.ridge_stride + 1


def mlp(sizes: list[int], last_relu: bool) -> nn.Sequential:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]`` with ReLU after each hidden layer."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GroupedMLP(nn.Module):
    """``G`` independent MLPs applied to the same input: (N, in) -> (N, G, out)."""

    def __init__(self, groups: int, sizes: list[int]) -> None:
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(a)
            self.weights.append(nn.Parameter(torch.empty(groups, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, b).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w0 = self.weights[0]
        g, i, o = w0.shape
        h = (x @ w0.permute(1, 0, 2).reshape(i, g * o)).reshape(-1, g, o).transpose(0, 1)  # (G, N, out)
        h = h + self.biases[0][:, None, :]
        for w, b in zip(self.weights[1:], self.biases[1:]):
            h = torch.baddbmm(b[:, None, :], torch.relu(h), w)
        return h.transpose(0, 1)


@dataclass
class Encoded:
    """Context encoding: states h (B, L, H) (None where only keys are kept), keys (B, L, Dk),
    values y (B, L, D_y), mask (B, L)."""

    h: torch.Tensor | None
    keys: torch.Tensor
    y: torch.Tensor
    mask: torch.Tensor
    prior: tuple[torch.Tensor, torch.Tensor] = field(default=None)  # (mu, std) (B, D_z)
    ridge_w: torch.Tensor | None = None  # (B, R + 1, D_y): the context's ridge read-out weights


class CCHPNet(nn.Module):
    """CCHP (or RANP) as a torch module; see the module docstring for the wiring."""

    def __init__(self, config: CCHPConfig | None = None) -> None:
        super().__init__()
        c = self.config = config or CCHPConfig()
        self.f_hand = mlp([c.n_features + c.hidden, *c.f_hand], last_relu=True)
        lstm_in = c.f_hand[-1] + (c.d_y if c.autoregressive else 0)
        self.cell = nn.LSTMCell(lstm_in, c.hidden)
        self.f_phi = mlp([c.hidden + c.d_y, *c.f_phi], last_relu=True)
        self.z_mu = nn.Linear(c.f_phi[-1], c.d_z)
        self.z_std = nn.Linear(c.f_phi[-1], c.d_z)
        self.key = nn.Linear(c.hidden, c.key_dim, bias=False) if c.key_dim else None
        self.ridge, self.ridge_w0 = None, None
        self.ridge_residual = bool(c.ridge_dim and c.ridge_residual)  # the heads add a correction to it
        if c.ridge_dim:  # no bias on the projection: frames before a clip stay zero through it
            self.ridge_proj = nn.Linear(c.n_features, c.ridge_in, bias=False)
            self.ridge = nn.Conv1d(c.ridge_in, c.ridge_dim, c.ridge_taps, dilation=c.ridge_stride)
            self.ridge_log_lambda = nn.Parameter(torch.tensor(math.log(c.ridge_lambda)))
            # the map every context shrinks towards (learned; zeros = the plain ridge)
            self.ridge_w0 = nn.Parameter(torch.zeros(c.ridge_dim + 1, c.d_y)) if c.ridge_prior else None
        self.f_y = GroupedMLP(c.d_y, [c.n_read + c.hidden + c.d_z, *c.f_y, 2])

    # encoder -----------------------------------------------------------------
    def feat_proj(self, feat: torch.Tensor) -> torch.Tensor:
        """The feature part of f_hand's first layer (plus its bias) for all steps: (..., F) -> (..., L1)."""
        lin = self.f_hand[0]
        return nn.functional.linear(feat, lin.weight[:, : self.config.n_features], lin.bias)

    def state_weight(self) -> torch.Tensor:
        """The state part (L1, H) of f_hand's first layer (take it once per sequence: a slice per
        step would cost a full-size weight gradient per step in the backward)."""
        return self.f_hand[0].weight[:, self.config.n_features:]

    def cell_step(self, proj: torch.Tensor, y_prev: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor],
                  w_state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One ``f_enc`` step: proj (N, L1) = :meth:`feat_proj` of the frame, y_prev (N, D_y), state (h, c)
        (N, H); ``w_state``: :meth:`state_weight` (taken here when None)."""
        w_state = self.state_weight() if w_state is None else w_state
        e = torch.relu(proj + nn.functional.linear(state[0], w_state))
        e = self.f_hand[2:](e)
        inp = torch.cat([e, y_prev], dim=1) if self.config.autoregressive else e
        return self.cell(inp, state)

    def encode_sequences(self, feat: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Run ``f_enc`` over sequences with their true twists: feat (N, T, F), y (N, T, D_y) -> h (N, T, H)."""
        return self.encode_prev(feat, _shift(y))

    def encode_prev(self, feat: torch.Tensor, y_prev: torch.Tensor, trace: Trace | None = None) -> torch.Tensor:
        """Run ``f_enc`` given the twist fed back at each step: feat (N, T, F), y_prev (N, T, D_y) -> h (N, T, H).

        The same function as :meth:`cell_step` over the steps (:mod:`cchp.recurrence`, with the
        parts that do not depend on h taken for all steps here). ``trace``: this run's activations
        when already computed (:func:`cchp.teacher.fed_twists`); only the backward then steps.
        """
        cell, e_dim = self.cell, self.config.f_hand[-1]
        gates_in = cell.bias_ih + cell.bias_hh
        if self.config.autoregressive:
            gates_in = nn.functional.linear(y_prev, cell.weight_ih[:, e_dim:], gates_in)
        else:
            gates_in = gates_in.expand(*feat.shape[:2], gates_in.shape[0])
        hand = [(m.weight, m.bias) for m in self.f_hand[2:] if isinstance(m, nn.Linear)]
        return encoder_recurrence(self.feat_proj(feat), gates_in, torch.cat([self.state_weight(), cell.weight_hh]),
                                  cell.weight_ih[:, :e_dim], hand, trace)

    def latent(self, h: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked mean of ``[h, y]`` over axis 1 -> ``f_phi`` -> (mu, std), each (B, D_z)."""
        m = mask.unsqueeze(-1)
        return self.latent_of_mean((torch.cat([h, y], dim=-1) * m).sum(1) / m.sum(1).clamp_min(1.0))

    def latent_of_mean(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``f_phi`` of the mean ``[h, y]`` (B, H + D_y) -> (mu, std), each (B, D_z)."""
        g = self.f_phi(s)
        return self.z_mu(g), 0.1 + 0.9 * torch.sigmoid(self.z_std(g))

    def keys_of(self, h: torch.Tensor) -> torch.Tensor:
        return self.key(h) if self.key is not None else h

    # ridge read-out --------------------------------------------------------------
    def ridge_features(self, feat: torch.Tensor) -> torch.Tensor:
        """Causal linear features of the hand alone: feat (N, T, F) -> phi (N, T, R + 1), a trailing 1.

        phi_t is one learned linear map of the frames t, t - s, ..., t - (taps - 1) s
        (s = ``ridge_stride``; frames before the clip count as the train mean, 0):
        each frame is projected to ``ridge_in`` values, then a causal dilated
        convolution mixes the taps (4.5x cheaper than one map of all 9 x 198).
        """
        pad = self.config.ridge_reach - 1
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
        eye = torch.eye(gram.shape[-1], dtype=gram.dtype)
        g, c = gram * inv_n, cross * inv_n
        if self.ridge_w0 is None:
            return torch.linalg.solve(g + lam * eye, c)
        w0 = self.ridge_w0.to(gram.dtype)
        return w0 + torch.linalg.solve(g + lam * eye, c - g @ w0)

    def ridge_readout(self, feat: torch.Tensor, ctx: Encoded) -> torch.Tensor | None:
        """The ridge's prediction for a target from its hand alone: feat (B, T, F) -> (B, T, D_y) (None: off)."""
        if self.ridge is None:
            return None
        return torch.bmm(self.ridge_features(feat), ctx.ridge_w)

    # decoder -----------------------------------------------------------------
    def attend(self, q: torch.Tensor, ctx: Encoded) -> tuple[torch.Tensor, torch.Tensor]:
        """q (B, Dk) over ctx keys -> (r (B, D_y), weights (B, L))."""
        kt, bias = attention_parts(ctx)
        return self._attend(q, kt, bias, ctx.y)

    @staticmethod
    def _attend(q: torch.Tensor, kt: torch.Tensor, bias: torch.Tensor, values: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Scaled dot-product attention of q (B, Dk) given :func:`attention_parts` -> (r (B, D_y), w (B, L))."""
        scores = torch.baddbmm(bias, q[:, None, :] / math.sqrt(q.shape[-1]), kt)
        w = torch.softmax(scores, dim=2)
        return torch.bmm(w, values)[:, 0], w[:, 0]

    def head(self, r: torch.Tensor, h: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """f_y: read-outs r (B, n_read) (attention's, then the ridge's when on), h (B, H), z (B, D_z)
        -> mean, std (B, D_y)."""
        out = self.f_y(torch.cat([r, h, z], dim=1))
        mean = out[..., 0] + r[:, -self.config.d_y:] if self.ridge_residual else out[..., 0]
        return mean, self.config.min_std + nn.functional.softplus(out[..., 1])

    def decode(self, feat: torch.Tensor, ctx: Encoded, z: torch.Tensor, y_true: torch.Tensor | None = None,
               p_tf: float = 0.0, generator: torch.Generator | None = None, return_attention: bool = False
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Decode a target: feat (B, T, F), z (B, D_z) -> mean, std (B, T, D_y) [, attention (B, T, L)].

        With ``y_true`` (B, T, D_y), the previous twist fed back at step t is
        the true one with probability ``p_tf`` (teacher forcing), else the
        model's own (detached) mean; without it, always the model's own.
        """
        if not self.config.autoregressive:  # RANP: outputs do not feed back, so attend and predict all steps at once
            b, t_len, _ = feat.shape
            return self._decode_parallel(feat, feat.new_zeros(b, t_len, self.config.d_y), ctx, z, return_attention)
        mu, sd, att, _ = self._decode_loop(feat, ctx, z, y_true, p_tf, generator, return_attention)
        return mu, sd, att

    def _decode_loop(self, feat, ctx: Encoded, z, y_true, p_tf, generator, return_attention):
        """The step-by-step autoregressive decoder; also returns the fed-back twists (B, T, D_y).

        (Training makes its fed-back twists with :func:`cchp.teacher.fed_twists`, the same values
        without grad and faster.)
        """
        b, t_len, _ = feat.shape
        c = self.config
        state = (feat.new_zeros(b, c.hidden), feat.new_zeros(b, c.hidden))
        y_prev = feat.new_zeros(b, c.d_y)
        means, stds, atts, fed = [], [], [], []
        proj = self.feat_proj(feat)
        kt, bias = attention_parts(ctx)
        rl = self.ridge_readout(feat, ctx)
        forcing = y_true is not None and p_tf > 0
        w_state = self.state_weight()
        for t, p_t in enumerate(proj.unbind(1)):
            fed.append(y_prev)
            state = self.cell_step(p_t, y_prev, state, w_state)
            use = torch.rand(b, 1, generator=generator) < p_tf if forcing else None
            r, w = self._attend(self.keys_of(state[0]), kt, bias, ctx.y)
            mu, sd = self.head(_read(r, rl, t), state[0], z)
            means.append(mu)
            stds.append(sd)
            if return_attention:
                atts.append(w)
            y_prev = mu.detach() if use is None else torch.where(use, y_true[:, t], mu.detach())
        att = torch.stack(atts, dim=1) if return_attention else None
        return torch.stack(means, 1), torch.stack(stds, 1), att, torch.stack(fed, 1)

    def _decode_parallel(self, feat: torch.Tensor, y_prev: torch.Tensor, ctx: Encoded, z: torch.Tensor,
                         return_attention: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """All steps at once given the twists fed back, y_prev (B, T, D_y) (zeros for RANP)."""
        return self._heads_parallel(self.encode_prev(feat, y_prev), ctx, z, return_attention,
                                    self.ridge_readout(feat, ctx))

    def _heads_parallel(self, h: torch.Tensor, ctx: Encoded, z: torch.Tensor, return_attention: bool,
                        rl: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Attention and heads for all steps of decoder states h (B, T, H) (and the ridge read-out rl
        (B, T, D_y) when on) -> mean, std (B, T, D_y) [, weights]."""
        b, t_len, _ = h.shape
        q = self.keys_of(h)
        kt, bias = attention_parts(ctx)
        w = torch.softmax(torch.baddbmm(bias, q / math.sqrt(q.shape[-1]), kt), dim=2)
        r = torch.bmm(w, ctx.y)
        if rl is not None:
            r = torch.cat([r, rl], dim=-1)
        zz = z[:, None, :].expand(b, t_len, z.shape[-1])
        mu, sd = self.head(r.reshape(b * t_len, -1), h.reshape(b * t_len, -1), zz.reshape(b * t_len, -1))
        shape = (b, t_len, self.config.d_y)
        return mu.reshape(shape), sd.reshape(shape), (w if return_attention else None)

    # whole model ---------------------------------------------------------------
    def encode_context(self, feat: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> Encoded:
        """Context clips feat (B, K, Tc, F), y (B, K, Tc, D_y), mask (B, K, Tc) -> :class:`Encoded`."""
        b, k, tc, f = feat.shape
        h = self.encode_sequences(feat.reshape(b * k, tc, f), y.reshape(b * k, tc, -1))
        enc = self._pack(h.reshape(b, k * tc, -1), y.reshape(b, k * tc, -1), mask.reshape(b, k * tc))
        if self.ridge is not None:
            gram, cross = self.ridge_moments(feat.reshape(b * k, tc, f), y.reshape(b * k, tc, -1),
                                             mask.reshape(b * k, tc))
            n = mask.reshape(b, -1).sum(1)
            enc.ridge_w = self.ridge_solve(gram.reshape(b, k, *gram.shape[1:]).sum(1),
                                           cross.reshape(b, k, *cross.shape[1:]).sum(1), n)
        return enc

    def _pack(self, h: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> Encoded:
        return Encoded(h, self.keys_of(h), y, mask, self.latent(h, y, mask))

    def loss(self, batch: dict[str, torch.Tensor], p_tf: float, generator: torch.Generator | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
        """Negative ELBO per target step (and its terms) of a training batch (:func:`cchp.data.make_batch`).

        The same value and gradients as encoding the context and the targets,
        drawing z from the posterior and running :meth:`decode` with teacher
        forcing, computed in four passes: (1) one recurrent pass over the pool
        clips and the targets with their true twists (contexts, posterior, z);
        (2) without grad, the twists the decoder feeds back (the draws of
        :meth:`decode`), keeping the recurrence's activations under them;
        (3) the recurrence over the targets with the fed-back twists, its
        forward taken from (2), so only its backward steps; (4) attention
        and heads for all steps at once.
        """
        pf, py, tf, ty, tm = batch["pool_feat"], batch["pool_y"], batch["feat"], batch["y"], batch["mask"]
        n_pool, t_len = pf.shape[0], tf.shape[1]
        length = max(pf.shape[1], t_len)
        h = self.encode_prev(torch.cat([_pad_t(pf, length), _pad_t(tf, length)]),
                             _shift(torch.cat([_pad_t(py, length), _pad_t(ty, length)])))
        ctx, post = self._context_and_posterior(h, batch)
        eps = torch.randn(post[0].shape, generator=generator)
        z = post[0] + post[1] * eps
        if self.config.autoregressive:
            with torch.no_grad():
                fed, trace = fed_twists(self, tf, ctx, z, ty, p_tf, generator, keep=True)
            h_dec = self.encode_prev(tf, fed, trace)
        else:  # RANP: the cell takes no twist, so the decoder's target states are the encoder's
            h_dec = h[n_pool:, :t_len]
        mu, sd, _ = self._heads_parallel(h_dec, ctx, z, False, self.ridge_readout(tf, ctx))
        nll = (0.5 * ((ty - mu) / sd) ** 2 + torch.log(sd) + 0.5 * math.log(2 * math.pi)).sum(-1)
        steps = tm.sum().clamp_min(1.0)
        nll_step = (nll * tm).sum() / steps
        kl = gaussian_kl(post, ctx.prior).sum() / steps
        total = nll_step + self.config.kl_weight * kl
        mse = (((ty - mu) ** 2).sum(-1) * tm).sum() / steps
        return total, {"loss": float(total.detach()), "nll": float(nll_step.detach()), "kl": float(kl.detach()),
                       "mse": float(mse.detach())}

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
        keys = self.keys_of(h_p)[safe].reshape(b, k * tc, -1)
        y_c = py[safe].reshape(b, k * tc, -1)
        m_c = (pm[safe] * valid[:, :, None]).reshape(b, k * tc)
        clip_sum = (torch.cat([h_p, py], dim=-1) * pm[..., None]).sum(1)  # (P, H + D_y)
        c_sum = (clip_sum[safe] * valid[..., None]).sum(1)
        c_n = (pm.sum(1)[safe] * valid).sum(1)
        prior = self.latent_of_mean(c_sum / c_n.clamp_min(1.0)[:, None])
        enc = Encoded(None, keys, y_c, m_c, prior)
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


def _read(r: torch.Tensor, rl: torch.Tensor | None, t: int) -> torch.Tensor:
    """Step t's read-outs: attention's r (N, D_y), then the ridge's rl[:, t] when on -> (N, n_read)."""
    return r if rl is None else torch.cat([r, rl[:, t]], dim=1)


def _shift(y: torch.Tensor) -> torch.Tensor:
    """The twist fed back at each step when it is the true one: y (N, T, D) -> zeros then y[:, :-1]."""
    return torch.cat([y.new_zeros(y.shape[0], 1, y.shape[2]), y[:, :-1]], dim=1)


def attention_parts(ctx: Encoded) -> tuple[torch.Tensor, torch.Tensor]:
    """Keys transposed (B, Dk, L) and the additive mask (B, 1, L) (0 on valid steps, -inf on padding)."""
    bias = torch.zeros_like(ctx.mask).masked_fill(ctx.mask <= 0, float("-inf"))
    return ctx.keys.transpose(1, 2), bias[:, None, :]


def gaussian_kl(q: tuple[torch.Tensor, torch.Tensor], p: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians given as (mu, std) (B, D) -> (B,)."""
    (mq, sq), (mp, sp) = q, p
    return (torch.log(sp / sq) + (sq**2 + (mq - mp) ** 2) / (2 * sp**2) - 0.5).sum(-1)


def _pad_t(x: torch.Tensor, length: int) -> torch.Tensor:
    """Zero-pad axis 1 of x (N, T, ...) to ``length``."""
    if x.shape[1] == length:
        return x
    pad = x.new_zeros(x.shape[0], length - x.shape[1], *x.shape[2:])
    return torch.cat([x, pad], dim=1)



def context_batch(context, norm, rate_hz: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A context (list of (x (n, 21, 3), y (n, 6)) clips) -> normalised (1, K, Tc, F), (1, K, Tc, 6), (1, K, Tc)."""
    from cchp.data import pad_stack
    from cchp.features import clip_features

    clips = check_context(context)
    f, m = pad_stack([norm.feat(clip_features(x, rate_hz)) for x, _ in clips])
    y, _ = pad_stack([norm.y_in(y) for _, y in clips])
    return torch.from_numpy(f)[None], torch.from_numpy(y)[None], torch.from_numpy(m)[None]


def check_context(context) -> list[tuple]:
    """Validate a context: a non-empty sequence of (x (n, 21, 3), y (n, 6) finite) pairs."""
    import numpy as np

    if context is None or len(context) == 0:
        raise DataError("this model needs a context: a list of (x, y) clips of the user")
    out = []
    for i, item in enumerate(context):
        try:
            x, y = item
        except (TypeError, ValueError) as e:
            raise DataError(f"context item {i} must be an (x, y) pair") from e
        x = np.asarray(x, np.float32)
        y = np.asarray(y, np.float32)
        if x.ndim != 3 or x.shape[1:] != (21, 3) or y.shape != (x.shape[0], 6) or x.shape[0] < 1:
            raise DataError(f"context clip {i}: x must be (n, 21, 3) and y (n, 6), got {x.shape} and {y.shape}")
        if not np.all(np.isfinite(y)):
            raise DataError(f"context clip {i}: y must be finite")
        out.append((x, y))
    return out


class NetTwistModel:
    """CCHP or RANP behind the model contract (:mod:`cchp.contract`), with its normalisation.

    ``predict`` is deterministic: z is the mean of q(z | C) and the decoder
    feeds back its own mean prediction. ``stepper(context, z_mode)`` gives the
    real-time numpy stepper (:class:`cchp.policy.NetStepper`).
    """

    uses_context = True

    def __init__(self, name: str, net: CCHPNet, norm, rate_hz: float = 30.0, meta: dict | None = None) -> None:
        self.name, self.net, self.norm, self.rate_hz = name, net, norm, float(rate_hz)
        self.meta = dict(meta or {})
        self.net.eval()

    @classmethod
    def fresh(cls, name: str, config: CCHPConfig, norm=None, rate_hz: float = 30.0) -> "NetTwistModel":
        from cchp.data import Normaliser

        return cls(name, CCHPNet(config), norm or Normaliser.identity(config.n_features), rate_hz)

    @property
    def config(self) -> CCHPConfig:
        return self.net.config

    @torch.no_grad()
    def encode(self, context) -> Encoded:
        """Encode a context once: (1, L) keys/values and the prior q(z | C)."""
        f, y, m = context_batch(context, self.norm, self.rate_hz)
        return self.net.encode_context(f, y, m)

    @torch.no_grad()
    def predict_full(self, x, context, z: torch.Tensor | None = None) -> dict:
        """x (n, 21, 3) -> {"mean" (n, 6), "std" (n, 6) in m/s rad/s, "attention" (n, L), "z" (D_z,)}."""
        import numpy as np

        from cchp.features import check_keypoints, clip_features

        x = check_keypoints(x, "x").astype(np.float32)
        ctx = self.encode(context)
        z = ctx.prior[0] if z is None else z.reshape(1, -1)
        f = torch.from_numpy(self.norm.feat(clip_features(x, self.rate_hz)))[None]
        mu, sd, att = self.net.decode(f, ctx, z, return_attention=True)
        return {"mean": self.norm.y_out(mu[0].numpy()), "std": self.norm.y_out(sd[0].numpy()),
                "attention": att[0].numpy(), "z": z[0].numpy()}

    def predict(self, x, context=None):
        """Whole clip: (n, 21, 3) keypoints (m, world) -> (n, 6) mean twist (m/s, rad/s, world)."""
        return self.predict_full(x, context)["mean"]

    def stepper(self, context=None, z_mode: str = "mean", seed: int = 0):
        from cchp.policy import NetStepper

        return NetStepper(self, context, z_mode=z_mode, seed=seed)


def CCHP(config: CCHPConfig | None = None) -> NetTwistModel:  # noqa: N802 (the paper's name)
    """The paper-sized CCHP with its default config, untrained, behind the model contract.

    Train it with :func:`cchp.train.train` (``cchp train``); until then its
    normalisation is the identity.
    """
    cfg = config or CCHPConfig()
    if not cfg.autoregressive:
        raise DataError("CCHP has autoregressive=True (autoregressive=False is RANP)")
    return NetTwistModel.fresh("cchp", cfg)


def RANP(config: CCHPConfig | None = None) -> NetTwistModel:  # noqa: N802
    """RANP: CCHP without the y_{t-1} input (no temporal dependence between the outputs)."""
    cfg = config or CCHPConfig(autoregressive=False)
    if cfg.autoregressive:
        raise DataError("RANP has autoregressive=False")
    return NetTwistModel.fresh("ranp", cfg)


def predict_many(model: NetTwistModel, xs, contexts, batch_size: int = 32) -> list:
    """Batched :meth:`NetTwistModel.predict`: xs list of (n_i, 21, 3), contexts list of lists of clips
    (objects with ``id``, ``x``, ``y``, ``features``, e.g. :class:`cchp.data.ClipArrays`) -> list of (n_i, 6)."""
    import numpy as np

    from cchp.data import ClipArrays, make_batch
    from cchp.features import check_keypoints

    out = []
    for s in range(0, len(xs), batch_size):
        chunk = [check_keypoints(x, "x").astype(np.float32) for x in xs[s:s + batch_size]]
        targets = [ClipArrays(f"target{s + i}", "", "", x, np.zeros((x.shape[0], 6), np.float32), model.rate_hz)
                   for i, x in enumerate(chunk)]
        batch = make_batch(targets, contexts[s:s + batch_size], model.norm)
        with torch.no_grad():
            from cchp.train import predict_batch

            mu = predict_batch(model.net, batch).numpy()
        out += [model.norm.y_out(mu[i, : x.shape[0]]) for i, x in enumerate(chunk)]
    return out
