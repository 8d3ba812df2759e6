"""Run a block of many small torch operations on one thread.

A training step mixes large batched products (the heads over every target
step, the weight gradients over all N x T rows), which two threads speed
up, with sequential loops of small per-step operations (the recurrences),
which extra threads only slow down (each op then pays for waking and
joining the pool). :func:`one_thread` lets the loops run on one thread
while the rest of the step keeps the threads the user asked for.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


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
