"""Virtual cameras for the synthetic renderer and the capture tests.

A camera is placed by its centre ``eye`` (metres, world frame: board on the
table, z up) and the world point ``target`` it looks at; image "up" is the
world +z projected into the image (OpenCV camera frame: x right, y down,
z forward).
"""

from __future__ import annotations

import numpy as np

from cchp.errors import DataError
from collect.geometry import Calibration, CameraModel


def look_at(name: str, eye, target, *, width: int = 640, height: int = 480, focal_px: float = 600.0,
            dist=None, up=(0.0, 0.0, 1.0)) -> CameraModel:
    """A pinhole :class:`CameraModel` at ``eye`` (3,) looking at ``target`` (3,), metres, world frame."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-6:
        raise DataError("camera eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        raise DataError("camera looks along the up vector; choose another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world -> world->camera rotation
    t = -R @ eye
    K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
    return CameraModel(name=name, width=width, height=height, K=K,
                       dist=np.zeros(5) if dist is None else np.asarray(dist, float), R=R, t=t)


def stereo_rig(baseline_m: float = 0.3, distance_m: float = 0.9, height_m: float = 0.45,
               target=(0.0, 0.0, 0.1), *, width: int = 640, height: int = 480, focal_px: float = 600.0,
               dist=None) -> Calibration:
    """Two cameras ``cam0``/``cam1`` side by side, ``baseline_m`` apart, in front of ``target`` (world frame)."""
    target = np.asarray(target, dtype=float)
    cams = []
    for i, sx in enumerate((-0.5, 0.5)):
        eye = target + np.array([sx * baseline_m, -distance_m, height_m])
        cams.append(look_at(f"cam{i}", eye, target, width=width, height=height, focal_px=focal_px, dist=dist))
    return Calibration(tuple(cams), {})
