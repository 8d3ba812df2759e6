"""The synthetic writer's per-frame messages, JSON-encoded for a whole session at once.

A session has ~17,000 frames and 11 messages a frame; building each message
with the per-message builders of :mod:`collect.messages` and
:mod:`collect.foxglove_messages` (a numpy check, a ``tolist`` and a dict per message) was
most of the generator's cost. Here each input is checked once for all
frames, its floats are written by one orjson call (the encoder of
:func:`collect.mcap_writer.encode_message`, so the same digits) and split
per frame, and each message is that encoder's text of the builder's dict
with the values spliced in (:func:`_template`). The hand's 3D keypoints and
their SceneUpdate are the text of :func:`collect.messages.hand3d_message_json`
and :func:`collect.foxglove_messages.hand_scene_update_json` (``repr`` of each
coordinate). tests/synth/test_encode.py compares every function with the
builders it replaces, message by message. Times are int nanoseconds ``(n,)``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from operator import itemgetter
from typing import Any

import numpy as np
import orjson

from cchp.core.errors import DataError
from collect.hand_topology import BONES, N_KEYPOINTS
from collect.mcap_writer import encode_message
from collect.messages import VERSION
from collect.foxglove_messages import _LINE_HEAD, _LINE_TAIL, _SPHERE_TAIL  # the SceneUpdate's constant parts

_NS = 1_000_000_000
_B, _I = "\ue000", "\ue001"  # template slots: JSON text, int
_STAMP = {"sec": _I, "nsec": _I}
_XYZ = {"x": _B, "y": _B, "z": _B}
_XYZW = {"x": _B, "y": _B, "z": _B, "w": _B}
_NULL_ROW = re.compile(rb"\[[^\[\]]*null[^\[\]]*\]")  # an innermost list holding a null


def _template(message: dict[str, Any]) -> bytes:
    """:func:`encode_message`'s text of ``message``, each ``_B`` value a ``%s`` slot (JSON text, bytes) and
    each ``_I`` value a ``%d`` slot, in the message's key order."""
    text = encode_message(message).replace(b"%", b"%%")
    return text.replace(orjson.dumps(_B), b"%s").replace(orjson.dumps(_I), b"%d")


def _stamps(t_ns: np.ndarray) -> list[tuple[int, int]]:
    """(n,) int ns -> (sec, nsec) pairs (``collect.messages.stamp``, checked once)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size and int(t.min()) < 0:
        raise DataError(f"timestamps are nanoseconds >= 0, got {int(t.min())}")
    return list(zip((t // _NS).tolist(), (t % _NS).tolist()))


def _shaped(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[1:] != shape:
        raise DataError(f"{name} must have shape (n, {', '.join(map(str, shape))}), got {a.shape}")
    return a


def _finite(a: np.ndarray, name: str) -> np.ndarray:
    if not np.isfinite(a).all():
        raise DataError(f"{name} must be finite")
    return a


def _dump(a: np.ndarray | list) -> bytes:
    """orjson's text of a float array (its numpy path: the digits of the same floats as Python floats,
    non-finite as ``null``) or of a list."""
    if isinstance(a, list):
        return orjson.dumps(a)
    return orjson.dumps(np.ascontiguousarray(a, dtype=np.float64), option=orjson.OPT_SERIALIZE_NUMPY)


def _tokens(values: np.ndarray | list) -> list[bytes]:
    """orjson's text of each value of a flat array or list (non-finite floats and None as ``null``)."""
    return _dump(values)[1:-1].split(b",") if len(values) else []


def _frame_texts(a: np.ndarray) -> list[bytes]:
    """(n, ...) floats -> each frame's JSON text (non-finite as ``null``), from one orjson call: the frames
    of a nesting depth d are the only places where d closing brackets meet d opening ones."""
    if len(a) == 0:
        return []
    d = a.ndim - 1
    if d == 0:
        return _tokens(a)
    if 0 in a.shape[1:]:
        return [orjson.dumps(f) for f in a.tolist()]
    open_, close = b"[" * d, b"]" * d
    body = _dump(a)[1 + d:-1 - d]
    return [open_ + f + close for f in body.split(close + b"," + open_)]


def _null_rows(a: np.ndarray, texts: list[bytes]) -> list[bytes]:
    """Frame texts of (n, K, d) ``a`` with each row ``null`` where any of its coordinates is non-finite
    (``collect.messages.points_or_null``): a plain replace where a frame's rows are missing whole."""
    finite = np.isfinite(a)
    whole = b"[" + b",".join([b"null"] * a.shape[2]) + b"]"
    partial = (finite.any(axis=2) & ~finite.all(axis=2)).any(axis=1).tolist()
    for k in np.flatnonzero(~finite.all(axis=(1, 2))).tolist():
        texts[k] = _NULL_ROW.sub(b"null", texts[k]) if partial[k] else texts[k].replace(whole, b"null")
    return texts


