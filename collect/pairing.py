"""Pairing the frames of two cameras by capture time, with health counts.

Two frames pair when their capture times differ by at most ``tolerance``
(default half a frame period). A frame that finds no partner is dropped
(``drop``, counted for its camera); a frame whose capture time does not
advance past the camera's previous frame is a ``duplicate``; a gap of more
than 1.5 periods within one camera counts the frames it lost as ``drop``;
a frame received more than ``late_s`` after its capture is ``late`` (it is
still paired). Counts are reported as :class:`HealthEvent` objects, which
the recorder writes as ``cchp.Health`` messages.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from cchp.core.errors import DataError


@dataclass(frozen=True)
class HealthEvent:
    """``count`` events of ``kind`` (drop, duplicate, late, stall, detector_error, tracking_lost, other)
    seen by ``source`` at capture time ``t_ns``."""

    t_ns: int
    source: str
    kind: str
    count: int
    detail: str = ""


@dataclass(frozen=True, eq=False)
class FramePair:
    """Two frames taken together: ``t_ns`` is the mean capture time, ``items`` the two payloads."""

    t_ns: int
    t_ns_each: tuple[int, int]
    items: tuple[Any, Any]


@dataclass
class _Stream:
    name: str
    queue: deque = field(default_factory=deque)
    last_t: int | None = None
    counts: dict = field(default_factory=lambda: {"drop": 0, "duplicate": 0, "late": 0})


class FramePairer:
    """Online pairing of two streams; ``push`` frames as they arrive, collect :class:`FramePair` results.

    ``period_s``: nominal frame period; ``tolerance_s`` (default ``period_s / 2``); ``late_s`` (default
    two periods) is the receive - capture delay above which a frame counts as late.
    """

    def __init__(self, names: tuple[str, str], period_s: float, tolerance_s: float | None = None,
                 late_s: float | None = None) -> None:
        if not period_s > 0:
            raise DataError("frame period must be positive")
        self.period_ns = int(round(period_s * 1e9))
        self.tol_ns = int(round((period_s / 2 if tolerance_s is None else tolerance_s) * 1e9))
        self.late_ns = int(round((2 * period_s if late_s is None else late_s) * 1e9))
        if self.tol_ns <= 0 or self.late_ns <= 0:
            raise DataError("pairing tolerance and late threshold must be positive")
        self._streams = (_Stream(names[0]), _Stream(names[1]))
        self._events: list[HealthEvent] = []
        self.pairs = 0

    def counts(self) -> dict[str, dict[str, int]]:
        """Totals so far: ``{camera: {"drop": n, "duplicate": n, "late": n}}``."""
        return {s.name: dict(s.counts) for s in self._streams}

    def _event(self, s: _Stream, t_ns: int, kind: str, n: int, detail: str) -> None:
        s.counts[kind] += n
        self._events.append(HealthEvent(int(t_ns), s.name, kind, int(n), detail))

    def push(self, cam: int, t_ns: int, item: Any, recv_ns: int | None = None) -> list[FramePair]:
        """Add a frame of camera ``cam`` (0 or 1) captured at ``t_ns``; returns the pairs now complete."""
        s = self._streams[cam]
        t_ns = int(t_ns)
        if s.last_t is not None:
            if t_ns <= s.last_t:
                self._event(s, t_ns, "duplicate", 1, f"capture time {t_ns} did not advance past {s.last_t}")
                return []
            gap = t_ns - s.last_t
            if gap > 1.5 * self.period_ns:
                lost = int(round(gap / self.period_ns)) - 1
                if lost > 0:
                    self._event(s, t_ns, "drop", lost, f"{gap / 1e6:.1f} ms gap")
        s.last_t = t_ns
        if recv_ns is not None and int(recv_ns) - t_ns > self.late_ns:
            self._event(s, t_ns, "late", 1, f"received {(int(recv_ns) - t_ns) / 1e6:.0f} ms after capture")
        s.queue.append((t_ns, item))
        return self._match()

    def _match(self) -> list[FramePair]:
        a, b = self._streams
        out = []
        while a.queue and b.queue:
            ta, tb = a.queue[0][0], b.queue[0][0]
            if abs(ta - tb) <= self.tol_ns:
                (ta, ia), (tb, ib) = a.queue.popleft(), b.queue.popleft()
                out.append(FramePair((ta + tb) // 2, (ta, tb), (ia, ib)))
                self.pairs += 1
            else:
                older = a if ta < tb else b
                t, _ = older.queue.popleft()
                self._event(older, t, "drop", 1, "no partner frame within half a period")
        return out

    def finish(self) -> None:
        """End of both streams: frames still waiting for a partner count as dropped."""
        for s in self._streams:
            if s.queue:
                self._event(s, s.queue[-1][0], "drop", len(s.queue), "stream ended without a partner frame")
                s.queue.clear()

    def pop_events(self) -> list[HealthEvent]:
        """Health events since the last call (oldest first)."""
        ev, self._events = self._events, []
        return ev
