"""Typed builders for the project messages of a recording (``cchp.*`` schemas).

Every builder takes numpy arrays in SI units and returns the JSON-ready dict
that :meth:`collect.recording.RecordingWriter.write` stores. Missing values
(NaN, or a keypoint with any NaN coordinate) become ``null``; readers turn
``null`` back into NaN. Times are int nanoseconds, stored as
``{"sec": int, "nsec": int}``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from cchp.core.errors import DataError
from collect.hand_topology import N_KEYPOINTS
from collect.protocol import CueSpec, Protocol

VERSION = 1
HEALTH_KINDS = ("drop", "duplicate", "late", "stall", "detector_error", "tracking_lost", "other")
CUE_EVENTS = ("countdown", "start", "end")


def stamp(t_ns: int) -> dict[str, int]:
    """Int nanoseconds (>= 0) -> ``{"sec", "nsec"}``."""
    t = int(t_ns)
    if t < 0:
        raise DataError(f"timestamps are nanoseconds >= 0, got {t}")
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def stamp_ns(ts: Mapping[str, int]) -> int:
    """``{"sec", "nsec"}`` -> int nanoseconds."""
    return int(ts["sec"]) * 1_000_000_000 + int(ts["nsec"])


def points_or_null(arr: np.ndarray, dim: int, name: str) -> list[list[float] | None]:
    """(21, dim) float array -> list of 21 ``[..]`` or ``None`` where any coordinate is non-finite."""
    a = np.asarray(arr, dtype=np.float64)
    if a.shape != (N_KEYPOINTS, dim):
        raise DataError(f"{name} must have shape ({N_KEYPOINTS}, {dim}), got {a.shape}")
    ok = cast(list, np.isfinite(a).all(axis=1).tolist())
    return [row if good else None for row, good in zip(a.tolist(), ok)]


def floats_or_null(arr: np.ndarray | Sequence[float], n: int, name: str) -> list[float | None]:
    """(n,) float array -> list of floats, ``None`` where non-finite."""
    a = np.asarray(arr, dtype=np.float64)
    if a.shape != (n,):
        raise DataError(f"{name} must have shape ({n},), got {a.shape}")
    values = a.tolist()
    ok = np.isfinite(a)
    if ok.all():
        return values
    return [v if good else None for v, good in zip(values, ok.tolist())]


def _number_or_null(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def _floats(v: Any) -> list[float] | None:
    """Plain finite floats of a short vector, or None if any is missing (per-frame path: no numpy)."""
    try:
        out = [float(x) for x in (v.tolist() if hasattr(v, "tolist") else v)]
    except (TypeError, ValueError):
        return None
    return out if all(map(math.isfinite, out)) else None


def _vec(v: Sequence[float] | np.ndarray, keys: str, name: str) -> dict[str, float]:
    a = _floats(v)
    if a is None or len(a) != len(keys):
        raise DataError(f"{name} must be a finite ({len(keys)},) vector, got {np.shape(v)}")
    return dict(zip(keys, a))


def hand2d_message(t_ns: int, cam: str, uv: np.ndarray, conf: np.ndarray, detector: str) -> dict[str, Any]:
    """cchp.HandKeypoints2D: ``uv`` (21, 2) distorted pixels of camera ``cam`` (NaN = not detected), ``conf`` (21,)."""
    return {"timestamp": stamp(t_ns), "frame_id": str(cam), "keypoints": points_or_null(uv, 2, "uv"),
            "confidence": floats_or_null(conf, N_KEYPOINTS, "conf"), "detector": str(detector),
            "version": VERSION}


def hand3d_message(t_ns: int, xyz: np.ndarray, conf: np.ndarray,
                   reproj: np.ndarray | None = None) -> dict[str, Any]:
    """cchp.HandKeypoints3D: ``xyz`` (21, 3) metres, world frame (NaN = missing), ``conf`` (21,),
    ``reproj`` (21,) reprojection error in pixels (None = unknown)."""
    rep = [None] * N_KEYPOINTS if reproj is None else floats_or_null(reproj, N_KEYPOINTS, "reproj")
    return {"timestamp": stamp(t_ns), "frame_id": "world", "keypoints": points_or_null(xyz, 3, "xyz"),
            "confidence": floats_or_null(conf, N_KEYPOINTS, "conf"), "reprojection_error_px": rep,
            "version": VERSION}


def truth_hand_message(t_ns: int, xyz: np.ndarray, conf: np.ndarray | None = None) -> dict[str, Any]:
    """cchp.TruthHand: the true (21, 3) keypoints, metres, world frame; ``conf`` defaults to ones."""
    c = np.ones(N_KEYPOINTS) if conf is None else conf
    return {"timestamp": stamp(t_ns), "frame_id": "world", "keypoints": points_or_null(xyz, 3, "xyz"),
            "confidence": floats_or_null(c, N_KEYPOINTS, "conf"), "version": VERSION}


def aruco_message(t_ns: int, cam: str, ids: Sequence[int], corners: np.ndarray) -> dict[str, Any]:
    """cchp.ArucoDetections: ``ids`` (m,), ``corners`` (m, 4, 2) pixels in OpenCV corner order."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2) if len(ids) else np.zeros((0, 4, 2))
    if c.shape[0] != len(ids) or not np.all(np.isfinite(c)):
        raise DataError(f"aruco corners must be finite ({len(ids)}, 4, 2), got {np.shape(corners)}")
    markers = [{"id": int(i), "corners": cc} for i, cc in zip(ids, c.tolist())]
    return {"timestamp": stamp(t_ns), "frame_id": str(cam), "markers": markers, "version": VERSION}


