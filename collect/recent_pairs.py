"""The recent-pair figures of the recorder's status line: box and hand tracking rate and latency."""

from __future__ import annotations

from collections import deque


class RecentPairs:
    """Box tracking rate, hand tracking rate and latency over the last ``n`` frame pairs.

    ``add(box_valid, hand_seen, latency_ns)`` once per pair; ``latency_ns``: from the arrival of the
    pair's later frame to the pair's box track and hand being written (monotonic ns).
    """

    def __init__(self, n: int = 30) -> None:
        if n < 1:
            raise ValueError("n must be >= 1")
        self._box: deque[bool] = deque(maxlen=n)
        self._hand: deque[bool] = deque(maxlen=n)
        self._lat: deque[int] = deque(maxlen=n)

    def add(self, box_valid: bool, hand_seen: bool, latency_ns: int) -> None:
        self._box.append(bool(box_valid))
        self._hand.append(bool(hand_seen))
        self._lat.append(max(int(latency_ns), 0))

    def figures(self) -> tuple[float, float, float, float]:
        """``(box_rate, hand_rate, latency_p50_ms, latency_max_ms)``; rates are fractions in [0, 1] of the
        recent pairs (0 before the first pair); the median is the upper one of an even count."""
        if not self._box:
            return 0.0, 0.0, 0.0, 0.0
        lat = sorted(self._lat)
        n = len(lat)
        return sum(self._box) / n, sum(self._hand) / n, lat[n // 2] / 1e6, lat[-1] / 1e6
