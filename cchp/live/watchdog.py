"""The watchdog: a thread that stops the robot when the live loop stops sending.

A stalled camera means the recorder never calls the loop, so the loop cannot
notice it; the watchdog does. It polls the :class:`cchp.live.link.RobotLink`
every ``poll_s``: more than ``stall_s`` since the last send (or ``start_s``
since the watchdog started, before the first) is a ``camera_stalled`` fault,
and the link sends the stop at once. The main thread then finishes the
recording. When the link's ``ending()`` says the session is ending anyway (a
replayed file ended, Ctrl-C), the watchdog finishes the link instead (a stop,
no fault): finishing the file may take longer than the stall timeout.
Should the main thread not take up a fault within ``grace_s`` (a loop stuck
inside a call), the watchdog interrupts it as Ctrl-C would, so the recording
is still finished.
"""

from __future__ import annotations

import _thread
import threading
import time

from cchp.live.faults import Fault
from cchp.live.link import RobotLink


class Watchdog:
    """Context manager running the watchdog thread over ``link``; :meth:`acknowledge` is the main thread
    saying it has taken up the fault (and is finishing)."""

    def __init__(self, link: RobotLink, stall_s: float, start_s: float, poll_s: float = 0.005,
                 grace_s: float = 10.0) -> None:
        self.link, self.stall_ns, self.start_ns = link, int(stall_s * 1e9), int(start_s * 1e9)
        self.poll_s, self.grace_s = poll_s, grace_s
        self.last_t_ns = 0  # capture time of the last pair the loop saw (set by the loop)
        self._stop = threading.Event()
        self._acknowledged = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="live-watchdog", daemon=True)
        self._t0 = 0

    def __enter__(self) -> "Watchdog":
        self._t0 = time.monotonic_ns()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._acknowledged.set()
        self._thread.join(timeout=2.0)

    def acknowledge(self) -> None:
        self._acknowledged.set()

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_s):
            if self.link.fault is not None:
                break
            if self.link.finished:
                return
            limit = self.start_ns if self.link.last_sent_ns is None else self.stall_ns
            idle = self.link.idle_ns(self._t0)
            if idle > limit and self.link.ending():  # no twist for a while, but the session is ending: no fault
                self.link.finish()
                return
            if idle > limit:
                what = "no frame pair within" if self.link.last_sent_ns is None else "no frame pair for"
                self.link.stop(Fault("camera_stalled", f"{what} {limit / 1e9:.3f} s (waited {idle / 1e9:.3f} s)",
                                     self.last_t_ns, time.monotonic_ns()))
                break
        if self.link.fault is not None and not self._stop.is_set():
            if not self._acknowledged.wait(self.grace_s) and not self._stop.is_set():
                _thread.interrupt_main()
