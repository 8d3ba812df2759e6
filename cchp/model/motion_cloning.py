"""Motion cloning, Table I's first baseline, under the model contract: pure numpy, context-free.

:class:`MotionCloning` mirrors the hand's twist to the end effector: the
wrist velocity and the palm angular velocity (causal moving average over
``window`` frames, world frame) mapped by a fitted gain and frame,
``v = g_v Q_v v_hand``, ``w = g_w Q_w w_hand``, with ``Q`` orthogonal
(a reflection allowed: users often mirror) fitted by scaled Procrustes on
the train clips. (The other baselines: the LSTM, :mod:`cchp.model.lstm`;
RANP, CCHP without the y_{t-1} input, :func:`cchp.model.RANP`.)
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from cchp.features.hand import FeatureStream, check_keypoints, clip_features

_WRIST_VEL = slice(60, 63)
_PALM_OMEGA = slice(132, 135)


def causal_mean(a: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` rows (fewer at the start) for each row of a (n, d)."""
    c = np.cumsum(np.concatenate([np.zeros((1, a.shape[1])), a]), axis=0)
    idx = np.arange(1, a.shape[0] + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)[:, None]


def hand_twist(x: np.ndarray, rate_hz: float, window: int) -> np.ndarray:
    """(n, 21, 3) keypoints -> (n, 6) smoothed hand twist (wrist velocity m/s, palm rate rad/s, world)."""
    f = clip_features(x, rate_hz).astype(np.float64)
    return causal_mean(np.concatenate([f[:, _WRIST_VEL], f[:, _PALM_OMEGA]], axis=1), window)


def procrustes(hand: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Orthogonal Q (3, 3) (reflections allowed) and gain g >= 0 minimising |target - g Q hand|^2.

    hand, target: (n, 3). The least-squares optimum: Q = U V^T from the SVD
    of ``target^T hand``; g = trace(S) / |hand|^2.
    """
    m = target.T @ hand
    u, s, vt = np.linalg.svd(m)
    q = u @ vt
    denom = float((hand**2).sum())
    return q, (float(s.sum()) / denom if denom > 0 else 0.0)


@dataclass(frozen=True)
class MotionCloningParams:
    """Fitted mapping: Q_v, Q_w (3, 3) orthogonal, gains g_v [1], g_w [1], ``window`` frames, ``rate_hz``."""

    q_v: tuple
    g_v: float
    q_w: tuple
    g_w: float
    window: int = 5
    rate_hz: float = 30.0

    def __post_init__(self) -> None:
        for q in (self.q_v, self.q_w):
            m = np.asarray(q, float)
            if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
                raise DataError("motion cloning frames must be orthogonal 3x3 matrices")
        if self.window < 1 or not self.rate_hz > 0 or self.g_v < 0 or self.g_w < 0:
            raise DataError("motion cloning needs window >= 1, rate_hz > 0 and non-negative gains")

    def to_dict(self) -> dict:
        """Plain Python numbers only (checkpoints load with ``weights_only=True``)."""
        plain = lambda q: [[float(v) for v in row] for row in q]  # noqa: E731
        return {"q_v": plain(self.q_v), "g_v": float(self.g_v), "q_w": plain(self.q_w), "g_w": float(self.g_w),
                "window": int(self.window), "rate_hz": float(self.rate_hz)}

    @classmethod
    def from_dict(cls, d: dict) -> "MotionCloningParams":
        """The inverse of :meth:`to_dict` (the ``config`` of an MC checkpoint)."""
        return cls(**{**d, "q_v": tuple(map(tuple, d["q_v"])), "q_w": tuple(map(tuple, d["q_w"]))})


class MotionCloning:
    """Motion cloning (Table I's MC) under the model contract; see the module docstring."""

    name = "mc"
    uses_context = False

    def __init__(self, params: MotionCloningParams | None = None) -> None:
        eye = tuple(map(tuple, np.eye(3)))
        self.params = params or MotionCloningParams(eye, 1.0, eye, 1.0)
        self.meta: dict = {}
        self._qv = np.asarray(self.params.q_v, float)
        self._qw = np.asarray(self.params.q_w, float)

    @classmethod
    def fit(cls, clips: Sequence, window: int = 5, rate_hz: float = 30.0) -> "MotionCloning":
        """Fit gain and frame on train clips (objects with ``x`` (n, 21, 3) and ``y`` (n, 6))."""
        if not clips:
            raise DataError("motion cloning needs at least one train clip to fit")
        hand = np.concatenate([hand_twist(c.x, rate_hz, window) for c in clips])
        y = np.concatenate([np.asarray(c.y, float) for c in clips])
        qv, gv = procrustes(hand[:, :3], y[:, :3])
        qw, gw = procrustes(hand[:, 3:], y[:, 3:])
        tup = lambda m: tuple(map(tuple, m.tolist()))  # noqa: E731
        return cls(MotionCloningParams(tup(qv), gv, tup(qw), gw, window, rate_hz))

    def map(self, hand: np.ndarray) -> np.ndarray:
        """(n, 6) hand twist -> (n, 6) end-effector twist."""
        p = self.params
        return np.concatenate([p.g_v * hand[:, :3] @ self._qv.T, p.g_w * hand[:, 3:] @ self._qw.T], axis=1)

    @property
    def rate_hz(self) -> float:
        """The frame rate the fit assumed (Hz)."""
        return self.params.rate_hz

    def predict(self, x: np.ndarray, context=None) -> np.ndarray:
        """(n, 21, 3) keypoints (m, world) -> (n, 6) twist (m/s, rad/s, world); the context is ignored."""
        x = check_keypoints(x, "x")
        return self.map(hand_twist(x, self.params.rate_hz, self.params.window)).astype(np.float32)

    def predict_many(self, xs, contexts=None) -> list[np.ndarray]:
        """:meth:`predict` of each (n_i, 21, 3) keypoint clip (m, world) -> list of (n_i, 6) (m/s, rad/s, world)."""
        return [self.predict(x) for x in xs]

    def stepper(self, context=None) -> "MotionCloningStepper":
        """Motion cloning one (21, 3) frame at a time (the context is ignored)."""
        return MotionCloningStepper(self)


class MotionCloningStepper:
    """Motion cloning one frame at a time (same output as ``predict`` on the frames so far)."""

    def __init__(self, model: MotionCloning) -> None:
        self.model = model
        self.stream = FeatureStream(model.params.rate_hz)
        self.reset()

    def reset(self) -> None:
        """Start a new interaction (new feature stream, empty average)."""
        self.stream.reset()
        self.buf: deque[np.ndarray] = deque(maxlen=self.model.params.window)

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world; NaN = missing) -> (6,) twist (m/s, rad/s, world)."""
        f = self.stream.push(frame).astype(np.float64)
        self.buf.append(np.concatenate([f[_WRIST_VEL], f[_PALM_OMEGA]]))
        return self.model.map(np.mean(self.buf, axis=0)[None])[0]
