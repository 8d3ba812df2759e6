"""Pinhole camera models and the calibration file (OpenCV conventions).

A camera maps a world point ``X_w`` (metres, world frame = calibration board
on the table, z up) to camera coordinates ``X_c = R @ X_w + t`` (x right,
y down, z forward) and to pixels with ``K`` and OpenCV's distortion model
``(k1, k2, p1, p2[, k3])``.

Calibration JSON (``format: cchp.calibration``, version 1)::

    {"format": "cchp.calibration", "version": 1,
     "cameras": [{"name": "cam0", "serial": "", "width": 640, "height": 480,
                  "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
                  "dist": [k1, k2, p1, p2, k3],
                  "R": [[...3x3 world->camera...]], "t": [tx, ty, tz]}, ...],
     "metrics": {...reprojection errors, baseline...}}

Every camera is checked when it is built or loaded (:mod:`collect.calib_check`:
finite ``K`` with positive focal lengths and the principal point inside the
image, sane distortion, ``R`` a rotation, finite ``t``) and so is the pair (a
baseline); :meth:`Calibration.load` names the file in its one DataError.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.core.files import atomic_write_bytes, read_json
from collect.calib_check import check_camera, check_pair


@dataclass(frozen=True, eq=False)
class CameraModel:
    """One calibrated camera. ``K`` (3, 3), ``dist`` (5,), ``R`` (3, 3) and ``t`` (3,) world->camera."""

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    serial: str = ""

    def __post_init__(self) -> None:
        for name, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise DataError(f"camera {self.name} {name}: must be a finite {shape} array, got shape {arr.shape}")
            object.__setattr__(self, name, arr)
        dist = np.zeros(5)
        d = np.asarray(self.dist, dtype=float).ravel()
        if d.size > 5 or not np.all(np.isfinite(d)):
            raise DataError(f"camera {self.name} dist: must hold at most 5 finite coefficients [k1, k2, p1, p2, k3]")
        dist[: d.size] = d
        object.__setattr__(self, "dist", dist)
        check_camera(self.name, self.width, self.height, self.K, self.dist, self.R, self.t)

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in the world frame, metres."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix ``K [R | t]`` (undistorted pixels)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, points_w: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points, metres."""
        return np.asarray(points_w, dtype=float) @ self.R.T + self.t

    def project(self, points_w: np.ndarray) -> np.ndarray:
        """(..., 3) world points (m) -> (..., 2) distorted pixel coordinates.

        Points at or behind the camera (z <= 1 mm) and NaN points give NaN.
        """
        pc = self.to_camera(points_w)
        z = pc[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            x, y = pc[..., 0] / z, pc[..., 1] / z
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        u = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
        v = self.K[1, 1] * yd + self.K[1, 2]
        out = np.stack([u, v], axis=-1)
        out[~(z > 1e-3)] = np.nan
        return out

    def to_dict(self) -> dict:
        return {"name": self.name, "serial": self.serial, "width": int(self.width), "height": int(self.height),
                "K": self.K.tolist(), "dist": self.dist.tolist(), "R": self.R.tolist(), "t": self.t.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        try:
            return cls(name=str(d["name"]), width=int(d["width"]), height=int(d["height"]),
                       K=np.array(d["K"], dtype=float), dist=np.array(d.get("dist", [0] * 5), dtype=float),
                       R=np.array(d["R"], dtype=float), t=np.array(d["t"], dtype=float),
                       serial=str(d.get("serial", "")))
        except KeyError as e:
            raise DataError(f"malformed camera entry: field {e} is missing") from e
        except (TypeError, ValueError) as e:
            raise DataError(f"malformed camera entry: {e}") from e


@dataclass(frozen=True, eq=False)
class Calibration:
    """A set of calibrated cameras sharing one world frame, plus quality metrics."""

    cameras: tuple[CameraModel, ...]
    metrics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.cameras:
            raise DataError("a calibration needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise DataError(f"camera names must be unique, got {names}")
        if len(self.cameras) >= 2:
            check_pair((self.cameras[0].name, self.cameras[1].name), (self.cameras[0].center, self.cameras[1].center))

    def camera(self, name: str) -> CameraModel:
        for c in self.cameras:
            if c.name == name:
                return c
        raise DataError(f"no camera {name!r} in the calibration (have {[c.name for c in self.cameras]})")

    @property
    def baseline_m(self) -> float:
        """Distance between the first two camera centres, metres (0 for one camera)."""
        if len(self.cameras) < 2:
            return 0.0
        return float(np.linalg.norm(self.cameras[0].center - self.cameras[1].center))

    def to_dict(self) -> dict:
        return {"format": "cchp.calibration", "version": 1,
                "cameras": [c.to_dict() for c in self.cameras], "metrics": self.metrics}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        if not isinstance(d, dict) or d.get("format") != "cchp.calibration":
            raise DataError("not a calibration file (format must be 'cchp.calibration')")
        if d.get("version") != 1:
            raise DataError(f"unsupported calibration version {d.get('version')!r} (this toolkit reads 1)")
        cams = d.get("cameras")
        if not isinstance(cams, list):
            raise DataError("calibration has no camera list")
        return cls(tuple(CameraModel.from_dict(c) for c in cams), dict(d.get("metrics", {})))

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        """Read and check a calibration file (:mod:`collect.calib_check`); one DataError naming ``path``."""
        d = read_json(path, "calibration")
        try:
            return cls.from_dict(d)
        except DataError as e:
            raise DataError(f"calibration {path}: {e}") from e

    def save(self, path: str | Path) -> None:
        atomic_write_bytes(path, self.to_json().encode())
