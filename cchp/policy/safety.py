"""The safety filter between a model's raw twist and the robot.

Guarantees, for any input: the output is a finite (6,) float64 twist
(vx, vy, vz [m/s], wx, wy, wz [rad/s], world frame) with ``|v| <= max_linear``,
``|w| <= max_angular``; between two outputs the change is at most
``max_linear_acc * dt`` / ``max_angular_acc * dt`` except for a stop (zero twist),
which is immediate. Limits default well below Kinova Gen3's own
(0.5 m/s, 1.74 rad/s), and a config above those is refused.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from annotate.dataset import MAX_ABS_COORD_M
from cchp.core.errors import SafetyError

KINOVA_MAX_LIN_M_S = 0.5
KINOVA_MAX_ANG_RAD_S = 1.74


@dataclass(frozen=True)
class SafetyConfig:
    """Twist limits (m/s, rad/s), acceleration limits (m/s^2, rad/s^2), hand-loss timeout (s), workspace (m)."""

    max_linear: float = 0.25
    max_angular: float = 0.8
    max_linear_acc: float = 1.0
    max_angular_acc: float = 4.0
    hand_timeout_s: float = 0.25
    max_abs_coord_m: float = MAX_ABS_COORD_M  # one definition with the clip data set's range
    rate_hz: float = 30.0

    def __post_init__(self) -> None:
        if not 0 < self.max_linear <= KINOVA_MAX_LIN_M_S:
            raise SafetyError(f"max_linear must be in (0, {KINOVA_MAX_LIN_M_S}] m/s (Kinova's limit), got {self.max_linear}")
        if not 0 < self.max_angular <= KINOVA_MAX_ANG_RAD_S:
            raise SafetyError(f"max_angular must be in (0, {KINOVA_MAX_ANG_RAD_S}] rad/s (Kinova's limit), "
                              f"got {self.max_angular}")
        for name in ("max_linear_acc", "max_angular_acc", "hand_timeout_s", "max_abs_coord_m", "rate_hz"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SafetyError(f"{name} must be a positive number, got {v}")

    def to_dict(self) -> dict:
        """Every field (m/s, rad/s, m/s^2, rad/s^2, s, m, Hz)."""
        return asdict(self)


def _clamp3(x: float, y: float, z: float, limit: float) -> tuple[float, float, float]:
    """The 3-vector (x, y, z) scaled to norm just below ``limit`` if its norm is above it."""
    n = math.sqrt(x * x + y * y + z * z)
    if n > limit:
        k = limit * (1.0 - 1e-9) / n
        return x * k, y * k, z * k
    return x, y, z


class SafetyFilter:
    """Stateful limiter: ``apply(raw, dt)`` -> safe twist; ``stop()`` -> zero twist.

    ``last`` is the latest output (6,) float64. The limiting runs on Python
    floats: for six numbers that is several times faster than numpy calls
    (the online step budget is a fraction of a millisecond).
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self.reset()

    @property
    def last(self) -> np.ndarray:
        """The latest output twist (6,) float64 (m/s, rad/s, world)."""
        return np.array(self._last)

    def reset(self) -> None:
        """Forget the last output (the next one starts from rest)."""
        self._last = (0.0,) * 6

    def stop(self) -> np.ndarray:
        """Zero twist now (faults: malformed input, hand lost past the timeout)."""
        self._last = (0.0,) * 6
        return np.zeros(6)

    def apply(self, raw: np.ndarray, dt: float) -> np.ndarray:
        """Limit ``raw`` (6,) twist given ``dt`` seconds since the last output; non-finite -> stop."""
        c = self.config
        raw = np.asarray(raw, dtype=np.float64)
        if raw.size != 6 or not (math.isfinite(dt) and dt > 0):
            return self.stop()
        r = raw.ravel().tolist()
        if not all(map(math.isfinite, r)):
            return self.stop()
        lx, ly, lz, ax, ay, az = self._last
        vx, vy, vz = _clamp3(r[0], r[1], r[2], c.max_linear)
        wx, wy, wz = _clamp3(r[3], r[4], r[5], c.max_angular)
        dvx, dvy, dvz = _clamp3(vx - lx, vy - ly, vz - lz, c.max_linear_acc * dt)
        dwx, dwy, dwz = _clamp3(wx - ax, wy - ay, wz - az, c.max_angular_acc * dt)
        self._last = (*_clamp3(lx + dvx, ly + dvy, lz + dvz, c.max_linear),
                      *_clamp3(ax + dwx, ay + dwy, az + dwz, c.max_angular))
        return np.array(self._last)

    def decay(self, dt: float) -> np.ndarray:
        """Brake towards zero within the acceleration limits (hand briefly lost)."""
        return self.apply(np.zeros(6), dt)
