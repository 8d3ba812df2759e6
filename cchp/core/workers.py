"""Worker processes that end with their parent.

A command that spawns workers (``cchp datasets synth``) passes
:func:`die_with_parent` as the pool's initializer, with the parent's pid
(``initializer=die_with_parent, initargs=(os.getpid(),)``): when the parent dies --
Ctrl-C, ``kill``, even ``kill -9`` -- each worker stops at once instead of
finishing the user it was on. On Linux the kernel delivers SIGKILL to the
worker (``prctl(PR_SET_PDEATHSIG)``); elsewhere, and as a second guard, a
daemon thread polls the parent's pid every 0.2 s. :func:`spawn_pool` makes such a
pool (spawned workers, each ending with its parent, an optional initializer of the caller's after).
"""

from __future__ import annotations

import ctypes
import multiprocessing.pool
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["die_with_parent", "spawn_pool"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Make the calling (worker) process end when the process ``parent`` (its parent's pid) ends.

    The pid is passed in, not read here: a worker still starting when its
    parent was killed would otherwise take its new parent (init) for the
    one to watch.
    """
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _init_worker(parent: int, initializer, initargs: tuple) -> None:
    die_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def spawn_pool(processes: int, initializer=None, initargs: tuple = ()) -> Iterator[multiprocessing.pool.Pool]:
    """``with spawn_pool(n) as pool``: a pool of ``n`` spawned workers that end with this process
    (:func:`die_with_parent`), each then running ``initializer(*initargs)`` if given (a module-level
    function: it is pickled by name). Leaving the block normally closes the pool and waits for its
    workers; an exception terminates them. A spawned worker imports what it needs afresh, so a job should
    be worth more than the second or so a worker takes to start."""
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(processes, initializer=_init_worker,
                                        initargs=(os.getpid(), initializer, tuple(initargs)))
    try:
        yield pool
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()
