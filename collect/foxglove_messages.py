"""Viewer topics: Foxglove messages that show the hand, the box and the cameras.

All builders return plain dicts in the exact field layout of the Foxglove
well-known schemas (:mod:`collect.schemas`). Frames: ``world`` is the
calibration board (z up); ``box`` the tracked box; each camera's frame is
named after it (OpenCV axes: x right, y down, z forward). A FrameTransform
gives the pose of ``child_frame_id`` in ``parent_frame_id``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import from_matrix
from collect import topics
from collect.geometry import Calibration, CameraModel
from collect.hand_topology import BONES, N_KEYPOINTS
from collect.messages import keypoint_reprs, stamp

#: sphere diameter of a keypoint, bone line thickness, metres
KEYPOINT_DIAMETER_M = 0.012
BONE_THICKNESS_M = 0.004
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_FINGER_COLORS = ((0.95, 0.95, 0.95), (0.95, 0.35, 0.25), (0.95, 0.75, 0.2), (0.3, 0.8, 0.35),
                  (0.25, 0.55, 0.95), (0.7, 0.4, 0.9))


def _color(i: int) -> dict[str, float]:
    r, g, b = _FINGER_COLORS[0 if i == 0 else 1 + (i - 1) // 4]
    return {"r": r, "g": g, "b": b, "a": 1.0}


_KP_COLORS = tuple(_color(i) for i in range(N_KEYPOINTS))
_BONE_COLOR = {"r": 0.9, "g": 0.9, "b": 0.9, "a": 0.8}
_SIZE = {"x": KEYPOINT_DIAMETER_M, "y": KEYPOINT_DIAMETER_M, "z": KEYPOINT_DIAMETER_M}


def _xyz(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    x, y, z = (float(a) for a in v)
    return {"x": x, "y": y, "z": z}


def _quat(q: Sequence[float] | np.ndarray) -> dict[str, float]:
    x, y, z, w = (float(a) for a in q)
    return {"x": x, "y": y, "z": z, "w": w}


def _pose_arrays(position: np.ndarray, quat_xyzw: np.ndarray) -> tuple[list[float], list[float]]:
    """Checked pose as plain floats (this runs per frame: plain Python beats numpy on 7 numbers)."""
    try:
        p = [float(v) for v in (position.tolist() if hasattr(position, "tolist") else position)]
        q = [float(v) for v in (quat_xyzw.tolist() if hasattr(quat_xyzw, "tolist") else quat_xyzw)]
    except (TypeError, ValueError) as e:
        raise DataError("a pose needs a (3,) position [m] and a (4,) quaternion xyzw") from e
    norm = math.sqrt(sum(v * v for v in q))
    if len(p) != 3 or len(q) != 4 or not all(map(math.isfinite, p + q)) or norm == 0:
        raise DataError("a pose needs a finite (3,) position [m] and a finite, non-zero (4,) quaternion xyzw")
    return p, [v / norm for v in q]


def frame_transform(t_ns: int, parent: str, child: str, position: np.ndarray,
                    quat_xyzw: np.ndarray) -> dict[str, Any]:
    """foxglove.FrameTransform: pose of ``child`` in ``parent``; ``position`` (3,) m, ``quat_xyzw`` (4,)."""
    p, q = _pose_arrays(position, quat_xyzw)
    return {"timestamp": stamp(t_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _xyz(p), "rotation": _quat(q)}


def box_frame_transform(t_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> dict[str, Any]:
    """foxglove.FrameTransform world -> box (the box pose in the world frame)."""
    return frame_transform(t_ns, "world", "box", position, quat_xyzw)


def box_pose_in_frame(t_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> dict[str, Any]:
    """foxglove.PoseInFrame: the box pose in the world frame (``position`` (3,) m, ``quat_xyzw`` (4,))."""
    p, q = _pose_arrays(position, quat_xyzw)
    return {"timestamp": stamp(t_ns), "frame_id": "world", "pose": {"position": _xyz(p), "orientation": _quat(q)}}


def camera_transform(t_ns: int, cam: CameraModel) -> dict[str, Any]:
    """foxglove.FrameTransform world -> camera: centre ``-R^T t`` and rotation ``R^T`` (camera axes in world)."""
    return frame_transform(t_ns, "world", cam.name, cam.center, from_matrix(cam.R.T))


def camera_calibration(t_ns: int, cam: CameraModel) -> dict[str, Any]:
    """foxglove.CameraCalibration of ``cam`` (plumb_bob distortion, identity rectification)."""
    P = np.hstack([cam.K, np.zeros((3, 1))])
    return {"timestamp": stamp(t_ns), "frame_id": cam.name, "width": int(cam.width), "height": int(cam.height),
            "distortion_model": "plumb_bob", "D": cam.dist.tolist(), "K": cam.K.ravel().tolist(),
            "R": np.eye(3).ravel().tolist(), "P": P.ravel().tolist()}


def camera_messages(t_ns: int, calibration: Calibration) -> list[tuple[str, str, dict[str, Any]]]:
    """``(topic, schema_name, message)`` for every camera: its calibration and its world -> camera /tf."""
    out = []
    for cam in calibration.cameras:
        out.append((topics.per_camera(topics.CAMERA_CALIBRATION, cam.name), "foxglove.CameraCalibration",
                    camera_calibration(t_ns, cam)))
        out.append((topics.TF, "foxglove.FrameTransform", camera_transform(t_ns, cam)))
    return out


def hand_scene_update(t_ns: int, xyz: np.ndarray) -> dict[str, Any]:
    """foxglove.SceneUpdate of one hand frame: a sphere per keypoint and a line per bone.

    ``xyz`` (21, 3) metres, world frame, NaN = missing (its sphere and bones are left out).
    The entity ``hand`` replaces the previous frame's; it carries every primitive array Foxglove's
    schema requires (the unused ones empty).
    """
    a = np.asarray(xyz, dtype=float)
    if a.shape != (N_KEYPOINTS, 3):
        raise DataError(f"xyz must have shape ({N_KEYPOINTS}, 3), got {a.shape}")
    ok = np.isfinite(a).all(axis=1).tolist()
    pts = a.tolist()
    spheres = [{"pose": {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": _IDENTITY},
                "size": _SIZE, "color": _KP_COLORS[i]} for i, (p, good) in enumerate(zip(pts, ok)) if good]
    line_pts = []
    for i, j in BONES:
        if ok[i] and ok[j]:
            pi, pj = pts[i], pts[j]
            line_pts.append({"x": pi[0], "y": pi[1], "z": pi[2]})
            line_pts.append({"x": pj[0], "y": pj[1], "z": pj[2]})
    ts = stamp(t_ns)
    lines = [{"type": 2, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _IDENTITY},
              "thickness": BONE_THICKNESS_M, "scale_invariant": False, "points": line_pts,
              "color": _BONE_COLOR, "colors": [], "indices": []}] if line_pts else []
    entity = {"timestamp": ts, "frame_id": "world", "id": "hand", "lifetime": {"sec": 0, "nsec": 0},
              "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": spheres, "cylinders": [],
              "lines": lines, "triangles": [], "texts": [], "models": []}
    return {"deletions": [], "entities": [entity]}


def compressed_image(t_ns: int, cam: str, data: bytes, fmt: str = "jpeg") -> dict[str, Any]:
    """foxglove.CompressedImage of camera ``cam``: encoded image bytes (base64 in JSON), ``fmt`` 'jpeg' | 'png'."""
    import base64

    if fmt not in ("jpeg", "png", "webp", "avif"):
        raise DataError(f"image format must be jpeg, png, webp or avif, got {fmt!r}")
    return {"timestamp": stamp(t_ns), "frame_id": cam, "data": base64.b64encode(bytes(data)).decode("ascii"),
            "format": fmt}


def hand_image_annotations(t_ns: int, uv: np.ndarray) -> dict[str, Any]:
    """foxglove.ImageAnnotations of one camera's 2D hand: keypoints as points, bones as a line list.

    ``uv`` (21, 2) distorted pixels, NaN = not detected (left out).
    """
    a = np.asarray(uv, dtype=float)
    if a.shape != (N_KEYPOINTS, 2):
        raise DataError(f"uv must have shape ({N_KEYPOINTS}, 2), got {a.shape}")
    ok = np.isfinite(a).all(axis=1).tolist()
    pts = a.tolist()
    ts = stamp(t_ns)
    kp = [{"x": p[0], "y": p[1]} for p, good in zip(pts, ok) if good]
    bones = [{"x": pts[k][0], "y": pts[k][1]} for i, j in BONES if ok[i] and ok[j] for k in (i, j)]
    white = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 0.9}
    red = {"r": 0.95, "g": 0.3, "b": 0.2, "a": 1.0}
    return {"circles": [], "texts": [], "points": [
        {"timestamp": ts, "type": 4, "points": bones, "outline_color": white, "outline_colors": [],
         "fill_color": white, "thickness": 2.0},
        {"timestamp": ts, "type": 1, "points": kp, "outline_color": red, "outline_colors": [],
         "fill_color": red, "thickness": 5.0}]}


def _compact(obj: Any) -> str:
    import json

    return json.dumps(obj, separators=(",", ":"))


_SPHERE_TAIL = tuple(f',"orientation":{_compact(_IDENTITY)}}},"size":{_compact(_SIZE)},"color":{_compact(c)}}}'
                     for c in _KP_COLORS)
_LINE_HEAD = ('{"type":2,"pose":{"position":{"x":0.0,"y":0.0,"z":0.0},"orientation":' + _compact(_IDENTITY)
              + '},"thickness":' + repr(BONE_THICKNESS_M) + ',"scale_invariant":false,"points":[')
_LINE_TAIL = '],"color":' + _compact(_BONE_COLOR) + ',"colors":[],"indices":[]}'


def hand_scene_update_json(t_ns: int, xyz: np.ndarray,
                           reprs: list[tuple[str, str, str] | None] | None = None) -> bytes:
    """The compact JSON bytes of :func:`hand_scene_update` (same message), built without a dict walk.

    The recorder writes one per hand frame, so this path formats each coordinate once (or takes
    ``reprs`` from :func:`collect.messages.keypoint_reprs`) and splices pre-encoded constants
    (colours, sizes, orientations) around it.
    """
    r = keypoint_reprs(xyz) if reprs is None else reprs
    ok = [p is not None for p in r]
    pos = ['{"x":' + p[0] + ',"y":' + p[1] + ',"z":' + p[2] + "}" if p is not None else "" for p in r]
    spheres = ",".join('{"pose":{"position":' + pos[i] + _SPHERE_TAIL[i] for i in range(N_KEYPOINTS) if ok[i])
    bones = ",".join(pos[i] + "," + pos[j] for i, j in BONES if ok[i] and ok[j])
    lines = _LINE_HEAD + bones + _LINE_TAIL if bones else ""
    ts = stamp(t_ns)
    return ('{"deletions":[],"entities":[{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","id":"hand",'
            '"lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],'
            '"spheres":[%s],"cylinders":[],"lines":[%s],"triangles":[],"texts":[],"models":[]}]}'
            % (ts["sec"], ts["nsec"], spheres, lines)).encode()
