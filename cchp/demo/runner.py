"""A resumable, stage-by-stage runner for the end-to-end demo.

Each stage writes into ``OUT/.<name>.partial/`` and, when it has finished,
the folder is renamed to ``OUT/<name>/`` with a ``stage.json`` that records
the stage's key (its configuration and its inputs' keys), its summary and its
wall time (:func:`pipeline_wall_s` sums them, kept stages included). A later run skips a stage whose ``stage.json`` carries the same
key, and deletes any ``.partial`` folder left by a killed run, so no stage
ever reads a half-written output. The key includes a fingerprint of the
toolkit's own source (:func:`code_fingerprint`), so outputs made by other
code are made again rather than kept.

With ``RunContext.workers`` > 1 the stages run as their needs allow: up to
``workers`` stages at a time, each in a worker process of one pool (its
output in its folder's ``stage.log``), except a stage marked ``alone``,
which spreads its own work over the workers (``cchp study --workers``, two
trainings at a time) and so runs by itself, in this process. The list's
order is the priority. What a stage writes does not depend on ``workers``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cchp.core.console import log, to_json
from cchp.core.errors import CchpError


@dataclass(frozen=True)
class Stage:
    """One pipeline step: ``run(ctx, work_dir) -> summary dict`` (JSON-able); ``alone``: it spreads its own
    work over ``ctx.workers`` processes, so nothing runs beside it (see the module's docstring)."""

    name: str
    title: str
    run: Callable[["RunContext", Path], dict]
    needs: tuple[str, ...] = ()
    alone: bool = False


@dataclass
class RunContext:
    """What stages share: the output root, the demo config, the finished stages' summaries and how many
    processes the run may use (``workers``: not part of any stage's key, it changes no output)."""

    out: Path
    config: dict
    done: dict[str, dict] = field(default_factory=dict)
    workers: int = 1

    def path(self, stage: str) -> Path:
        """Final folder of a finished stage."""
        return self.out / stage

    def summary(self, stage: str) -> dict:
        return self.done[stage]["summary"]


class StageFailed(CchpError):
    """A demo stage failed; the message names the stage and its one-line reason."""


#: the toolkit's import packages whose source decides what a stage writes
CODE_PACKAGES = ("collect", "annotate", "quality", "cchp")


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 (16 hex digits) of the paths and bytes of every ``.py`` file of :data:`CODE_PACKAGES`."""
    import importlib

    h = hashlib.sha256()
    for name in CODE_PACKAGES:
        init = importlib.import_module(name).__file__
        assert init is not None  # a package of this tree, not a namespace package
        root = Path(init).parent
        for f in sorted(root.rglob("*.py")):
            h.update(f"{name}/{f.relative_to(root).as_posix()}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _key(stage: Stage, ctx: RunContext) -> str:
    upstream = {n: ctx.done[n]["key"] for n in stage.needs}
    blob = json.dumps({"stage": stage.name, "config": ctx.config, "upstream": upstream,
                       "code": code_fingerprint()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_stages(stages: list[Stage], ctx: RunContext) -> dict[str, dict]:
    """Run (or resume) ``stages``; returns ``{name: {"key", "summary", "wall_s", "skipped"}}`` in list order.

    One worker: in order, in this process. More: as the needs allow (the module's docstring)."""
    ctx.out.mkdir(parents=True, exist_ok=True)
    for stale in ctx.out.glob(".*.partial"):
        shutil.rmtree(stale, ignore_errors=True)
    number = {s.name: i for i, s in enumerate(stages, 1)}
    label = lambda s: f"[{number[s.name]}/{len(stages)}] {s.title}"  # noqa: E731
    if ctx.workers <= 1:
        for stage in stages:
            if not _kept(stage, ctx, label(stage)):
                _finish(stage, ctx, *_run_here(stage, ctx, label(stage)))
    else:
        _run_scheduled(stages, ctx, label)
    ctx.done = {s.name: ctx.done[s.name] for s in stages}
    return ctx.done


def _kept(stage: Stage, ctx: RunContext, label: str) -> bool:
    """Whether the stage's output from an earlier run has this run's key (then it is recorded as kept)."""
    key = _key(stage, ctx)
    record = _load_record(ctx.path(stage.name))
    if record is None or record.get("key") != key:
        return False
    ctx.done[stage.name] = record | {"skipped": True}
    log(f"{label}: done earlier, kept ({ctx.path(stage.name)})")
    return True


def _partial(stage: Stage, ctx: RunContext) -> Path:
    partial = ctx.out / f".{stage.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    return partial


def _run_here(stage: Stage, ctx: RunContext, label: str) -> tuple[dict, float]:
    """Run the stage in this process: (its summary, wall s)."""
    log(f"{label} ...")
    partial = _partial(stage, ctx)
    t0 = time.perf_counter()
    try:
        summary = stage.run(ctx, partial)
    except CchpError as e:
        raise StageFailed(f"demo stage '{stage.name}' failed: {e}") from e
    return summary, time.perf_counter() - t0


def _finish(stage: Stage, ctx: RunContext, summary: dict, wall: float) -> None:
    """Write the stage's record and move its folder into place: from now on it is trusted."""
    key = _key(stage, ctx)
    partial, final = ctx.out / f".{stage.name}.partial", ctx.path(stage.name)
    record = {"key": key, "summary": summary, "wall_s": round(wall, 3)}
    (partial / "stage.json").write_text(to_json(record))
    shutil.rmtree(final, ignore_errors=True)
    partial.rename(final)
    ctx.done[stage.name] = record | {"skipped": False}
    log(f"    {stage.title}: {wall:.1f} s")


def _run_scheduled(stages: list[Stage], ctx: RunContext, label: Callable[[Stage], str]) -> None:
    """Up to ``ctx.workers`` stages at a time in one pool, each started once its needs are done and no
    ``alone`` stage earlier in the list waits; an ``alone`` stage runs here once nothing else runs."""
    from cchp.core.workers import spawn_pool

    pending = list(stages)
    running: dict[str, tuple[Stage, Any]] = {}  # name -> (stage, its AsyncResult)
    with spawn_pool(ctx.workers, compute_threads, (ctx.config.get("threads"),)) as pool:
        while pending or running:
            stage = _next(pending, running, ctx)
            if stage is None:
                _collect(running, ctx)
                continue
            pending.remove(stage)
            if _kept(stage, ctx, label(stage)):
                continue
            if stage.alone:
                _finish(stage, ctx, *_run_here(stage, ctx, label(stage)))
                continue
            log(f"{label(stage)} ... (in a worker; its output: {ctx.out / stage.name / 'stage.log'})")
            running[stage.name] = (stage, pool.apply_async(_pooled, (stage, ctx, _partial(stage, ctx))))


def _next(pending: list[Stage], running: dict, ctx: RunContext) -> Stage | None:
    """The first pending stage, in list order, that may start now; None: wait for a running one."""
    for stage in pending:
        if not all(n in ctx.done for n in stage.needs):
            continue
        if stage.alone:
            return None if running else stage  # it waits for the running ones; later ones wait for it
        if len(running) < ctx.workers:
            return stage
        return None
    if not running:
        raise StageFailed("demo stages " + ", ".join(s.name for s in pending) + " need stages that never run")
    return None


#: this process's thread limits of the numerical libraries (kept: dropping the object would not lift them)
_LIMITS: list = []


def compute_threads(threads: int | None) -> None:
    """Torch's and the BLAS libraries' threads of this process (None: leave them): the demo's own process and
    each stage worker call it with the demo's ``threads``, so a stage computes alike wherever it runs (and
    two workers do not each start two threads on two cores)."""
    if not threads:
        return
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(int(threads))
    _LIMITS.append(threadpool_limits(limits=int(threads)))


def _collect(running: dict, ctx: RunContext) -> None:
    """Wait for a running stage to finish and record it (a failed one raises :class:`StageFailed`)."""
    while running:
        for name, (stage, result) in list(running.items()):
            if result.ready():
                del running[name]
                ok, summary, wall = result.get()
                if not ok:
                    raise StageFailed(f"demo stage '{name}' failed: {summary} (its output: "
                                      f"{ctx.out / f'.{name}.partial' / 'stage.log'})")
                _finish(stage, ctx, summary, wall)
                return
        time.sleep(0.05)


def _pooled(stage: Stage, ctx: RunContext, partial: Path) -> tuple[bool, dict | str, float]:
    """In a worker: run the stage with its output (stdout, stderr) in ``partial/stage.log``; (ok, summary or
    the error's line, wall s)."""
    t0 = time.perf_counter()
    with open(partial / "stage.log", "wb", buffering=0) as f:
        saved = [os.dup(1), os.dup(2)]
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            return True, stage.run(ctx, partial), time.perf_counter() - t0
        except CchpError as e:
            return False, str(e), time.perf_counter() - t0
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, old in zip((1, 2), saved):
                os.dup2(old, fd)
                os.close(old)


def pipeline_wall_s(done: dict[str, dict]) -> float:
    """The whole pipeline's wall time (s): the sum of the stages' recorded ``wall_s``.

    A stage kept from an earlier run keeps the wall time it recorded then, so
    a resumed run reports what the pipeline cost, not only what this
    invocation ran (which, with every stage kept, is seconds).
    """
    return float(sum(float(r.get("wall_s") or 0.0) for r in done.values()))


def _load_record(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "stage.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
