"""The box the handler moves: a cube with one ArUco marker (DICT_4X4_50) per face.

The only place the synthesiser's marker layout lives. Box frame: origin at
the cube centre, axes along its edges. Marker ids 0-5 sit on the faces
+x, -x, +y, -y, +z, -z. Corners follow OpenCV's ArUco order (top-left,
top-right, bottom-right, bottom-left) seen from outside the face.
"""

from __future__ import annotations

import numpy as np

#: Cube edge, metres.
BOX_SIZE_M = 0.12
#: Printed marker side, metres.
MARKER_SIZE_M = 0.09
ARUCO_DICT = "DICT_4X4_50"

# (outward normal, marker "up" direction in the box frame) per face, id = index
_FACES = ((( 1, 0, 0), (0, 0, 1)), ((-1, 0, 0), (0, 0, 1)), ((0, 1, 0), (0, 0, 1)),
          ((0, -1, 0), (0, 0, 1)), ((0, 0, 1), (0, 1, 0)), ((0, 0, -1), (0, -1, 0)))


def marker_ids() -> np.ndarray:
    """(6,) int marker ids, one per face."""
    return np.arange(len(_FACES))


def face_normals() -> np.ndarray:
    """(6, 3) outward face normals in the box frame."""
    return np.array([f[0] for f in _FACES], dtype=float)


def marker_corners() -> np.ndarray:
    """(6, 4, 3) marker corners in the box frame, metres, OpenCV corner order seen from outside."""
    out = np.empty((len(_FACES), 4, 3))
    h = MARKER_SIZE_M / 2
    for i, (normal, up) in enumerate(_FACES):
        n, u = np.array(normal, float), np.array(up, float)
        right = np.cross(u, n)  # seen from outside (looking along -n), +right is to the viewer's right
        c = n * BOX_SIZE_M / 2
        out[i] = [c + h * (-right + u), c + h * (right + u), c + h * (right - u), c + h * (-right - u)]
    return out
