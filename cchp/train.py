"""Training: Adam, seeded batches, teacher-forcing schedule, early stopping, checkpoints, resume, DDP.

One function, :func:`train`, serves ``cchp train`` and the tests. It runs the
same under ``torchrun`` (``WORLD_SIZE`` > 1): DistributedDataParallel with
gloo on CPU (nccl on GPU), each rank drawing its own seeded batches, all
ranks validating on the same fixed batch (so their early-stopping decisions
agree without a broadcast) and rank 0 writing the checkpoint.

The checkpoint (``out``) always holds the best-so-far weights; its
``train_state`` holds the current weights, the optimizer, the step, the
samplers' random state and the early-stopping counters, so that ``resume``
continues an interrupted run where its last checkpoint left it.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError, UsageError

MODELS = ("cchp", "ranp", "lstm", "mc")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved in the checkpoint).

    p_TF schedule: ``p_tf_start`` for ``p_tf_hold_steps`` steps, then linear to
    ``p_tf_end`` over ``p_tf_decay_steps`` steps (the paper's main model:
    0.9, 600 steps, then falling; the paper does not say how fast, 300 steps
    here, which leaves 600 of the default 1500 free-running, docs/model.md);
    a constant p_TF has ``p_tf_end == p_tf_start``.
    ``remap_p``: probability a user's twists are axis-remapped in a batch
    (:mod:`cchp.data`; CCHP and RANP only; 0.5 by default since the ridge
    read-out, chosen on a development set, docs/model.md; 0 = the paper).
    ``match_self``: :class:`cchp.data.SamplerConfig` (training batches only,
    never validation; on by default since round 6, chosen on a development
    set, docs/model.md; False = the paper's sampler).
    """

    model: str = "cchp"
    lr: float = 5e-4
    batch_size: int = 32
    max_steps: int = 1500
    max_minutes: float | None = None
    p_tf_start: float = 0.9
    p_tf_hold_steps: int = 600
    p_tf_end: float = 0.0
    p_tf_decay_steps: int = 300
    p_match: float = 0.5
    match_self: bool = True
    context_clips: int = 6
    noise_var: float = 1e-6
    remap_p: float = 0.5
    val_fraction: float = 0.1
    val_every: int = 50
    patience: int = 8
    checkpoint_every: int = 50
    grad_clip: float = 10.0
    seed: int = 0
    threads: int | None = None
    model_overrides: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise UsageError(f"--model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if not (self.lr > 0 and self.batch_size >= 1 and self.max_steps >= 1):
            raise UsageError("lr must be > 0, batch size and max steps >= 1")
        for name in ("p_tf_start", "p_tf_end", "p_match", "remap_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise UsageError(f"{name} must be in [0, 1]")
        if min(self.p_tf_hold_steps, self.p_tf_decay_steps) < 0 or self.val_every < 1 or self.patience < 1:
            raise UsageError("schedule steps must be >= 0, val_every and patience >= 1")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise UsageError("max_minutes must be > 0")
        if self.threads is not None and self.threads < 1:
            raise UsageError("--threads must be >= 1")

    def p_tf(self, step: int) -> float:
        """Teacher-forcing probability at optimiser step ``step`` (0-based)."""
        if step < self.p_tf_hold_steps or self.p_tf_decay_steps == 0:
            return self.p_tf_start
        frac = min(1.0, (step - self.p_tf_hold_steps) / self.p_tf_decay_steps)
        return self.p_tf_start + frac * (self.p_tf_end - self.p_tf_start)

    def schedule_end(self) -> int:
        """First step at which p_TF is constant: early stopping counts only from here.

        While p_TF still falls, a model that copies the fed-back truth looks
        worse free-running than it will be (the paper's p_TF = 0.9 row), so
        validations then update the best weights but never stop the run.
        Models without fed-back twists (RANP, LSTM) and constant p_TF: 0.
        """
        if self.model != "cchp" or self.p_tf_end == self.p_tf_start or self.p_tf_decay_steps == 0:
            return 0
        return self.p_tf_hold_steps + self.p_tf_decay_steps

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TrainResult:
    model: object
    history: list[dict]
    best_val: float
    steps: int
    seconds: float
    stopped: str


def build_model(config: TrainConfig, norm, rate_hz: float, ref_steps: float | None = None):
    """A fresh model of ``config.model`` with the train normalisation; ``ref_steps``: the training
    contexts' typical length in steps, for ``CCHPConfig.ridge_ref_steps`` unless the overrides set it."""
    from cchp.baselines import LSTMConfig, LSTMTwistModel
    from cchp.model import CCHPConfig, NetTwistModel

    over = dict(config.model_overrides)
    if config.model in ("cchp", "ranp"):
        if over.get("ridge_dim", CCHPConfig.ridge_dim) and "ridge_ref_steps" not in over:
            over["ridge_ref_steps"] = ref_steps
        cfg = CCHPConfig(**{**over, "autoregressive": config.model == "cchp"})
        return NetTwistModel.fresh(config.model, cfg, norm, rate_hz)
    return LSTMTwistModel.fresh(LSTMConfig(**over), norm, rate_hz)


def val_mse(net, batch: dict) -> float:
    """Mean squared error per target step (normalised units) of free-running predictions on ``batch``."""
    import torch

    with torch.no_grad():
        if hasattr(net, "encode_sequences"):
            mu = predict_batch(net, batch)
        else:
            mu = net(batch["feat"])[0]
        m = batch["mask"]
        return float((((batch["y"] - mu) ** 2).sum(-1) * m).sum() / m.sum().clamp_min(1.0))


def predict_batch(net, batch: dict):
    """CCHP/RANP free-running means (B, T, D_y) with z the mean of q(z | C), for a pooled batch."""
    ctx, _, _ = net.pooled_context(net.encode_sequences(batch["pool_feat"], batch["pool_y"]), batch)
    return net.decode(batch["feat"], ctx, ctx.prior[0])[0]


class _LossModule:
    """Makes ``net.loss`` the forward of a module, so DDP can wrap it."""

    @staticmethod
    def wrap(net):
        from torch import nn

        class LossOf(nn.Module):
            def __init__(self, inner):
                super().__init__()
                self.inner = inner

            def forward(self, batch, p_tf, generator):
                return self.inner.loss(batch, p_tf, generator)

        return LossOf(net)


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def _init_dist(world: int):
    import torch
    import torch.distributed as dist

    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist


def train(data, config: TrainConfig, out: str | Path | None = None, resume: bool = False,
          show_progress: bool = True) -> TrainResult:
    """Train ``config.model`` on ``data`` (a :class:`cchp.data.SplitData`); checkpoint to ``out``."""
    import torch

    from cchp import checkpoint
    from cchp.baselines import MotionCloning
    from cchp.data import ContextSampler, Normaliser, SamplerConfig, validation_split

    t0 = time.monotonic()
    if config.threads:
        torch.set_num_threads(config.threads)
    fit, val = validation_split(data.train, config.val_fraction, config.seed)
    meta = {"dataset": {**data.hashes, "split_name": data.split.name}, "train": config.to_dict()}
    if config.model == "mc":
        mc = MotionCloning.fit(data.train, rate_hz=data.rate_hz)
        if out is not None:
            checkpoint.save(out, mc, meta=meta)
        return TrainResult(mc, [], math.nan, 0, time.monotonic() - t0, "fitted")
    rank, world = _dist_info()
    dist = _init_dist(world)
    torch.manual_seed(config.seed)
    norm = Normaliser.fit(data.train)
    # a training context's typical length: the prior of the ridge read-out is worth that many steps
    ref_steps = config.context_clips * float(np.median([c.y.shape[0] for c in fit]))
    model = build_model(config, norm, data.rate_hz, ref_steps)
    net = model.net
    scfg = SamplerConfig(config.p_match, config.context_clips, config.batch_size, config.noise_var)
    # twist remapping only teaches models that read a context (an LSTM would just see noise)
    remap = replace(scfg, remap_p=config.remap_p if config.model in ("cchp", "ranp") else 0.0,
                    match_self=config.match_self)
    sampler = ContextSampler(fit, data.train, norm, remap, seed=config.seed * 1000 + rank)
    if (config.model in ("cchp", "ranp") and rank == 0 and config.p_match > 0 and not config.match_self
            and sampler.match_share() == 0):
        from cchp.core.console import log

        log(f"warning: no train clip shares its label with another train clip of its user, so p_M "
            f"({config.p_match:g}) cannot put the target's motion in a training context and has no effect "
            f"(--match-self 1 lets the target clip itself be the matching clip)")
    val_batch = (ContextSampler(val, fit, norm, scfg, seed=config.seed + 99).batch(max(len(val), 8), noise=False)
                 if val else None)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed * 1000 + rank)
    state = {"step": 0, "best": math.inf, "bad": 0, "history": [], "best_state": None}
    if resume and out is not None and Path(out).exists():
        state = _restore(Path(out), net, opt, sampler, gen, config)
    loss_mod = _LossModule.wrap(net)
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        loss_mod = DistributedDataParallel(loss_mod)
    stopped = "max_steps"
    bar = _bar(config.max_steps, state["step"], show_progress and rank == 0)
    try:
        while state["step"] < config.max_steps:
            if config.max_minutes and (time.monotonic() - t0) > 60 * config.max_minutes:
                stopped = "time_budget"
                break
            net.train()
            step = state["step"]
            loss, terms = loss_mod(sampler.batch(), config.p_tf(step), gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
            opt.step()
            state["step"] = step + 1
            terms["p_tf"] = config.p_tf(step)
            bar.update(1)
            bar.set_postfix({k: f"{v:.3g}" for k, v in terms.items()})
            if state["step"] % config.val_every == 0 or state["step"] == config.max_steps:
                net.eval()
                v = val_mse(net, val_batch) if val_batch is not None else terms["mse"]
                state["history"].append({"step": state["step"], **terms, "val_mse": v,
                                         "seconds": time.monotonic() - t0})
                if show_progress and rank == 0 and not sys.stderr.isatty():
                    from cchp.core.console import log

                    log(f"step {state['step']}: " + " ".join(f"{k} {v_:.4g}" for k, v_ in terms.items())
                        + f" val_mse {v:.4g}")
                if v < state["best"]:
                    state["best"], state["bad"] = v, 0
                    state["best_state"] = copy.deepcopy(net.state_dict())
                elif state["step"] > config.schedule_end():
                    state["bad"] += 1
            if out is not None and rank == 0 and state["step"] % config.checkpoint_every == 0:
                _save(out, model, meta, state, opt, sampler, gen, finished=False)
            if state["bad"] >= config.patience:
                stopped = "early_stop"
                break
    except KeyboardInterrupt:
        if out is not None and rank == 0:  # keep what was learnt: `--resume` continues from here
            _save(out, model, meta, state, opt, sampler, gen, finished=False)
        raise
    finally:
        bar.close()
    if state["best_state"] is not None:
        net.load_state_dict(state["best_state"])
    net.eval()
    if out is not None and rank == 0:
        _save(out, model, meta, state, opt, sampler, gen, finished=True)
    if world > 1:
        dist.barrier()
    return TrainResult(model, state["history"], state["best"], state["step"], time.monotonic() - t0, stopped)


def _bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="train", unit="step", file=sys.stderr,
                disable=not (enabled and sys.stderr.isatty()), leave=False, dynamic_ncols=True)


def _save(out, model, meta, state, opt, sampler, gen, finished: bool) -> None:
    from cchp import checkpoint

    current = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    best = state["best_state"] or current
    train_state = {"step": state["step"], "best": state["best"], "bad": state["bad"], "history": state["history"],
                   "current": current, "optimizer": opt.state_dict(), "finished": finished,
                   "sampler_rng": sampler.rng.bit_generator.state, "torch_gen": gen.get_state()}
    live = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    model.net.load_state_dict(best)
    try:
        checkpoint.save(out, model, meta=meta, train_state=train_state)
    finally:
        model.net.load_state_dict(live)


def _restore(out: Path, net, opt, sampler, gen, config: TrainConfig) -> dict:
    from cchp import checkpoint

    doc = checkpoint.read(out)
    ts = doc.get("train_state")
    if not ts:
        raise DataError(f"{out} has no training state to resume from")
    if doc["meta"].get("train", {}).get("model") != config.model:
        raise DataError(f"{out} is a {doc['model']} checkpoint; cannot resume it as {config.model}")
    if config.model in ("cchp", "ranp"):
        from cchp.model import CCHPConfig

        # the run goes on with the prior weight it started with (a run begun before round 8 has none)
        saved = CCHPConfig.from_dict(doc["config"]).ridge_ref_steps
        net.config = replace(net.config, ridge_ref_steps=saved)
    net.load_state_dict(ts["current"])
    opt.load_state_dict(ts["optimizer"])
    sampler.rng.bit_generator.state = ts["sampler_rng"]
    gen.set_state(ts["torch_gen"])
    return {"step": int(ts["step"]), "best": float(ts["best"]), "bad": int(ts["bad"]),
            "history": list(ts["history"]), "best_state": doc["state_dict"]}