def _keypoint_texts(a: np.ndarray) -> list[bytes]:
    """(n, K, d) -> each frame's list of K rows (orjson's numbers), ``null`` rows where not finite."""
    return _null_rows(a, _frame_texts(a))


def hand2d_json(t_ns: np.ndarray, cam: str, uv: np.ndarray, conf: np.ndarray, detector: str) -> list[bytes]:
    """cchp.HandKeypoints2D of every frame: ``uv`` (n, 21, 2) distorted pixels (NaN = not detected),
    ``conf`` (n, 21)."""
    uv, conf = _shaped(uv, (N_KEYPOINTS, 2), "uv"), _shaped(conf, (N_KEYPOINTS,), "conf")
    tpl = _template({"timestamp": _STAMP, "frame_id": str(cam), "keypoints": _B, "confidence": _B,
                     "detector": str(detector), "version": VERSION})
    return [tpl % (s, ns, kp, c) for (s, ns), kp, c in zip(_stamps(t_ns), _keypoint_texts(uv), _frame_texts(conf))]


def aruco_json(t_ns: np.ndarray, cam: str, ids: np.ndarray, corners: np.ndarray, seen: np.ndarray) -> list[bytes]:
    """cchp.ArucoDetections of every frame: the markers ``ids`` (M,) seen where ``seen`` (n, M), their
    ``corners`` (n, M, 4, 2) pixels in OpenCV corner order."""
    corners = _shaped(corners, (len(ids), 4, 2), "aruco corners")
    seen = np.asarray(seen, dtype=bool)
    picked = corners[seen]                                                 # (S, 4, 2), frame then marker order
    if not np.isfinite(picked).all():
        raise DataError("aruco corners of detected markers must be finite")
    marker = _template({"id": _I, "corners": _B})
    ids_seen = np.broadcast_to(np.asarray(ids, dtype=np.int64), seen.shape)[seen].tolist()
    texts = [marker % m for m in zip(ids_seen, _frame_texts(picked))]
    tpl = _template({"timestamp": _STAMP, "frame_id": str(cam), "markers": _B, "version": VERSION})
    out, start = [], 0
    for (s, ns), end in zip(_stamps(t_ns), np.cumsum(seen.sum(axis=1)).tolist()):
        out.append(tpl % (s, ns, b"[" + b",".join(texts[start:end]) + b"]"))
        start = end
    return out


def _unit_quats(q: list[list[float]]) -> list[float]:
    """Each (4,) quaternion divided by its norm, as ``collect.messages.box_track_message`` does (flat)."""
    out: list[float] = []
    for v in q:
        norm = math.sqrt(sum(x * x for x in v))
        if not 0.9 < norm < 1.1:
            raise DataError(f"quat_xyzw must be a unit (4,) quaternion, got norm {norm:.3g}")
        out += [x / norm for x in v]
    return out


_TRACK_VALID = _template({"timestamp": _STAMP, "frame_id": "world", "valid": True, "position": _XYZ,
                          "orientation": _XYZW, "n_markers": _I, "reprojection_error_px": _B, "flags": _B,
                          "version": VERSION})
_TRACK_INVALID = _template({"timestamp": _STAMP, "frame_id": "world", "valid": False, "position": None,
                            "orientation": None, "n_markers": _I, "reprojection_error_px": _B, "flags": _B,
                            "version": VERSION})
_POSE = _template({"timestamp": _STAMP, "frame_id": "world", "pose": {"position": _XYZ, "orientation": _XYZW}})
_TF = _template({"timestamp": _STAMP, "parent_frame_id": "world", "child_frame_id": "box", "translation": _XYZ,
                 "rotation": _XYZW})


