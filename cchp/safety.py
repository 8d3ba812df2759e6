"""The safety filter between a model's raw twist and the robot.

Guarantees, for any input: the output is a finite (6,) float64 twist
(vx, vy, vz [m/s], wx, wy, wz [rad/s], world frame) with ``|v| <= max_lin``,
``|w| <= max_ang``; between two outputs the change is at most
``max_lin_acc * dt`` / ``max_ang_acc * dt`` except for a stop (zero twist),
which is immediate. Limits default well below Kinova Gen3's own
(0.5 m/s, 1.74 rad/s), and a config above those is refused.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cchp.errors import SafetyError

KINOVA_MAX_LIN_M_S = 0.5
KINOVA_MAX_ANG_RAD_S = 1.74


@dataclass(frozen=True)
class SafetyConfig:
    """Twist limits (m/s, rad/s), acceleration limits (m/s^2, rad/s^2), hand-loss timeout (s), workspace (m)."""

    max_lin: float = 0.25
    max_ang: float = 0.8
    max_lin_acc: float = 1.0
    max_ang_acc: float = 4.0
    hand_timeout_s: float = 0.25
    max_abs_coord_m: float = 5.0
    rate_hz: float = 30.0

    def __post_init__(self) -> None:
        if not 0 < self.max_lin <= KINOVA_MAX_LIN_M_S:
            raise SafetyError(f"max_lin must be in (0, {KINOVA_MAX_LIN_M_S}] m/s (Kinova's limit), got {self.max_lin}")
        if not 0 < self.max_ang <= KINOVA_MAX_ANG_RAD_S:
            raise SafetyError(f"max_ang must be in (0, {KINOVA_MAX_ANG_RAD_S}] rad/s (Kinova's limit), "
                              f"got {self.max_ang}")
        for name in ("max_lin_acc", "max_ang_acc", "hand_timeout_s", "max_abs_coord_m", "rate_hz"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SafetyError(f"{name} must be a positive number, got {v}")

    def to_dict(self) -> dict:
        return asdict(self)


def _clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.sqrt(v @ v))
    return v * (limit * (1.0 - 1e-9) / n) if n > limit else v


class SafetyFilter:
    """Stateful limiter: ``apply(raw, dt)`` -> safe twist; ``stop()`` -> zero twist."""

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self.reset()

    def reset(self) -> None:
        self.last = np.zeros(6)

    def stop(self) -> np.ndarray:
        """Zero twist now (faults: malformed input, hand lost past the timeout)."""
        self.last = np.zeros(6)
        return self.last.copy()

    def apply(self, raw: np.ndarray, dt: float) -> np.ndarray:
        """Limit ``raw`` (6,) twist given ``dt`` seconds since the last output; non-finite -> stop."""
        c = self.config
        raw = np.asarray(raw, dtype=np.float64).reshape(-1)
        if raw.shape != (6,) or not np.all(np.isfinite(raw)) or not (np.isfinite(dt) and dt > 0):
            return self.stop()
        v = _clamp_norm(raw[:3], c.max_lin)
        w = _clamp_norm(raw[3:], c.max_ang)
        dv = _clamp_norm(v - self.last[:3], c.max_lin_acc * dt)
        dw = _clamp_norm(w - self.last[3:], c.max_ang_acc * dt)
        out = np.concatenate([self.last[:3] + dv, self.last[3:] + dw])
        out[:3] = _clamp_norm(out[:3], c.max_lin)
        out[3:] = _clamp_norm(out[3:], c.max_ang)
        self.last = out
        return out.copy()

    def decay(self, dt: float) -> np.ndarray:
        """Brake towards zero within the acceleration limits (hand briefly lost)."""
        return self.apply(np.zeros(6), dt)
