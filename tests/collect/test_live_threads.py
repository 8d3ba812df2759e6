"""One reader thread per camera: a slow camera does not slow the other; drops are counted, never hidden."""

from __future__ import annotations

import time

import numpy as np
import pytest

from collect.cameras import FrameSource
from collect.live import CameraThreads

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)


class _Paced(FrameSource):
    """A live camera at ``fps`` whose every frame takes ``extra_s`` more (a slow USB link); ``n`` frames."""

    live = True

    def __init__(self, name: str, fps: float, n: int, extra_s: float = 0.0) -> None:
        super().__init__(name, fps)
        self.n, self.extra_s = n, extra_s

    def _open(self) -> None:
        self._t0 = time.time_ns()

    def _read(self):
        if self._index >= self.n:
            self.end_reason = "camera stopped delivering (test)"
            return None
        time.sleep(1.0 / self.fps + self.extra_s)
        return np.zeros((4, 4, 3), np.uint8), time.time_ns()


class _File(FrameSource):
    """A file read as fast as possible: ``n`` frames, capture times 1/fps apart."""

    def __init__(self, name: str, n: int, fps: float = 30.0) -> None:
        super().__init__(name, fps)
        self.n = n

    def _open(self) -> None:
        pass

    def _read(self):
        if self._index >= self.n:
            self.end_reason = "end of file"
            return None
        return np.zeros((4, 4, 3), np.uint8), int(self._index * 1e9 / self.fps)


def _drain(threads: CameraThreads, seconds: float, work_s: float = 0.0) -> dict[int, list]:
    got: dict[int, list] = {0: [], 1: []}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        a = threads.next(timeout_s=0.1)
        if a is not None and a.frame is not None:
            got[a.cam].append(a)
            time.sleep(work_s)
    return got


def test_a_slow_camera_does_not_slow_the_other():
    fast, slow = _Paced("cam0", 30.0, 1000), _Paced("cam1", 30.0, 1000, extra_s=0.1)
    with fast, slow, CameraThreads([fast, slow]) as threads:
        got = _drain(threads, 1.5)
    # wall-clock bounds with room for a busy machine: 44-45 frames, median 33.5 ms at load 4.6 on the 2 shared
    # cores; paced by the slow camera (>= 133 ms a frame) the fast one would give at most 12 frames
    assert len(got[0]) >= 25, f"the fast camera delivered {len(got[0])} frames in 1.5 s"
    assert len(got[1]) <= 14
    assert threads.drops == [0, 0]  # the consumer kept up: nothing dropped
    arrivals = np.diff([a.arrival_ns for a in got[0]]) / 1e6
    assert np.median(arrivals) < 70, "frames of the fast camera arrive at its own rate (~33 ms), not the slow one's"


def test_a_consumer_that_falls_behind_drops_the_oldest_frames_and_counts_them():
    cam0, cam1 = _Paced("cam0", 60.0, 1000), _Paced("cam1", 60.0, 1000)
    with cam0, cam1, CameraThreads([cam0, cam1], queue_len=2) as threads:
        got = _drain(threads, 1.0, work_s=0.05)  # 20 frames a second consumed, 120 delivered
    assert sum(threads.drops) > 30
    assert threads.received[0] - threads.drops[0] - len(got[0]) <= 2  # what was not consumed is in the queue
    t = [a.frame.t_ns for a in got[0]]
    assert t == sorted(t)


def test_files_read_without_realtime_lose_nothing_and_merge_in_time_order():
    a, b = _File("cam0", 50), _File("cam1", 40)
    with a, b, CameraThreads([a, b], queue_len=2) as threads:
        order, ended = [], []
        while len(ended) < 2:
            got = threads.next(timeout_s=2.0)
            assert got is not None
            if got.frame is None:
                ended.append(got.cam)
            else:
                order.append((got.frame.t_ns, got.cam))
    assert threads.drops == [0, 0] and len(order) == 90
    assert [t for t, _ in order] == sorted(t for t, _ in order)
    assert sorted(ended) == [0, 1]