def box_json(t_ns: np.ndarray, position: np.ndarray, quat_xyzw: np.ndarray, valid: np.ndarray,
             n_markers: np.ndarray, reproj_px: np.ndarray, flags: list, viewer: bool
             ) -> tuple[list[bytes], list[bytes | None], list[bytes | None]]:
    """cchp.BoxTrack, and where valid (with ``viewer``) foxglove.PoseInFrame and the world -> box
    FrameTransform, of every frame: ``position`` (n, 3) m and ``quat_xyzw`` (n, 4), world frame, used where
    ``valid`` (n,); ``reproj_px`` (n,) stored rounded to 1e-4 px (NaN = unknown); ``flags`` n tuples of str.
    ``collect.frame_messages.box_messages`` per frame."""
    position, quat_xyzw = _shaped(position, (3,), "position"), _shaped(quat_xyzw, (4,), "quat_xyzw")
    ok = np.asarray(valid, dtype=bool) & np.isfinite(position).all(axis=1) & np.isfinite(quat_xyzw).all(axis=1)
    pose7 = iter(zip(*[iter(_tokens(position[ok].ravel()))] * 3,
                     *[iter(_tokens(_unit_quats(quat_xyzw[ok].tolist())))] * 4))
    rp = _tokens([round(v, 4) if math.isfinite(v) else None for v in np.asarray(reproj_px, dtype=float).tolist()])
    flag_text: dict[tuple, bytes] = {}
    track: list[bytes] = []
    pose: list[bytes | None] = []
    tf: list[bytes | None] = []
    for (s, ns), good, nm, r, fl in zip(_stamps(t_ns), ok.tolist(), np.asarray(n_markers).tolist(), rp, flags):
        fl = tuple(fl)
        if fl not in flag_text:
            flag_text[fl] = orjson.dumps([str(f) for f in fl])
        if not good:
            track.append(_TRACK_INVALID % (s, ns, int(nm), r, flag_text[fl]))
            pose.append(None)
            tf.append(None)
            continue
        p = next(pose7)
        track.append(_TRACK_VALID % (s, ns, *p, int(nm), r, flag_text[fl]))
        pose.append(_POSE % (s, ns, *p) if viewer else None)
        tf.append(_TF % (s, ns, *p) if viewer else None)
    return track, pose, tf


def _repr_differs(a: np.ndarray) -> np.ndarray:
    """Where orjson's text of a float is not ``repr``'s: both write the shortest round-trip digits, in the
    same positional form for 1e-4 <= |x| < 1e16; below (``5e-05`` against ``0.00005``) and above, not."""
    mag = np.abs(a)
    return np.isfinite(a) & (((mag < 1e-4) & (mag > 0)) | (mag >= 1e16))


def _repr_tokens(a: np.ndarray) -> list[bytes]:
    """``repr`` of every float of ``a`` (flattened) as bytes, ``null`` where non-finite, formatted in bulk."""
    flat = np.asarray(a, dtype=np.float64).ravel()
    tok = _tokens(flat)
    for i in np.flatnonzero(_repr_differs(flat)).tolist():
        tok[i] = repr(float(flat[i])).encode()
    return tok


_VALUE = re.compile(rb"[^\[\],]+")  # a number or null in a text of nested lists


def _repr_frame_texts(a: np.ndarray) -> list[bytes]:
    """(n, ...) floats -> each frame's JSON text as the ``json`` module writes it (``repr`` of each float,
    ``null`` where non-finite): orjson's, with ``repr``'s numbers in the few frames where they differ."""
    texts = _frame_texts(a)
    for k in np.flatnonzero(_repr_differs(a).reshape(len(a), -1).any(axis=1)).tolist():
        tok = iter(_repr_tokens(a[k]))
        texts[k] = _VALUE.sub(lambda _: next(tok), texts[k])
    return texts


_SCENE_HEAD = (b'{"deletions":[],"entities":[{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","id":"hand",'
               b'"lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],'
               b'"spheres":[')
_SCENE_MIDDLE, _SCENE_TAIL = b'],"cylinders":[],"lines":[', b'],"triangles":[],"texts":[],"models":[]}]}'
_SPHERE_HEAD = b'{"pose":{"position":'
_SPHERE_TAILS = tuple(t.encode() for t in _SPHERE_TAIL)
_LINE_HEAD_B, _LINE_TAIL_B = _LINE_HEAD.encode(), _LINE_TAIL.encode()
_HAND3D = (b'{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","keypoints":%s,"confidence":%s,'
           b'"reprojection_error_px":%s,"version":' + str(VERSION).encode() + b'}')


def _positions(xyz: np.ndarray) -> list[bytes]:
    """(n, 21, 3) -> every keypoint's ``{"x":..,"y":..,"z":..}`` text (``repr`` numbers), frame by frame."""
    tok = _repr_tokens(xyz)
    return [b'{"x":%s,"y":%s,"z":%s}' % p for p in zip(tok[0::3], tok[1::3], tok[2::3])]


