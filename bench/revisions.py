"""Timing this tree against another git revision: the revision checked out in a temporary worktree, runs of
the two alternating (so the host's drift hits both alike), and the medians with their ratio.

Used by ``bench_step.py`` and ``bench_train_vs.py`` (``sys.path`` holds ``bench/`` when they run).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def worktree(rev: str, what: str) -> Iterator[Path]:
    """``rev`` checked out (detached) in a temporary git worktree, removed afterwards; SystemExit naming
    ``what`` (the calling bench) when git cannot check it out."""
    tmp = Path(tempfile.mkdtemp()) / "against"
    added = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp), rev],
                           capture_output=True, text=True)
    if added.returncode != 0:
        raise SystemExit(f"{what}: cannot check out {rev!r}: "
                         f"{(added.stderr.strip().splitlines() or ['git failed'])[-1]}")
    try:
        yield tmp
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp)], capture_output=True)


def alternate(rounds: int, trees: dict[str, Path], run: Callable[[str], dict]) -> dict[str, list[dict]]:
    """``run(tree)`` for each tree in turn, ``rounds`` times; each run's seconds a step printed as it ends
    (``run`` returns ``s_per_step`` and ``cpu_s_per_step``, and anything else it likes)."""
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for r in range(rounds):
        for name, tree in trees.items():
            runs[name].append(run(str(tree)))
            last = runs[name][-1]
            print(f"  round {r + 1} {name}: {last['s_per_step']:.3f} s a step (CPU {last['cpu_s_per_step']:.3f} s; "
                  f"load average {os.getloadavg()[0]:.1f})", flush=True)
    return runs


def print_medians(runs: dict[str, list[dict]], against: str) -> None:
    """Median wall and CPU seconds a step of each, and ``against``'s over ``now``'s (CPU time is what a busy
    host's preemption leaves out)."""
    for key, what in (("s_per_step", "wall"), ("cpu_s_per_step", "CPU")):
        med = {k: statistics.median(x[key] for x in v) for k, v in runs.items()}
        print(f"median {what}: {against} {med[against]:.3f} s, now {med['now']:.3f} s, "
              f"ratio {med[against] / med['now']:.2f}")
