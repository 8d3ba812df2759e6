"""Training: Adam, seeded batches, teacher-forcing schedule, early stopping, checkpoints, resume, DDP.

One function, :func:`train`, serves ``cchp train`` and the tests. It runs the
same under ``torchrun`` (``WORLD_SIZE`` > 1): DistributedDataParallel with
gloo on CPU (nccl on GPU), each rank drawing its own seeded batches, all
ranks validating on the same fixed batch (so their early-stopping decisions
agree without a broadcast) and rank 0 writing the checkpoint.

The checkpoint (``out``) always holds the best-so-far weights; its
``train_state`` holds the current weights, the optimizer, the step, the
samplers' random state and the early-stopping counters, so that ``resume``
continues an interrupted run where its last checkpoint left it. What model
a name trains, and how, comes from the registry (:data:`cchp.model.REGISTRY`).
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from torch import nn

from cchp.checkpoint.file import model_from_doc, read, save
from cchp.core.console import log
from cchp.core.errors import DataError
from cchp.features.clips import Normaliser
from cchp.data.split import validation_split
from cchp.model.registry import model_spec
from cchp.model.settings import plain
from cchp.model.threads import one_thread
from cchp.training.config import TrainConfig
from cchp.training.sampler import ContextSampler


@dataclass
class TrainResult:
    """A finished run: the trained model (best weights), the validation history (one dict per validation),
    the best validation MSE (normalised units; nan for a fitted model), steps taken, wall seconds, and why
    it stopped (``max_steps``, ``early_stop``, ``time_budget`` or ``fitted``)."""

    model: object
    history: list[dict]
    best_val: float
    steps: int
    seconds: float
    stopped: str


def val_mse(net, batch: dict) -> float:
    """Mean squared error per target step (normalised units) of free-running predictions on ``batch``."""
    with torch.no_grad():
        mu = net.predict_batch(batch)
        m = batch["mask"]
        return float((((batch["y"] - mu) ** 2).sum(-1) * m).sum() / m.sum().clamp_min(1.0))


class LossModule(nn.Module):
    """Makes a net's ``loss`` the forward of a module, so DDP can wrap it."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner: Any = inner  # a net with a loss method

    def forward(self, batch: dict, p_tf: float, generator: torch.Generator):
        """The inner net's ``loss(batch, p_tf, generator)``: (loss per target step, its terms)."""
        return self.inner.loss(batch, p_tf, generator)


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def _init_dist(world: int) -> None:
    if world > 1:
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")


@dataclass
class _Run:
    """One gradient-step training in progress: the model, its sampler and validation batch, the optimiser,
    the torch generator, the module the steps call (DDP-wrapped under torchrun), and the counters."""

    model: Any  # the registry's model (its net trains)
    meta: dict
    sampler: ContextSampler
    val_batch: dict | None
    opt: torch.optim.Optimizer
    gen: torch.Generator
    loss_mod: nn.Module
    state: dict
    rank: int
    world: int


def train(data, config: TrainConfig, out: str | Path | None = None, resume: bool = False,
          show_progress: bool = True, row: str | None = None, recipe: str | None = None,
          init: str | Path | None = None) -> TrainResult:
    """Train ``config.model`` on ``data`` (a :class:`cchp.data.SplitData`); checkpoint to ``out``.

    ``row``: the registry name the run trains (recorded in the checkpoint; default the architecture);
    ``recipe``: the recipe its config came from (recorded in ``meta``); ``init``: a checkpoint to start
    from (fine-tuning, :func:`_initial_model`) instead of fresh weights. What differs between models is the
    registry entry's (:class:`cchp.model.ModelSpec`: fitted in closed form or built, and the sampler it
    trains with); the loop is the same for every model.
    """
    t0 = time.monotonic()
    if config.threads:
        torch.set_num_threads(config.threads)
    spec = model_spec(config.model)
    meta = {"dataset": {**data.hashes, "split_name": data.split.name}, "train": config.to_dict(), "recipe": recipe}
    if init is not None:
        if resume:
            raise DataError("a resumed run goes on from its own weights: resume without an initial checkpoint")
        if not spec.trains:
            raise DataError(f"{config.model} is fitted in closed form, not trained: it has no weights to start from")
    if not spec.trains:
        model = spec.fit(data.train, data.rate_hz)
        if out is not None:
            save(out, model, meta=meta, row=row)
        return TrainResult(model, [], math.nan, 0, time.monotonic() - t0, "fitted")
    with threadpool_limits(limits=1, user_api="blas"):  # numpy's small feature products: threads only cost
        run = _start(spec, data, config, out, resume, meta, init)
        bar = _bar(config.max_steps, run.state["step"], show_progress and run.rank == 0)
        try:
            stopped = _steps(run, config, out, row, bar, show_progress, t0)
        except KeyboardInterrupt:
            if out is not None and run.rank == 0:  # keep what was learnt: `--resume` continues from here
                _save(out, run, finished=False, row=row)
            raise
        finally:
            bar.close()
        return _finish(run, out, row, stopped, t0)