def box_track_message(t_ns: int, position: np.ndarray | None, quat_xyzw: np.ndarray | None, n_markers: int,
                      reproj_px: float | None, flags: Sequence[str] = (),
                      n_rejected: int | None = None) -> dict[str, Any]:
    """cchp.BoxTrack: box pose in the world frame, ``position`` (3,) metres, ``quat_xyzw`` (4,) unit
    quaternion; either None (or non-finite) means the box was not tracked (``valid`` false).

    ``n_markers`` counts the marker observations (all cameras) the pose rests on, ``n_rejected`` (optional
    field ``n_markers_rejected``; None leaves it out, as older recordings do) those rejected as outliers,
    ``reproj_px`` the RMS corner error of the inliers, pixels."""
    p = None if position is None else _floats(position)
    q = None if quat_xyzw is None else _floats(quat_xyzw)
    valid = p is not None and q is not None
    pos = quat = None
    if p is not None and q is not None:  # valid
        pos = _vec(p, "xyz", "position")
        norm = math.sqrt(sum(v * v for v in q)) if len(q) == 4 else 0.0
        if not 0.9 < norm < 1.1:
            raise DataError(f"quat_xyzw must be a unit (4,) quaternion, got "
                            f"{np.shape(cast(np.ndarray, quat_xyzw))} of norm {norm:.3g}")
        quat = _vec([v / norm for v in q], "xyzw", "quat_xyzw")
    return {"timestamp": stamp(t_ns), "frame_id": "world", "valid": valid, "position": pos,
            "orientation": quat, "n_markers": int(n_markers), "reprojection_error_px": _number_or_null(reproj_px),
            "flags": [str(f) for f in flags], "version": VERSION} | _rejected(n_rejected)


def _rejected(n: int | None) -> dict[str, int]:
    if n is None:
        return {}
    if int(n) < 0:
        raise DataError(f"n_rejected counts rejected marker observations (>= 0), got {n}")
    return {"n_markers_rejected": int(n)}


def cue_message(t_ns: int, event: str, cue: CueSpec, protocol: Protocol) -> dict[str, Any]:
    """cchp.Cue: ``event`` is 'countdown', 'start' or 'end' of ``cue`` within ``protocol``."""
    if event not in CUE_EVENTS:
        raise DataError(f"cue event must be one of {CUE_EVENTS}, got {event!r}")
    return {"timestamp": stamp(t_ns), "event": event, "index": int(cue.index), "label": cue.label,
            "type": cue.motion.type, "duration_s": float(cue.duration_s), "protocol": protocol.name,
            "lin_amplitude_m": float(protocol.lin_amplitude_m),
            "ang_amplitude_rad": float(protocol.ang_amplitude_rad), "version": VERSION}


def health_message(t_ns: int, source: str, kind: str, count: int = 1, detail: str = "") -> dict[str, Any]:
    """cchp.Health: ``count`` events of ``kind`` (see HEALTH_KINDS) seen by ``source`` (e.g. 'cam0')."""
    if kind not in HEALTH_KINDS:
        raise DataError(f"health kind must be one of {HEALTH_KINDS}, got {kind!r}")
    if int(count) < 0:
        raise DataError("health count must be >= 0")
    return {"timestamp": stamp(t_ns), "source": str(source), "kind": kind, "count": int(count),
            "detail": str(detail), "version": VERSION}


