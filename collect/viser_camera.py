"""Pointing a viser page's camera at what it shows (the review app and the cue display).

viser's default camera sits metres away from the origin; a hand and a box at a
table are a few pixels in the middle of the page there. :func:`frame_view`
puts the camera at a distance that fits the given points, for new pages (the
initial camera, also what "Reset View" returns to) and for every page already
open.
"""

from __future__ import annotations

import numpy as np

__all__ = ["frame_view", "view_pose"]

#: from where the camera looks at the scene: front-right, above (world frame, z up)
_DIRECTION = np.array([1.0, -1.3, 0.9]) / np.linalg.norm([1.0, -1.3, 0.9])


def view_pose(points: np.ndarray, min_distance_m: float = 0.4, scale: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """(camera position (3,), look-at point (3,)) in metres, world frame, that frame ``points`` (N, 3).

    The camera looks at the centre of the points' bounding box from
    ``scale`` times its diagonal (at least ``min_distance_m``); NaN rows are
    ignored; no finite point frames the origin.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return _DIRECTION * min_distance_m, np.zeros(3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    distance = max(min_distance_m, scale * float(np.linalg.norm(hi - lo)))
    return centre + _DIRECTION * distance, centre


def frame_view(server, points: np.ndarray, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Point ``server``'s (a ``viser.ViserServer``) initial camera and every open page's camera at ``points``."""
    position, look_at = view_pose(points, **kw)
    server.initial_camera.position = tuple(position)
    server.initial_camera.look_at = tuple(look_at)
    server.initial_camera.up = (0.0, 0.0, 1.0)
    for client in server.get_clients().values():
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(position)
            client.camera.look_at = tuple(look_at)
    return position, look_at