def _start(spec, data, config: TrainConfig, out, resume: bool, meta: dict, init=None) -> _Run:
    """A fresh run, or the one ``out`` holds when ``resume``: model, samplers, optimiser, generator, state."""
    rank, world = _dist_info()
    _init_dist(world)
    torch.manual_seed(config.seed)
    fit, val = validation_split(data.train, config.val_fraction, config.seed)
    if init is not None:
        model = _initial_model(init, config, data.rate_hz, meta)
    else:
        # a training context's typical length: the prior of the ridge read-out is worth that many steps
        ref_steps = config.sampler.context_clips * float(np.median([c.y.shape[0] for c in fit]))
        model = spec.build(config.model_overrides, Normaliser.fit(data.train), data.rate_hz, ref_steps)
    saved = _resumable(Path(out), config) if resume and out is not None and Path(out).exists() else None
    if saved is not None:  # the run goes on with the model it started with (its config, its normaliser)
        model = model_from_doc(saved)
    net, norm = model.net, model.norm
    scfg = spec.training_sampler(config.sampler)
    sampler = ContextSampler(fit, data.train, norm, scfg, seed=config.seed * 1000 + rank)
    if rank == 0 and spec.uses_context:
        sampler.warn_if_no_match()
    # validation: the paper's sampler, no remapping (the same batch on every rank)
    vcfg = replace(config.sampler, remap_p=0.0, match_self=False)
    val_batch = (ContextSampler(val, fit, norm, vcfg, seed=config.seed + 99).batch(max(len(val), 8), noise=False)
                 if val else None)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed * 1000 + rank)
    state = {"step": 0, "best": math.inf, "bad": 0, "history": [], "best_state": None}
    if saved is not None:
        state = _restore(saved, net, opt, sampler, gen)
    loss_mod: nn.Module = LossModule(net)
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        loss_mod = DistributedDataParallel(loss_mod)
    return _Run(model, meta, sampler, val_batch, opt, gen, loss_mod, state, rank, world)


def _initial_model(init, config: TrainConfig, rate_hz: float, meta: dict):
    """The model a fine-tuning starts from: the checkpoint ``init``'s, with its settings and its normaliser
    (its weights were learnt on inputs scaled by it; a refitted one would move every input under them).
    DataError unless it is a checkpoint of the run's model, at the data's frame rate, with the run's model
    settings (those not given are the checkpoint's). ``meta`` records which file it was."""
    from cchp.core.files import file_sha256

    doc = read(init)
    if doc["model"] != config.model:
        raise DataError(f"{init} is a {doc['model']} checkpoint; cannot start a {config.model} training from it")
    model = model_from_doc(doc)
    if abs(model.rate_hz - rate_hz) > 1e-6:
        raise DataError(f"{init} was trained at {model.rate_hz:g} Hz; these clips are at {rate_hz:g} Hz")
    theirs = {k: plain(getattr(model.config, k, None)) for k in config.model_overrides}
    clash = {k: (v, theirs[k]) for k, v in plain(config.model_overrides).items() if theirs[k] != v}
    if clash:
        raise DataError(f"{init} has other model settings than this run: "
                        + ", ".join(f"{k} {a} (it has {b})" for k, (a, b) in sorted(clash.items())))
    meta["init"] = {"file": str(init), "file_sha256": file_sha256(Path(init)), "row": doc.get("row"),
                    "normaliser": "the initial checkpoint's"}
    return model


def _steps(run: _Run, config: TrainConfig, out, row, bar, show_progress: bool, t0: float) -> str:
    """Gradient steps until max_steps, the time budget or early stopping; why it stopped."""
    net, state = run.model.net, run.state
    while state["step"] < config.max_steps:
        if config.max_minutes and (time.monotonic() - t0) > 60 * config.max_minutes:
            return "time_budget"
        net.train()
        step = state["step"]
        run.opt.zero_grad(set_to_none=True)
        terms = _backward(run, run.sampler.batch(), config.p_tf(step))
        with one_thread():  # small tensors: under load a second thread only waits for the first
            torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
            run.opt.step()
        state["step"] = step + 1
        terms["p_tf"] = config.p_tf(step)
        bar.update(1)
        bar.set_postfix({k: f"{v:.3g}" for k, v in terms.items()})
        if state["step"] % config.val_every == 0 or state["step"] == config.max_steps:
            _validate(run, config, terms, show_progress, t0)
        if out is not None and run.rank == 0 and state["step"] % config.checkpoint_every == 0:
            _save(out, run, finished=False, row=row)
        if state["bad"] >= config.patience:
            return "early_stop"
    return "max_steps"


