"""Physical checks of a calibration: numbers that cannot describe a real camera pair are refused.

Per camera (:func:`check_camera`): ``K`` finite with the layout
``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, positive focal lengths of similar
size (``fy / fx`` within ``[1/MAX_ASPECT, MAX_ASPECT]``), the principal point
inside the image (``-0.5 <= cx <= width - 0.5``, same for ``cy``); distortion
coefficients within :data:`MAX_RADIAL` / :data:`MAX_TANGENTIAL` and, out to the
image corners, a radial factor ``1 + k1 r^2 + k2 r^4 + k3 r^6`` within
:data:`RADIAL_FACTOR` that grows monotonically with ``r`` (the model can be
inverted); ``R`` a rotation (orthonormal to 1e-6, determinant +1) and ``t``
finite, with the camera centre ``-R^T t`` within :data:`MAX_CAMERA_DISTANCE_M`
of the world origin. Handedness: a camera frame is right-handed (x right, y down, z forward)
when ``det R = +1`` and both focal lengths are positive; a reflection or a
negative focal length mirrors the camera and is refused.

For the pair (:func:`check_pair`): the first two cameras are at least
:data:`MIN_BASELINE_M` apart (no triangulation without a baseline).
Every message names the camera and the field; the file readers add the file.
"""

from __future__ import annotations

import numpy as np

from cchp.core.errors import DataError

MAX_ASPECT = 2.0
MAX_RADIAL = 50.0
MAX_TANGENTIAL = 0.5
RADIAL_FACTOR = (0.25, 4.0)
MIN_BASELINE_M = 0.01
#: a camera centre farther than this from the world origin (the board on the table) [m] sees no hand at the
#: table (whose keypoints lie within ``annotate.dataset.MAX_ABS_COORD_M``): a unit slip, or a broken fit
MAX_CAMERA_DISTANCE_M = 10.0


def check_intrinsics(name: str, width: int, height: int, K: np.ndarray) -> None:
    """``K`` (3, 3) of an image ``width`` x ``height`` px (see the module docstring)."""
    if width <= 0 or height <= 0:
        raise DataError(f"camera {name} width/height: the image size must be positive, got {width} x {height}")
    if abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9 or abs(K[2, 1]) > 1e-9 or abs(K[2, 2] - 1) > 1e-9:
        raise DataError(f"camera {name} K: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (fx > 0 and fy > 0):
        raise DataError(f"camera {name} K: focal lengths fx = {fx:g}, fy = {fy:g} px must be positive (a zero "
                        f"focal length projects nothing, a negative one mirrors the image)")
    if not 1 / MAX_ASPECT <= fy / fx <= MAX_ASPECT:
        raise DataError(f"camera {name} K: fy / fx = {fy / fx:.3g} is not a real camera's pixel aspect "
                        f"(fx = {fx:g}, fy = {fy:g} px)")
    if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
        raise DataError(f"camera {name} K: principal point ({cx:g}, {cy:g}) px lies outside the "
                        f"{width} x {height} image")


def check_distortion(name: str, width: int, height: int, K: np.ndarray, dist: np.ndarray) -> None:
    """``dist`` (5,) ``[k1, k2, p1, p2, k3]`` of a camera with intrinsics ``K`` (see the module docstring)."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    if max(abs(k1), abs(k2), abs(k3)) > MAX_RADIAL or max(abs(p1), abs(p2)) > MAX_TANGENTIAL:
        raise DataError(f"camera {name} dist: {list(map(float, dist))} is out of range (|k1|, |k2|, |k3| <= "
                        f"{MAX_RADIAL:g}, |p1|, |p2| <= {MAX_TANGENTIAL:g})")
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], dtype=float)
    xy = (corners - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
    r2 = np.linspace(0.0, float(np.max(np.sum(xy**2, axis=1))), 64)
    factor = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    slope = 1 + 3 * k1 * r2 + 5 * k2 * r2**2 + 7 * k3 * r2**3  # d(r * factor) / dr
    lo, hi = RADIAL_FACTOR
    if not (np.all(factor >= lo) and np.all(factor <= hi) and np.all(slope > 0)):
        raise DataError(f"camera {name} dist: k1, k2, k3 = {k1:g}, {k2:g}, {k3:g} fold or stretch the image "
                        f"beyond any real lens within its corners (radial factor {factor.min():.3g}..{factor.max():.3g}"
                        f", allowed {lo:g}..{hi:g}, and it must grow with the radius)")


def check_pose(name: str, R: np.ndarray, t: np.ndarray) -> None:
    """``R`` (3, 3), ``t`` (3,) world -> camera [m]: a proper rotation, and a translation that puts the camera
    centre within :data:`MAX_CAMERA_DISTANCE_M` of the world origin."""
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise DataError(f"camera {name} R: not orthonormal (R R^T differs from I by "
                        f"{np.abs(R @ R.T - np.eye(3)).max():.2g}); R must be a rotation world -> camera")
    if np.linalg.det(R) < 0:
        raise DataError(f"camera {name} R: determinant -1, a reflection: the camera frame would be left-handed "
                        f"(x right, y down, z forward needs determinant +1)")
    far = float(np.linalg.norm(R.T @ t))
    if not far <= MAX_CAMERA_DISTANCE_M:
        raise DataError(f"camera {name} t: puts the camera {far:.3g} m from the world origin (the board on the table; "
                        f"at most {MAX_CAMERA_DISTANCE_M:g} m): t is in metres, world -> camera")


def check_camera(name: str, width: int, height: int, K: np.ndarray, dist: np.ndarray, R: np.ndarray,
                 t: np.ndarray) -> None:
    """Every check of one camera; arrays already shaped (3, 3), (5,), (3, 3), (3,) and finite."""
    check_intrinsics(name, width, height, K)
    check_distortion(name, width, height, K, dist)
    check_pose(name, R, t)


def check_pair(names: tuple[str, str], centres: tuple[np.ndarray, np.ndarray]) -> None:
    """The first two cameras (``centres`` in the world frame, metres) form a stereo pair with a baseline."""
    d = float(np.linalg.norm(centres[0] - centres[1]))
    if not d >= MIN_BASELINE_M:
        raise DataError(f"cameras {names[0]} and {names[1]} R, t: their centres are {d * 1000:.1f} mm apart; a "
                        f"stereo pair needs a baseline of at least {MIN_BASELINE_M * 1000:.0f} mm")
