"""A resumable, stage-by-stage runner for the end-to-end demo.

Each stage writes into ``OUT/.<name>.partial/`` and, when it has finished,
the folder is renamed to ``OUT/<name>/`` with a ``stage.json`` that records
the stage's key (its configuration and its inputs' keys), its summary and its
wall time (:func:`pipeline_wall_s` sums them, kept stages included). A later run skips a stage whose ``stage.json`` carries the same
key, and deletes any ``.partial`` folder left by a killed run, so no stage
ever reads a half-written output. The key includes a fingerprint of the
toolkit's own source (:func:`code_fingerprint`), so outputs made by other
code are made again rather than kept.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from cchp.core.console import log, to_json
from cchp.core.errors import CchpError


@dataclass(frozen=True)
class Stage:
    """One pipeline step: ``run(ctx, work_dir) -> summary dict`` (JSON-able)."""

    name: str
    title: str
    run: Callable[["RunContext", Path], dict]
    needs: tuple[str, ...] = ()


@dataclass
class RunContext:
    """What stages share: the output root, the demo config and the finished stages' summaries."""

    out: Path
    config: dict
    done: dict[str, dict] = field(default_factory=dict)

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
    """Run (or resume) ``stages`` in order; returns ``{name: {"key", "summary", "wall_s", "skipped"}}``."""
    ctx.out.mkdir(parents=True, exist_ok=True)
    for stale in ctx.out.glob(".*.partial"):
        shutil.rmtree(stale, ignore_errors=True)
    for i, stage in enumerate(stages, 1):
        key = _key(stage, ctx)
        final = ctx.path(stage.name)
        record = _load_record(final)
        if record is not None and record.get("key") == key:
            ctx.done[stage.name] = record | {"skipped": True}
            log(f"[{i}/{len(stages)}] {stage.title}: done earlier, kept ({final})")
            continue
        log(f"[{i}/{len(stages)}] {stage.title} ...")
        partial = ctx.out / f".{stage.name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            summary = stage.run(ctx, partial)
        except CchpError as e:
            raise StageFailed(f"demo stage '{stage.name}' failed: {e}") from e
        wall = time.perf_counter() - t0
        record = {"key": key, "summary": summary, "wall_s": round(wall, 3)}
        (partial / "stage.json").write_text(to_json(record))
        shutil.rmtree(final, ignore_errors=True)
        partial.rename(final)
        ctx.done[stage.name] = record | {"skipped": False}
        log(f"    {stage.title}: {wall:.1f} s")
    return ctx.done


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