def _backward(run: _Run, batch: dict, p_tf: float) -> dict[str, float]:
    """The loss's gradients into the weights; its terms. A net that splits its batch over two threads
    (``backward_in_parts``) does so, except under DDP, whose hooks need the one forward and backward."""
    split = getattr(run.model.net, "backward_in_parts", None)
    if split is not None and run.world == 1:
        return split(batch, p_tf, run.gen)
    loss, terms = run.loss_mod(batch, p_tf, run.gen)
    loss.backward()
    return terms


def _validate(run: _Run, config: TrainConfig, terms: dict, show_progress: bool, t0: float) -> None:
    """One validation: the history's entry, the best weights so far, the early-stopping counter."""
    net, state = run.model.net, run.state
    net.eval()
    v = val_mse(net, run.val_batch) if run.val_batch is not None else terms["mse"]
    state["history"].append({"step": state["step"], **terms, "val_mse": v, "seconds": time.monotonic() - t0})
    if show_progress and run.rank == 0 and not sys.stderr.isatty():
        log(f"step {state['step']}: " + " ".join(f"{k} {v_:.4g}" for k, v_ in terms.items()) + f" val_mse {v:.4g}")
    if v < state["best"]:
        state["best"], state["bad"] = v, 0
        state["best_state"] = copy.deepcopy(net.state_dict())
    elif state["step"] > config.schedule_end():
        state["bad"] += 1


def _finish(run: _Run, out, row, stopped: str, t0: float) -> TrainResult:
    """The best weights back in the model, the final checkpoint, the result."""
    net, state = run.model.net, run.state
    if state["best_state"] is not None:
        net.load_state_dict(state["best_state"])
    net.eval()
    if out is not None and run.rank == 0:
        _save(out, run, finished=True, row=row)
    if run.world > 1:
        import torch.distributed as dist

        dist.barrier()
    return TrainResult(run.model, state["history"], state["best"], state["step"], time.monotonic() - t0, stopped)


def _bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="train", unit="step", file=sys.stderr,
                disable=not (enabled and sys.stderr.isatty()), leave=False, dynamic_ncols=True)


def _save(out, run: _Run, finished: bool, row: str | None) -> None:
    model, state, opt, sampler, gen = run.model, run.state, run.opt, run.sampler, run.gen
    current = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    best = state["best_state"] or current
    train_state = {"step": state["step"], "best": state["best"], "bad": state["bad"], "history": state["history"],
                   "current": current, "optimizer": opt.state_dict(), "finished": finished,
                   "sampler_rng": sampler.rng.bit_generator.state, "torch_gen": gen.get_state()}
    live = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    model.net.load_state_dict(best)
    try:
        save(out, model, meta=run.meta, train_state=train_state, row=row)
    finally:
        model.net.load_state_dict(live)


def _resumable(out: Path, config: TrainConfig) -> dict:
    """The checkpoint a resumed run continues (DataError unless it has a training state of this model and of
    these model settings)."""
    doc = read(out)
    if not doc.get("train_state"):
        raise DataError(f"{out} has no training state to resume from")
    if doc["model"] != config.model:
        raise DataError(f"{out} is a {doc['model']} checkpoint; cannot resume it as {config.model}")
    saved = plain(((doc.get("meta") or {}).get("train") or {}).get("model") or {})
    mine = config.to_dict()["model"]
    saved.pop("name", None)
    mine.pop("name", None)
    if saved != mine:
        raise DataError(f"{out} was trained with the model settings {saved}; this run has {mine}: resume with "
                        f"the same settings")
    return doc


def _restore(doc: dict, net, opt, sampler, gen) -> dict:
    ts = doc["train_state"]
    net.load_state_dict(ts["current"])
    opt.load_state_dict(ts["optimizer"])
    sampler.rng.bit_generator.state = ts["sampler_rng"]
    gen.set_state(ts["torch_gen"])
    return {"step": int(ts["step"]), "best": float(ts["best"]), "bad": int(ts["bad"]),
            "history": list(ts["history"]), "best_state": doc["weights"]}
