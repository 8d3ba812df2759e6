"""The virtual capture scene: two cameras, the user's hand rest pose and the box's home pose.

World frame: the calibration board on the table, z up, metres. The user's
right hand rests at :data:`HAND_REST` and the handler holds the box around
:data:`BOX_HOME`; both cameras stand about 0.9 m in front (-y) and above,
so that the hand and the box stay 0.5-1.2 m from them.
"""

from __future__ import annotations

import numpy as np

from collect.geometry import Calibration
from collect.render import look_at

#: Hand (wrist) rest position, metres, world frame.
HAND_REST = np.array([-0.16, 0.05, 0.28])
#: Box centre home position, metres, world frame.
BOX_HOME = np.array([0.17, 0.05, 0.22])
#: Point the cameras look at, metres, world frame.
TARGET = np.array([0.0, 0.05, 0.22])


def default_rig(baseline_m: float = 0.36, distance_m: float = 0.82, height_m: float = 0.38,
                focal_px: float = 560.0) -> Calibration:
    """Two virtual 640x480 cameras ``cam0`` (left) and ``cam1`` (right) looking at :data:`TARGET`.

    Each camera stands ``distance_m`` in front (-y) of the target and
    ``height_m`` above it, ``baseline_m`` apart along x; no lens distortion.
    """
    cams = []
    for i, sx in enumerate((-0.5, 0.5)):
        eye = TARGET + np.array([sx * baseline_m, -distance_m, height_m])
        cam = look_at(f"cam{i}", eye, TARGET, width=640, height=480, focal_px=focal_px)
        cams.append(cam)
    serials = ("SYN0000", "SYN0001")
    from dataclasses import replace

    cams = [replace(c, serial=s) for c, s in zip(cams, serials)]
    return Calibration(tuple(cams), {"synthetic": True, "baseline_m": float(baseline_m),
                                     "reprojection_error_px": 0.0})
