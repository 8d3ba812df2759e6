"""Run the many small torch operations of a training step on one thread each, and two such blocks at once.

A training step mixes large batched products (the heads over every target
step, the weight gradients over all N x T rows), which two threads speed
up, with sequential loops of small per-step operations (the recurrences),
which extra threads only slow down (each op then pays for waking and
joining the pool). :func:`one_thread` lets the loops run on one thread
while the rest of the step keeps the threads the user asked for.

:func:`row_parallel` goes further: a block whose rows (targets) are
independent is split in two, each half run on its own Python thread with one
torch thread (torch releases the GIL inside each operation), so two cores
share the sequential loops too; a half costs about 0.56 of the whole, the
operations being small (bench/bench_step.py).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import TypeVar

import torch

R = TypeVar("R")
PARTS = 2  # the halves of row_parallel (the machine it was measured on has two cores)
MIN_ROWS = 8  # fewer rows a part than this and splitting costs more than it buys
_pools: dict[int, ThreadPoolExecutor] = {}


@contextmanager
def one_thread() -> Iterator[None]:
    """Inside the block torch uses one intra-op thread; the previous count is restored on exit."""
    before = torch.get_num_threads()
    if before == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def row_parallel(fn: Callable[[slice], R], n_rows: int, like: torch.Tensor) -> list[R]:
    """``fn(rows)`` for the row ranges of :func:`row_parts`, at once on Python threads when torch has two or
    more, each on one torch thread, else one after the other; the results in row order.

    The split depends on ``n_rows`` (and ``like``'s device) only, never on the thread count, so a result is
    the same on one thread as on two. ``fn`` must write only to its own rows; grad mode is the caller's on
    every thread.
    """
    chunks = row_parts(n_rows, like)
    grad = torch.is_grad_enabled()

    def run(rows: slice) -> R:  # a new thread has OpenMP's default team and autograd's default grad mode
        torch.set_num_threads(1)
        with torch.set_grad_enabled(grad):
            return fn(rows)

    parallel = len(chunks) > 1 and torch.get_num_threads() > 1
    with one_thread():
        if not parallel:
            return [fn(rows) for rows in chunks]
        pool = _pools.setdefault(len(chunks), ThreadPoolExecutor(len(chunks) - 1, thread_name_prefix="cchp-rows"))
        futures = [pool.submit(run, rows) for rows in chunks[1:]]
        return [fn(chunks[0]), *(f.result() for f in futures)]


def row_parts(n_rows: int, like: torch.Tensor) -> list[slice]:
    """The row ranges :func:`row_parallel` runs: PARTS equal ranges on the CPU when each has MIN_ROWS rows or
    more, else one (and one on a GPU, whose kernels a thread split would only serialise)."""
    parts = PARTS if like.device.type == "cpu" and n_rows >= PARTS * MIN_ROWS else 1
    edges = [n_rows * k // parts for k in range(parts + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
