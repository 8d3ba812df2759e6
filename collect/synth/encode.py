"""The synthetic writer's per-frame messages, JSON-encoded for a whole session at once.

A session has ~17,000 frames and 11 messages a frame; building each message
with the per-message builders of :mod:`collect.messages` and
:mod:`collect.viz` (a numpy check, a ``tolist`` and a dict per message) was
most of the generator's cost. These functions check each input once, for
all frames, convert it to Python floats with one ``tolist`` and build the
same dicts (same keys, same order, same floats), encoded by the same
:func:`collect.mcap_writer.encode_message` (orjson); the hand's 3D
keypoints and their SceneUpdate are the same text as
:func:`collect.messages.hand3d_message_json` and
:func:`collect.viz.hand_scene_update_json` (``repr`` of each coordinate).
The bytes are those of the per-message builders: tests/synth/test_encode.py
compares them message by message. Times are int nanoseconds, ``(n,)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import orjson

from cchp.core.errors import DataError
from collect.hand_topology import BONES, N_KEYPOINTS
from collect.mcap_writer import encode_message
from collect.messages import VERSION
from collect.viz import _LINE_HEAD, _LINE_TAIL, _SPHERE_TAIL  # the SceneUpdate's constant parts

_NS = 1_000_000_000
_ONES = [1.0] * N_KEYPOINTS


def _stamps(t_ns: np.ndarray) -> list[dict[str, int]]:
    """(n,) int ns -> ``{"sec", "nsec"}`` dicts (``collect.messages.stamp``, checked once)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size and int(t.min()) < 0:
        raise DataError(f"timestamps are nanoseconds >= 0, got {int(t.min())}")
    return [{"sec": v // _NS, "nsec": v % _NS} for v in t.tolist()]


def _shaped(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[1:] != shape:
        raise DataError(f"{name} must have shape (n, {', '.join(map(str, shape))}), got {a.shape}")
    return a


def _finite(a: np.ndarray, name: str) -> list:
    if not np.isfinite(a).all():
        raise DataError(f"{name} must be finite")
    return a.tolist()


def _rows_or_null(a: np.ndarray) -> list[list[list[float] | None]]:
    """(n, K, d) -> per frame the K rows as lists, ``None`` where any coordinate is non-finite
    (``collect.messages.points_or_null`` of every frame)."""
    ok = np.isfinite(a).all(axis=-1)
    rows = a.tolist()
    bad = np.flatnonzero(~ok.all(axis=1))
    for k, good in zip(bad.tolist(), ok[bad].tolist()):
        rows[k] = [r if g else None for r, g in zip(rows[k], good)]
    return rows


def hand2d_json(t_ns: np.ndarray, cam: str, uv: np.ndarray, conf: np.ndarray, detector: str) -> list[bytes]:
    """cchp.HandKeypoints2D of every frame: ``uv`` (n, 21, 2) distorted pixels (NaN = not detected),
    ``conf`` (n, 21)."""
    uv, conf = _shaped(uv, (N_KEYPOINTS, 2), "uv"), _shaped(conf, (N_KEYPOINTS,), "conf")
    cam, detector = str(cam), str(detector)
    return [encode_message({"timestamp": ts, "frame_id": cam, "keypoints": kp, "confidence": c,
                            "detector": detector, "version": VERSION})
            for ts, kp, c in zip(_stamps(t_ns), _rows_or_null(uv), conf.tolist())]


def aruco_json(t_ns: np.ndarray, cam: str, ids: np.ndarray, corners: np.ndarray, seen: np.ndarray) -> list[bytes]:
    """cchp.ArucoDetections of every frame: the markers ``ids`` (M,) seen where ``seen`` (n, M), their
    ``corners`` (n, M, 4, 2) pixels in OpenCV corner order."""
    corners = _shaped(corners, (len(ids), 4, 2), "aruco corners")
    seen = np.asarray(seen, dtype=bool)
    if not np.isfinite(corners[seen]).all():
        raise DataError("aruco corners of detected markers must be finite")
    idl, cl, cam = [int(i) for i in ids], corners.tolist(), str(cam)
    return [encode_message({"timestamp": ts, "frame_id": cam, "markers": [
                {"id": i, "corners": cc} for i, cc, s in zip(idl, ck, sk) if s], "version": VERSION})
            for ts, ck, sk in zip(_stamps(t_ns), cl, seen.tolist())]


def box_json(t_ns: np.ndarray, position: np.ndarray, quat_xyzw: np.ndarray, valid: np.ndarray,
             n_markers: np.ndarray, reproj_px: np.ndarray, flags: list, viewer: bool
             ) -> tuple[list[bytes], list[bytes | None], list[bytes | None]]:
    """cchp.BoxTrack, and where valid (with ``viewer``) foxglove.PoseInFrame and the world -> box
    FrameTransform, of every frame: ``position`` (n, 3) m and ``quat_xyzw`` (n, 4), world frame, used where
    ``valid`` (n,); ``reproj_px`` (n,) stored rounded to 1e-4 px (NaN = unknown); ``flags`` n tuples of str.
    ``collect.recording.RecordingWriter.write_box`` per frame."""
    position, quat_xyzw = _shaped(position, (3,), "position"), _shaped(quat_xyzw, (4,), "quat_xyzw")
    ok = (np.asarray(valid, dtype=bool) & np.isfinite(position).all(axis=1) & np.isfinite(quat_xyzw).all(axis=1))
    track, pose, tf = [], [], []
    for ts, good, p, q, nm, rp, fl in zip(_stamps(t_ns), ok.tolist(), position.tolist(), quat_xyzw.tolist(),
                                          np.asarray(n_markers).tolist(), np.asarray(reproj_px).tolist(), flags):
        pos = quat = None
        if good:
            norm = math.sqrt(sum(v * v for v in q))
            if not 0.9 < norm < 1.1:
                raise DataError(f"quat_xyzw must be a unit (4,) quaternion, got norm {norm:.3g}")
            pos, quat = dict(zip("xyz", p)), dict(zip("xyzw", [v / norm for v in q]))
        track.append(encode_message({
            "timestamp": ts, "frame_id": "world", "valid": good, "position": pos, "orientation": quat,
            "n_markers": int(nm), "reprojection_error_px": round(rp, 4) if math.isfinite(rp) else None,
            "flags": [str(f) for f in fl], "version": VERSION}))
        if good and viewer:
            pose.append(encode_message({"timestamp": ts, "frame_id": "world",
                                        "pose": {"position": pos, "orientation": quat}}))
            tf.append(encode_message({"timestamp": ts, "parent_frame_id": "world", "child_frame_id": "box",
                                      "translation": pos, "rotation": quat}))
        else:
            pose.append(None)
            tf.append(None)
    return track, pose, tf


def _repr_tokens(a: np.ndarray) -> list[bytes]:
    """``repr`` of every float of ``a`` (flattened) as bytes, ``null`` where non-finite, formatted in bulk.

    orjson writes the shortest round-trip digits, as ``repr`` does, in the same
    positional form for 1e-4 <= |x| < 1e16; below (where ``repr`` writes
    ``5e-05`` and orjson ``0.00005``) and above, ``repr`` itself formats them.
    """
    flat = np.asarray(a, dtype=np.float64).ravel()
    tok = orjson.dumps(flat.tolist())[1:-1].split(b",") if flat.size else []
    mag = np.abs(flat)
    for i in np.flatnonzero(np.isfinite(flat) & (((mag < 1e-4) & (mag > 0)) | (mag >= 1e16))).tolist():
        tok[i] = repr(float(flat[i])).encode()
    return tok


def _list_texts(tok: list[bytes], k: int) -> list[bytes]:
    """Tokens of n rows of ``k`` values -> each row's JSON list text."""
    return [b"[" + b",".join(tok[i:i + k]) + b"]" for i in range(0, len(tok), k)]


_SCENE = (b'{"deletions":[],"entities":[{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","id":"hand",'
          b'"lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],'
          b'"spheres":[%s],"cylinders":[],"lines":[%s],"triangles":[],"texts":[],"models":[]}]}')
_SPHERE_HEAD = b'{"pose":{"position":'
_SPHERE_TAILS = tuple(t.encode() for t in _SPHERE_TAIL)
_LINE_HEAD_B, _LINE_TAIL_B = _LINE_HEAD.encode(), _LINE_TAIL.encode()
_HAND3D = (b'{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","keypoints":[%s],"confidence":%s,'
           b'"reprojection_error_px":%s,"version":' + str(VERSION).encode() + b'}')


def _scene(ts: dict[str, int], pos: list[bytes], ok: list[bool]) -> bytes:
    """``collect.viz.hand_scene_update_json`` of one frame from its 21 keypoints' ``{"x","y","z"}`` texts."""
    spheres = b",".join(_SPHERE_HEAD + pos[i] + _SPHERE_TAILS[i] for i in range(N_KEYPOINTS) if ok[i])
    bones = b",".join(pos[i] + b"," + pos[j] for i, j in BONES if ok[i] and ok[j])
    return _SCENE % (ts["sec"], ts["nsec"], spheres, _LINE_HEAD_B + bones + _LINE_TAIL_B if bones else b"")


def hand3d_json(t_ns: np.ndarray, xyz: np.ndarray, conf: np.ndarray, reproj: np.ndarray,
                scene: bool) -> tuple[list[bytes], list[bytes | None]]:
    """cchp.HandKeypoints3D and (with ``scene``) its foxglove.SceneUpdate of every frame: ``xyz`` (n, 21, 3)
    metres, world frame (NaN = missing), ``conf``, ``reproj`` (n, 21): the text of
    ``collect.messages.hand3d_message_json`` and ``collect.viz.hand_scene_update_json``."""
    xyz = _shaped(xyz, (N_KEYPOINTS, 3), "xyz")
    conf, reproj = _shaped(conf, (N_KEYPOINTS,), "conf"), _shaped(reproj, (N_KEYPOINTS,), "reproj")
    tok = _repr_tokens(xyz)
    ok = np.isfinite(xyz).all(axis=-1).ravel().tolist()
    trip = list(zip(tok[0::3], tok[1::3], tok[2::3]))
    kp = [b"[%s,%s,%s]" % p if g else b"null" for p, g in zip(trip, ok)]
    pos = [b'{"x":%s,"y":%s,"z":%s}' % p if g else b"" for p, g in zip(trip, ok)] if scene else []
    hand, scenes = [], []
    stamps = _stamps(t_ns)
    for k, (ts, c, rep) in enumerate(zip(stamps, _list_texts(_repr_tokens(conf), N_KEYPOINTS),
                                         _list_texts(_repr_tokens(reproj), N_KEYPOINTS))):
        i = k * N_KEYPOINTS
        hand.append(_HAND3D % (ts["sec"], ts["nsec"], b",".join(kp[i:i + N_KEYPOINTS]), c, rep))
        scenes.append(_scene(ts, pos[i:i + N_KEYPOINTS], ok[i:i + N_KEYPOINTS]) if scene else None)
    return hand, scenes


def truth_twist_json(t_ns: np.ndarray, twist: np.ndarray, position: np.ndarray, quat_xyzw: np.ndarray) -> list[bytes]:
    """cchp.TruthTwist of every frame: ``twist`` (n, 6) (vx vy vz [m/s], wx wy wz [rad/s]), ``position``
    (n, 3) m, ``quat_xyzw`` (n, 4), world frame; all finite."""
    tw = _finite(_shaped(twist, (6,), "twist"), "twist")
    p = _finite(_shaped(position, (3,), "position"), "position")
    q = _finite(_shaped(quat_xyzw, (4,), "quat_xyzw"), "quat_xyzw")
    return [encode_message({"timestamp": ts, "linear": dict(zip("xyz", w[:3])), "angular": dict(zip("xyz", w[3:])),
                            "position": dict(zip("xyz", pk)), "orientation": dict(zip("xyzw", qk)),
                            "version": VERSION})
            for ts, w, pk, qk in zip(_stamps(t_ns), tw, p, q)]


def truth_hand_json(t_ns: np.ndarray, xyz: np.ndarray) -> list[bytes]:
    """cchp.TruthHand of every frame: the true keypoints ``xyz`` (n, 21, 3) metres, world frame, confidence 1."""
    xyz = _shaped(xyz, (N_KEYPOINTS, 3), "xyz")
    return [encode_message({"timestamp": ts, "frame_id": "world", "keypoints": kp, "confidence": _ONES,
                            "version": VERSION})
            for ts, kp in zip(_stamps(t_ns), _rows_or_null(xyz))]
