"""Live capture: one reader thread per camera, so a slow camera never delays the other.

:class:`CameraThreads` starts a thread per :class:`~collect.cameras.FrameSource`
that reads frames as fast as the camera delivers them and stamps each at its
arrival (``time.monotonic_ns``). Each camera has a bounded queue of
``queue_len`` frames: when the consumer falls behind a live camera (or a file
source replayed ``--realtime``), the oldest frame is dropped and counted, as a
camera driver would. A file source read as fast as possible is never dropped:
its reader waits for room instead, so an offline recording keeps every frame.

The consumer (the recorder) calls :meth:`CameraThreads.next`, which returns
the waiting frame with the earliest capture time among the cameras, so frames
reach the pairing in time order whatever the cameras' speeds.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

__all__ = ["Arrival", "CameraThreads"]


@dataclass(frozen=True, eq=False)
class Arrival:
    """One frame from camera ``cam`` (``None`` once that source ended), stamped at arrival (monotonic ns)."""

    cam: int
    frame: object | None
    arrival_ns: int


class CameraThreads:
    """Reader threads over ``sources`` (already open); ``firsts[c]`` is a frame already read from source c.

    Use as a context manager. ``drops[c]`` counts frames dropped from camera
    c's full queue; ``received[c]`` every frame its thread read. ``on_frame(c, frame)``, if given, is
    called in camera c's reader thread with each frame as it arrives, before it is queued (a detector
    process starts on it at once: :class:`collect.detectors.pool.DetectorPool`); an exception it raises
    ends that reader like the end of its source.
    """

    def __init__(self, sources, firsts=None, queue_len: int = 4, on_frame=None) -> None:
        if queue_len < 1:
            raise ValueError("queue_len must be >= 1")
        self.sources = list(sources)
        n = len(self.sources)
        self.queue_len = queue_len
        self.on_frame = on_frame
        self.drops, self.received = [0] * n, [0] * n
        self._queues: list[collections.deque] = [collections.deque() for _ in range(n)]
        self._ended = [False] * n  # the source delivered its last frame
        self._reported = [False] * n  # ... and next() has said so
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._lossy = [bool(getattr(s, "live", False) or getattr(s, "realtime", False)) for s in self.sources]
        for c, f in enumerate(firsts or []):
            if f is not None:
                self._queues[c].append(Arrival(c, f, time.monotonic_ns()))
                self.received[c] += 1
        self._threads = [threading.Thread(target=self._read, args=(c,), name=f"camera-{s.name}", daemon=True)
                         for c, s in enumerate(self.sources)]

    def __enter__(self) -> "CameraThreads":
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop the readers (each finishes the frame it is reading) and wait for them."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for t in self._threads:
            if t.is_alive():
                t.join(timeout=5.0)

    def _read(self, c: int) -> None:
        src = self.sources[c]
        while not self._stop.is_set():
            frame = src.read()
            now = time.monotonic_ns()
            if frame is not None and self.on_frame is not None:
                try:
                    self.on_frame(c, frame)
                except Exception as e:  # noqa: BLE001  (the recorder reports it as this camera's end)
                    src.end_reason = src.end_reason or f"frame hook failed: {e}"
                    frame = None
            with self._cond:
                if frame is None:
                    self._ended[c] = True
                    self._cond.notify_all()
                    return
                self.received[c] += 1
                q = self._queues[c]
                if self._lossy[c]:
                    if len(q) >= self.queue_len:
                        q.popleft()
                        self.drops[c] += 1
                else:
                    while len(q) >= self.queue_len and not self._stop.is_set():
                        self._cond.wait(0.1)
                q.append(Arrival(c, frame, now))
                self._cond.notify_all()

    def next(self, timeout_s: float = 1.0) -> Arrival | None:
        """The waiting frame with the earliest capture time; ``Arrival(c, None)`` when source c ended
        (and its queue is empty); None when nothing arrived within ``timeout_s``.

        While a source that is read without drops (a file, not realtime) is
        still running with an empty queue, the others wait for it, so the
        merge stays in time order.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for c, q in enumerate(self._queues):
                    if not q and self._ended[c] and not self._reported[c]:
                        self._reported[c] = True
                        return Arrival(c, None, time.monotonic_ns())
                heads = [(q[0].frame.t_ns, c) for c, q in enumerate(self._queues) if q]
                waiting_lossless = any(not q and not self._lossy[c] and not self._ended[c]
                                       for c, q in enumerate(self._queues))
                if heads and not waiting_lossless:
                    _, c = min(heads)
                    item = self._queues[c].popleft()
                    self._cond.notify_all()
                    return item
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