def _scene_template(good: list[bool]) -> tuple[bytes, Callable[[list[bytes]], tuple]]:
    """The SceneUpdate of a frame whose keypoints ``good`` (21,) are present, as a template of its stamp and
    keypoint positions, and what picks those positions (spheres, then both ends of each bone) from the 21."""
    spheres = [i for i in range(N_KEYPOINTS) if good[i]]
    bones = [(i, j) for i, j in BONES if good[i] and good[j]]
    sph = b",".join(_SPHERE_HEAD + b"%s" + _SPHERE_TAILS[i].replace(b"%", b"%%") for i in spheres)
    lines = (_LINE_HEAD_B.replace(b"%", b"%%") + b",".join([b"%s,%s"] * len(bones))
             + _LINE_TAIL_B.replace(b"%", b"%%")) if bones else b""
    idx = spheres + [k for b in bones for k in b]
    pick = (lambda p: ()) if not idx else (lambda p, i=idx[0]: (p[i],)) if len(idx) == 1 else itemgetter(*idx)
    return _SCENE_HEAD + sph + _SCENE_MIDDLE + lines + _SCENE_TAIL, pick


def _scenes(stamps: list[tuple[int, int]], xyz: np.ndarray, ok: np.ndarray) -> list[bytes]:
    """``collect.foxglove_messages.hand_scene_update_json`` of every frame; ``ok`` (n, 21) the keypoints present. Frames
    with the same keypoints present share a template (a session has a few hundred such patterns)."""
    pos, ok_l, out = _positions(xyz), ok.tolist(), []
    patterns: dict[int, tuple[bytes, Callable[[list[bytes]], tuple]]] = {}
    for k, ((s, ns), code) in enumerate(zip(stamps, (ok @ (1 << np.arange(N_KEYPOINTS))).tolist())):
        tpl = patterns.get(code)
        if tpl is None:
            tpl = patterns[code] = _scene_template(ok_l[k])
        out.append(tpl[0] % (s, ns, *tpl[1](pos[k * N_KEYPOINTS:(k + 1) * N_KEYPOINTS])))
    return out


def hand3d_json(t_ns: np.ndarray, xyz: np.ndarray, conf: np.ndarray, reproj: np.ndarray,
                scene: bool) -> tuple[list[bytes], list[bytes | None]]:
    """cchp.HandKeypoints3D and (with ``scene``) its foxglove.SceneUpdate of every frame: ``xyz`` (n, 21, 3)
    metres, world frame (NaN = missing), ``conf``, ``reproj`` (n, 21): the text of
    ``collect.messages.hand3d_message_json`` and ``collect.foxglove_messages.hand_scene_update_json``."""
    xyz = _shaped(xyz, (N_KEYPOINTS, 3), "xyz")
    conf, reproj = _shaped(conf, (N_KEYPOINTS,), "conf"), _shaped(reproj, (N_KEYPOINTS,), "reproj")
    ok = np.isfinite(xyz).all(axis=-1)
    stamps = _stamps(t_ns)
    hand = [_HAND3D % (s, ns, kp, c, r) for (s, ns), kp, c, r in zip(
        stamps, _null_rows(xyz, _repr_frame_texts(xyz)), _repr_frame_texts(conf), _repr_frame_texts(reproj))]
    scenes: list[bytes | None] = [*_scenes(stamps, xyz, ok)] if scene else [None] * len(hand)
    return hand, scenes


_TWIST = _template({"timestamp": _STAMP, "linear": _XYZ, "angular": _XYZ, "position": _XYZ,
                    "orientation": _XYZW, "version": VERSION})
_TRUTH_HAND = _template({"timestamp": _STAMP, "frame_id": "world", "keypoints": _B,
                         "confidence": [1.0] * N_KEYPOINTS, "version": VERSION})


def truth_twist_json(t_ns: np.ndarray, twist: np.ndarray, position: np.ndarray, quat_xyzw: np.ndarray) -> list[bytes]:
    """cchp.TruthTwist of every frame: ``twist`` (n, 6) (vx vy vz [m/s], wx wy wz [rad/s]), ``position``
    (n, 3) m, ``quat_xyzw`` (n, 4), world frame; all finite."""
    cols = np.hstack([_finite(_shaped(twist, (6,), "twist"), "twist"),
                      _finite(_shaped(position, (3,), "position"), "position"),
                      _finite(_shaped(quat_xyzw, (4,), "quat_xyzw"), "quat_xyzw")])
    values = zip(*[iter(_tokens(cols.ravel()))] * 13)
    return [_TWIST % (s, ns, *v) for (s, ns), v in zip(_stamps(t_ns), values)]


def truth_hand_json(t_ns: np.ndarray, xyz: np.ndarray) -> list[bytes]:
    """cchp.TruthHand of every frame: the true keypoints ``xyz`` (n, 21, 3) metres, world frame, confidence 1."""
    xyz = _shaped(xyz, (N_KEYPOINTS, 3), "xyz")
    return [_TRUTH_HAND % (s, ns, kp) for (s, ns), kp in zip(_stamps(t_ns), _keypoint_texts(xyz))]
