"""The online policy: one camera frame in, one safe twist out.

:class:`OnlinePolicy` wraps any model of the contract (:mod:`cchp.model.contract`):
the context is encoded once (in ``model.stepper``), each ``step`` carries the
recurrent state, and the safety filter (:mod:`cchp.policy.safety`) sits inside
``step``. CCHP / RANP step with the numpy kernel :class:`cchp.model.NetStepper`.
"""

from __future__ import annotations

import math

import numpy as np

from cchp.core.errors import DataError
from cchp.policy.safety import SafetyConfig, SafetyFilter

# wrist, index base, little base (flat indices of their x, y, z): without them there is no hand frame
_PALM_FLAT = np.array([3 * k + i for k in (0, 5, 17) for i in range(3)])


class OnlinePolicy:
    """A model plus the safety filter, one frame at a time (docs/architecture.md, public API).

    model: any :class:`cchp.model.contract.TwistModel`; context: list of ``(x, y)``
    clips of the user (None for context-free models); ``z_mode`` as in
    :class:`cchp.model.NetStepper` (context models only). Frames at the safety config's rate unless
    ``step`` is given capture times.
    """

    def __init__(self, model, context=None, safety: SafetyConfig | None = None, z_mode: str = "mean",
                 seed: int = 0) -> None:
        self.model = model
        self.safety = SafetyFilter(safety)
        if model.uses_context and z_mode != "mean":
            self._stepper = model.stepper(context, z_mode=z_mode, seed=seed)
        else:
            self._stepper = model.stepper(context)
        self.reset()

    @property
    def config(self) -> SafetyConfig:
        """The safety filter's limits (m/s, rad/s, s, Hz)."""
        return self.safety.config

    def reset(self) -> None:
        """Forget the interaction: recurrent state, safety state, hand-loss timer."""
        self._stepper.reset()
        self.safety.reset()
        self._lost_s = 0.0
        self._ended = False
        self._last_t: float | None = None
        self.status = "ready"

    def step(self, keypoints: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """(21, 3) keypoints (m, world frame, NaN = missing) -> (6,) safe twist (m/s, rad/s, world).

        ``t_s``: capture time in seconds (optional; default frames at the
        safety config's rate). Wrong shapes raise DataError (after stopping);
        inf, huge or out-of-order input stops (zero twist); a hand lost past
        ``hand_timeout_s`` stops and ends the interaction.
        """
        try:
            arr = np.asarray(keypoints, dtype=np.float64)
        except (TypeError, ValueError) as e:
            self._fault("malformed")
            raise DataError("keypoints must be a (21, 3) numeric array (metres, world frame)") from e
        if arr.shape != (21, 3):
            self._fault("malformed")
            raise DataError(f"keypoints must have shape (21, 3) (metres, world frame), got {arr.shape}")
        dt = self._dt(t_s)
        if dt is None or np.fmax.reduce(np.abs(arr), axis=None) > self.config.max_abs_coord_m:  # inf or far
            return self._fault("malformed")  # (fmax skips NaN: missing keypoints are not malformed)
        if math.isnan(np.add.reduce(arr.take(_PALM_FLAT))):  # values are NaN or bounded here: NaN iff one is
            return self._lost(dt)
        self._lost_s = 0.0
        if self._ended:
            self._stepper.reset()
            self._ended = False
        try:
            raw = self._stepper.step(arr)
        except (ValueError, FloatingPointError, DataError):
            return self._fault("model-error")
        self.status = "ok"
        return self.safety.apply(raw, dt)

    def _dt(self, t_s: float | None) -> float | None:
        if t_s is None:
            return 1.0 / self.config.rate_hz
        t = float(t_s)
        if not math.isfinite(t) or (self._last_t is not None and t <= self._last_t):
            return None
        dt = 1.0 / self.config.rate_hz if self._last_t is None else t - self._last_t
        self._last_t = t
        if dt > self.config.hand_timeout_s:  # stale stream: start a new interaction from rest
            self.safety.stop()
            self._ended = True
            dt = 1.0 / self.config.rate_hz
        return dt

    def _lost(self, dt: float) -> np.ndarray:
        self._lost_s += dt
        if self._lost_s > self.config.hand_timeout_s:
            self._ended = True
            self.status = "hand-lost"
            return self.safety.stop()
        self.status = "hand-missing"
        return self.safety.decay(dt)

    def _fault(self, why: str) -> np.ndarray:
        self.status = why
        self._ended = True
        return self.safety.stop()
