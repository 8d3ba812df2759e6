"""Synthetic backend: projections of known 3D keypoints with pixel noise and dropouts."""

from __future__ import annotations

import numpy as np

from cchp.core.errors import DataError
from collect.detectors.base import N_KEYPOINTS, HandDetector, Keypoints2D
from collect.geometry import Calibration


class SyntheticDetector(HandDetector):
    """Detects the hand ``xyz[index]`` ((T, 21, 3) metres, world frame) in camera ``cam`` of ``calib``.

    Gaussian pixel noise ``noise_px``; each keypoint goes missing with probability ``dropout``; confidences
    are ``conf`` where seen. Frames beyond T, and NaN keypoints, are not detected.
    """

    name = "synthetic"

    def __init__(self, calib: Calibration, xyz: np.ndarray, noise_px: float = 1.0, dropout: float = 0.0,
                 conf: float = 0.9, seed: int = 0) -> None:
        self.xyz = np.asarray(xyz, dtype=np.float64)
        if self.xyz.ndim != 3 or self.xyz.shape[1:] != (N_KEYPOINTS, 3):
            raise DataError(f"synthetic hand must be (T, 21, 3) metres, got {self.xyz.shape}")
        if noise_px < 0 or not 0 <= dropout < 1 or not 0 < conf <= 1:
            raise DataError("noise_px >= 0, dropout in [0, 1), conf in (0, 1]")
        self.calib, self.noise_px, self.dropout, self.conf = calib, float(noise_px), float(dropout), float(conf)
        self._rng = np.random.default_rng(seed)

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        if not 0 <= index < len(self.xyz):
            return Keypoints2D.missing()
        camera = self.calib.camera(cam)
        uv = camera.project(self.xyz[index]) + self._rng.normal(0, self.noise_px, (N_KEYPOINTS, 2))
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        keep = inside & (self._rng.random(N_KEYPOINTS) >= self.dropout)
        return Keypoints2D(np.where(keep[:, None], uv, np.nan), np.where(keep, self.conf, 0.0))
