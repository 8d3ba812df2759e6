"""The one small contract every twist model honours (CCHP, RANP, LSTM, motion cloning).

``eval``, ``validate``, ``run`` and the demo use only these names, so none of
them special-cases a model.

Shapes and units: ``x`` is (n, 21, 3) float32 keypoints in metres, world
frame, NaN where missing; ``y`` is (n, 6) float32 box twist
(vx, vy, vz [m/s], wx, wy, wz [rad/s]) in the world frame. A context is a
sequence of ``(x, y)`` clips of one user.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

Context = Sequence[tuple[np.ndarray, np.ndarray]]


@runtime_checkable
class Stepper(Protocol):
    """Online, one frame at a time, carrying recurrent state (no safety filter here)."""

    def reset(self) -> None: ...

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints -> (6,) raw twist prediction."""
        ...


@runtime_checkable
class TwistModel(Protocol):
    """A trained model: ``name`` (``"cchp"``, ``"ranp"``, ``"lstm"``, ``"mc"``) and whether it uses context."""

    name: str
    uses_context: bool

    def predict(self, x: np.ndarray, context: Context | None = None) -> np.ndarray:
        """Whole clip: (n, 21, 3) -> (n, 6) mean twist prediction (deterministic)."""
        ...

    def stepper(self, context: Context | None = None) -> Stepper:
        """A fresh online stepper with the context encoded once."""
        ...
