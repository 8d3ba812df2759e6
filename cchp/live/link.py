"""The one way twists reach the robot: sends from the live loop, and a stop latched by the first fault.

Any thread may stop the link (the loop on a lost hand or a policy error, the
watchdog on a stalled camera); once stopped, it sends nothing more. A send that
comes more than the stall timeout after the previous one is refused as a
stalled camera instead: the receiver's deadman (the same timeout, carried in
each datagram) has stopped the arm by then, and a resumed twist would be a jump
(unless the session is ending anyway: then the link just finishes).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace

from cchp.live.faults import Fault


class RobotLink:
    """Wraps a robot backend (:class:`cchp.live.backends.RobotBackend`); ``stall_s``: the largest gap between
    two sends (s); ``ending()``: True once the session is ending anyway (a replayed file ended, Ctrl-C), when
    a long gap is its end, not a fault. ``fault`` is the first fault (None while running); ``last_sent_ns``
    the monotonic time of the last send (None before the first)."""

    def __init__(self, robot, stall_s: float, ending: Callable[[], bool] = lambda: False) -> None:
        self.robot = robot
        self.stall_ns = int(stall_s * 1e9)
        self.ending = ending
        self.fault: Fault | None = None
        self.last_sent_ns: int | None = None
        self.sent = 0
        self._lock = threading.Lock()
        self._finished = False

    def send(self, twist_base, capture_ns: int, flags: frozenset[str]) -> int | None:
        """Send ``twist_base`` (6,) (m/s, rad/s, base frame) for the pair captured at ``capture_ns``; returns
        the monotonic ns right after the send, or None when the link is stopped (or stops now)."""
        with self._lock:
            if self.fault is not None or self._finished:
                return None
            now = time.monotonic_ns()
            if self.last_sent_ns is not None and now - self.last_sent_ns > self.stall_ns:
                if self.ending():
                    self._finish_locked()
                    return None
                gap = (now - self.last_sent_ns) / 1e9
                self._stop(Fault("camera_stalled", f"{gap:.3f} s between two frame pairs (stall timeout "
                                                   f"{self.stall_ns / 1e9:.3f} s)", int(capture_ns), now))
                return None
            try:
                self.robot.send(twist_base, int(capture_ns), flags)
            except Exception as e:  # any failure of the robot side is a fault, never a crash past a moving arm
                self._stop(Fault("robot_error", f"{type(e).__name__}: {e}", int(capture_ns), time.monotonic_ns()))
                return None
            self.last_sent_ns = time.monotonic_ns()
            self.sent += 1
            return self.last_sent_ns

    def stop(self, fault: Fault) -> int | None:
        """Stop the robot for ``fault`` unless already stopped; returns the monotonic ns after the stop was
        sent (None when an earlier fault or the end had stopped it)."""
        with self._lock:
            if self.fault is not None or self._finished:
                return None
            self._stop(fault)
            return time.monotonic_ns()

    def finish(self) -> None:
        """The end of the run (any end): a stop is sent unless a fault already sent one (a stop that cannot
        be sent becomes a ``robot_error`` fault: the receiver's deadman stops the arm). Idempotent."""
        with self._lock:
            self._finish_locked()

    def _finish_locked(self) -> None:
        if self.fault is None and not self._finished:
            err = self._stop_robot(frozenset({"stop"}))
            if err is not None:
                self.fault = Fault("robot_error", f"sending the final stop failed ({err})", 0, time.monotonic_ns())
        self._finished = True

    @property
    def finished(self) -> bool:
        """True once :meth:`finish` ran (the run ended; nothing more is sent)."""
        return self._finished

    def idle_ns(self, since_ns: int) -> int:
        """ns since the last send (or since ``since_ns`` before the first)."""
        last = self.last_sent_ns
        return time.monotonic_ns() - (since_ns if last is None else last)

    def _stop(self, fault: Fault) -> None:
        err = self._stop_robot(fault.flags)
        self.fault = fault if err is None else replace(fault, reason=f"{fault.reason}; sending the stop failed "
                                                                     f"too ({err})")

    def _stop_robot(self, flags: frozenset[str]) -> str | None:
        """Stop the robot; the error as one line when that failed (None: stopped)."""
        try:
            self.robot.stop(flags)
        except Exception as e:  # the receiver's deadman stops the arm; the fault says why
            return f"{type(e).__name__}: {e}"
        return None
