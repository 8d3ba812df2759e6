"""The detector interface: one camera frame in, 21 hand keypoints in pixels out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError

N_KEYPOINTS = 21


class DetectorError(DataError):
    """A detector could not deliver a frame's keypoints (malformed output, missing file, timeout)."""


class DetectorUnavailable(DataError):
    """A detector cannot run here: its package or its model files are missing (the message says how to
    install them); the command line words it as a usage error of its ``--detector``."""


@dataclass(frozen=True, eq=False)
class Keypoints2D:
    """``uv`` (21, 2) distorted pixels, NaN where not detected; ``conf`` (21,) in [0, 1], 0 where not detected."""

    uv: np.ndarray
    conf: np.ndarray

    def __post_init__(self) -> None:
        uv = np.asarray(self.uv, dtype=np.float64)
        conf = np.asarray(self.conf, dtype=np.float64)
        if uv.shape != (N_KEYPOINTS, 2) or conf.shape != (N_KEYPOINTS,):
            raise DataError(f"hand keypoints must be (21, 2) and (21,), got {uv.shape} and {conf.shape}")
        missing = ~np.all(np.isfinite(uv), axis=1) | ~(conf > 0)
        uv = uv.copy()
        uv[missing] = np.nan
        conf = np.where(missing, 0.0, np.clip(conf, 0.0, 1.0))
        object.__setattr__(self, "uv", uv)
        object.__setattr__(self, "conf", conf)

    @classmethod
    def missing(cls) -> "Keypoints2D":
        return cls(np.full((N_KEYPOINTS, 2), np.nan), np.zeros(N_KEYPOINTS))

    @property
    def seen(self) -> bool:
        return bool(np.any(self.conf > 0))


class HandDetector(ABC):
    """``detect(cam, index, t_ns, image)`` -> :class:`Keypoints2D` of the right hand in that frame.

    ``cam`` is the camera name, ``index`` the frame index in that camera's stream, ``t_ns`` its capture time
    and ``image`` the BGR frame (None when the backend does not need pixels). Raises :class:`DetectorError`
    for a frame it cannot process; the recorder turns that into a ``detector_error`` health event.
    """

    name: str = "detector"

    @abstractmethod
    def detect(self, cam: str, index: int, t_ns: int, image: np.ndarray | None) -> Keypoints2D:
        """Keypoints of one frame."""

    def close(self) -> None:
        """Release resources (default: none)."""


class NoHandDetector(HandDetector):
    """Detects nothing: for box-only sessions (every hand frame is recorded as not seen)."""

    name = "none"

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        return Keypoints2D.missing()
