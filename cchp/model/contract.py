"""The one small contract every twist model honours (CCHP, RANP, LSTM, motion cloning), and the context size.

``eval``, ``validate``, ``run``, the study and the demo use only these names,
so none of them special-cases a model.

Shapes and units: ``x`` is (n, 21, 3) float32 keypoints in metres, world
frame, NaN where missing; ``y`` is (n, 6) float32 box twist
(vx, vy, vz [m/s], wx, wy, wz [rad/s]) in the world frame. A context is a
sequence of ``(x, y)`` clips of one user.

No torch and no numpy at import: the command line reads :data:`CONTEXT_CLIPS` and :data:`FIVE_MINUTE_CLIPS`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

#: clips in a user's context: the paper's Table I protocol (training contexts, every Table I setting,
#: and the default of every command that draws a context)
CONTEXT_CLIPS = 6

#: clips a new user records in the five-minute context session (``cchp context new-user``): Table I's
#: second New-user column (``cchp eval --long-context-clips``)
FIVE_MINUTE_CLIPS = 32

#: Table I's Noisy setting (the paper's section VI): per frame, the hand is turned about the wrist by a
#: Gaussian axis-angle of this sigma per axis (rad) and moved by a Gaussian of this sigma per axis (m)
NOISY_SIGMA_R_RAD = 0.025
NOISY_SIGMA_T_M = 0.005

Context = Sequence[tuple["np.ndarray", "np.ndarray"]]


@runtime_checkable
class Stepper(Protocol):
    """Online, one frame at a time, carrying recurrent state (no safety filter here)."""

    def reset(self) -> None:
        """Start a new interaction (recurrent state cleared)."""
        ...

    def step(self, frame: "np.ndarray") -> "np.ndarray":
        """(21, 3) keypoints (m, world, NaN = missing) -> (6,) raw twist prediction (m/s, rad/s, world)."""
        ...


@runtime_checkable
class TwistModel(Protocol):
    """A trained model: ``name`` (a registry architecture, ``cchp.model.REGISTRY``, for the toolkit's own
    models) and whether it uses a context."""

    name: str
    uses_context: bool

    def predict(self, x: "np.ndarray", context: Context | None = None) -> "np.ndarray":
        """Whole clip: (n, 21, 3) keypoints (m, world) -> (n, 6) mean twist (m/s, rad/s, world), deterministic."""
        ...

    def stepper(self, context: Context | None = None) -> Stepper:
        """A fresh online stepper with the context encoded once."""
        ...


@runtime_checkable
class BatchTwistModel(TwistModel, Protocol):
    """A :class:`TwistModel` that also predicts many clips at once (every model of the registry; Table I
    uses it)."""

    def predict_many(self, xs: Sequence["np.ndarray"], contexts: Sequence[Sequence] | None = None
                     ) -> list["np.ndarray"]:
        """Clips xs (n_i, 21, 3) m with their contexts (lists of clips with ``id``, ``x``, ``y``,
        ``features``; ignored by context-free models) -> list of (n_i, 6) m/s rad/s, world frame."""
        ...