def truth_twist_message(t_ns: int, twist: np.ndarray, position: np.ndarray,
                        quat_xyzw: np.ndarray) -> dict[str, Any]:
    """cchp.TruthTwist: true box ``twist`` (6,) (vx vy vz [m/s], wx wy wz [rad/s]) and pose, world frame."""
    tw = np.asarray(twist, dtype=np.float64)
    if tw.shape != (6,):
        raise DataError(f"twist must have shape (6,), got {tw.shape}")
    return {"timestamp": stamp(t_ns), "linear": _vec(tw[:3], "xyz", "twist"),
            "angular": _vec(tw[3:], "xyz", "twist"), "position": _vec(position, "xyz", "position"),
            "orientation": _vec(quat_xyzw, "xyzw", "quat_xyzw"), "version": VERSION}


def truth_style_message(t_ns: int, user: str, family: str, params: Mapping[str, Any], lag_s: float,
                        consistent: bool) -> dict[str, Any]:
    """cchp.TruthStyle: the synthetic user's style family, parameters (JSON-able), reaction lag [s]."""
    return {"timestamp": stamp(t_ns), "user": str(user), "family": str(family), "params": dict(params),
            "lag_s": float(lag_s), "consistent": bool(consistent), "version": VERSION}


def joint_state_message(t_ns: int, clip: str, names: Sequence[str], position: np.ndarray,
                        velocity: np.ndarray, frame_id: str = "base_link") -> dict[str, Any]:
    """cchp.JointState: joint angles ``position`` (n,) [rad] and rates ``velocity`` (n,) [rad/s] of the
    joints ``names`` (n,), in the order given (ROS ``sensor_msgs/JointState`` layout), during ``clip``.

    Joint states are never missing: a non-finite value raises DataError instead of becoming ``null``.
    """
    joint_names = [str(n) for n in names]
    if not joint_names:
        raise DataError("a joint state needs at least one joint name")
    out: dict[str, Any] = {"timestamp": stamp(t_ns), "frame_id": str(frame_id), "clip": str(clip),
                           "name": joint_names}
    for key, unit, arr in (("position", "rad", position), ("velocity", "rad/s", velocity)):
        a = np.asarray(arr, dtype=np.float64)
        if a.shape != (len(joint_names),):
            raise DataError(f"joint {key} must have shape ({len(joint_names)},) (one per name), got {a.shape}")
        if not np.isfinite(a).all():
            raise DataError(f"joint {key} [{unit}] must be finite, got {a.tolist()}")
        out[key] = a.tolist()
    out["version"] = VERSION
    return out


_encode_list = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def keypoint_reprs(xyz: np.ndarray) -> list[tuple[str, str, str] | None]:
    """The JSON text of each of the 21 (21, 3) keypoints' coordinates (None where any is non-finite).

    Formatting floats is the recorder's main cost; the hand message and its
    SceneUpdate share these strings instead of formatting every coordinate twice.
    """
    a = np.asarray(xyz, dtype=np.float64)
    if a.shape != (N_KEYPOINTS, 3):
        raise DataError(f"xyz must have shape ({N_KEYPOINTS}, 3), got {a.shape}")
    ok = cast(list, np.isfinite(a).all(axis=1).tolist())
    return [(repr(x), repr(y), repr(z)) if good else None for (x, y, z), good in zip(a.tolist(), ok)]


def hand3d_message_json(t_ns: int, xyz: np.ndarray, conf: np.ndarray, reproj: np.ndarray | None = None,
                        reprs: list[tuple[str, str, str] | None] | None = None) -> bytes:
    """The compact JSON bytes of :func:`hand3d_message` (the same message); ``reprs`` from
    :func:`keypoint_reprs` of ``xyz`` if already computed."""
    r = keypoint_reprs(xyz) if reprs is None else reprs
    kp = ",".join("[" + ",".join(p) + "]" if p is not None else "null" for p in r)
    c = _encode_list(floats_or_null(conf, N_KEYPOINTS, "conf"))
    rep = ("[" + ",".join(["null"] * N_KEYPOINTS) + "]" if reproj is None
           else _encode_list(floats_or_null(reproj, N_KEYPOINTS, "reproj")))
    ts = stamp(t_ns)
    return ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","keypoints":[%s],"confidence":%s,'
            '"reprojection_error_px":%s,"version":1}' % (ts["sec"], ts["nsec"], kp, c, rep)).encode()
