"""Bulk readers: whole topics of a recording as numpy arrays (what annotate uses).

Times ``t_ns`` are int64 publish (capture) times in nanoseconds, sorted.
``null`` in a message becomes NaN. Frames and units are those of the
schemas: keypoints in metres in the world frame (2D: pixels), twists in
m/s and rad/s, quaternions (x, y, z, w).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from collect import topics
from collect.hand_topology import N_KEYPOINTS
from collect.messages import stamp_ns
from collect.mcap_parse import RecordingError
from collect.mcap_reader import Recording, open_recording

_NONE3 = [None, None, None]
_NONE2 = [None, None]


def _rec(rec: Recording | str | os.PathLike) -> Recording:
    return rec if isinstance(rec, Recording) else open_recording(rec)


def _sorted(t: list[int], *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    tt = np.asarray(t, dtype=np.int64)
    order = np.argsort(tt, kind="stable")
    return (tt[order],) + tuple(a[order] for a in arrays)


def _keypoints(rec: Recording, topic: str, dim: int, schema_names: tuple[str, ...]) -> tuple[np.ndarray, ...]:
    blank = _NONE3 if dim == 3 else _NONE2
    t, kps, conf = [], [], []
    for m in rec.messages([topic]):
        if m.schema_name not in schema_names:
            raise RecordingError(f"{rec.path}: {topic} carries {m.schema_name}, expected {schema_names[0]}")
        d = m.data
        t.append(m.publish_time_ns)
        kps.append([p if p is not None else blank for p in d["keypoints"]])
        conf.append(d["confidence"])
    n = len(t)
    xyz = np.array(kps, dtype=np.float64).reshape(n, N_KEYPOINTS, dim)
    c = np.array(conf, dtype=np.float64).reshape(n, N_KEYPOINTS)
    return _sorted(t, xyz, c)


def read_hand3d(rec: Recording | str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``/hand/keypoints`` -> ``t_ns`` (n,) int64, ``xyz`` (n, 21, 3) float64 m world frame (NaN = missing),
    ``conf`` (n, 21) float64."""
    return _keypoints(_rec(rec), topics.HAND_3D, 3, ("cchp.HandKeypoints3D",))  # type: ignore[return-value]


def read_truth_hand(rec: Recording | str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``/truth/hand`` (synthetic only) -> ``t_ns`` (n,), true ``xyz`` (n, 21, 3) m world frame, ``conf`` (n, 21)."""
    return _keypoints(_rec(rec), topics.TRUTH_HAND, 3, ("cchp.TruthHand",))  # type: ignore[return-value]


def read_hand2d(rec: Recording | str | os.PathLike, cam: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``/{cam}/hand2d`` -> ``t_ns`` (n,), ``uv`` (n, 21, 2) pixels (NaN = not detected), ``conf`` (n, 21)."""
    topic = topics.per_camera(topics.HAND_2D, cam)
    return _keypoints(_rec(rec), topic, 2, ("cchp.HandKeypoints2D",))  # type: ignore[return-value]


@dataclass(frozen=True, eq=False)
class BoxTrackArrays:
    """``/box/track`` as arrays: ``t_ns`` (n,) int64; ``position`` (n, 3) m world frame and
    ``quat_xyzw`` (n, 4), NaN where ``valid`` (n,) bool is false; ``n_markers`` (n,) int64;
    ``reproj_px`` (n,) float64 (NaN = unknown); ``flags`` one tuple of strings per frame;
    ``n_rejected`` (n,) int64 marker observations rejected as outliers (-1 = not recorded: older files)."""

    t_ns: np.ndarray
    position: np.ndarray
    quat_xyzw: np.ndarray
    valid: np.ndarray
    n_markers: np.ndarray
    reproj_px: np.ndarray
    flags: tuple[tuple[str, ...], ...] = ()
    n_rejected: np.ndarray | None = None


def read_box_track(rec: Recording | str | os.PathLike) -> BoxTrackArrays:
    """All box tracks of the recording, sorted by capture time (see :class:`BoxTrackArrays`)."""
    r = _rec(rec)
    t, pos, quat, valid, nm, rep, flags, rej = [], [], [], [], [], [], [], []
    for m in r.messages([topics.BOX_TRACK]):
        d = m.data
        p, q = d.get("position"), d.get("orientation")
        ok = bool(d["valid"]) and p is not None and q is not None
        t.append(m.publish_time_ns)
        pos.append([p["x"], p["y"], p["z"]] if ok and p is not None else _NONE3)
        quat.append([q["x"], q["y"], q["z"], q["w"]] if ok and q is not None else [None] * 4)
        valid.append(ok)
        nm.append(int(d["n_markers"]))
        rep.append(d["reprojection_error_px"])
        flags.append(tuple(d.get("flags", ())))
        rej.append(int(d.get("n_markers_rejected", -1)))
    n = len(t)
    arrays = (np.array(pos, dtype=np.float64).reshape(n, 3), np.array(quat, dtype=np.float64).reshape(n, 4),
              np.array(valid, dtype=bool), np.array(nm, dtype=np.int64), np.array(rep, dtype=np.float64))
    tt = np.asarray(t, dtype=np.int64)
    order = np.argsort(tt, kind="stable")
    p_a, q_a, v_a, n_a, r_a = arrays
    return BoxTrackArrays(tt[order], p_a[order], q_a[order], v_a[order], n_a[order], r_a[order],
                          tuple(flags[i] for i in order),
                          np.array(rej, dtype=np.int64)[order])


@dataclass(frozen=True)
class CueEvent:
    """One cue event: ``t_ns`` publish time (ns), ``event`` 'countdown' | 'start' | 'end'."""

    t_ns: int
    event: str
    index: int
    label: str
    type: int
    duration_s: float


def read_cues(rec: Recording | str | os.PathLike) -> list[CueEvent]:
    """Every ``/cue`` event, sorted by time."""
    out = [CueEvent(m.publish_time_ns, m.data["event"], int(m.data["index"]), m.data["label"],
                    int(m.data["type"]), float(m.data["duration_s"]))
           for m in _rec(rec).messages([topics.CUE])]
    return sorted(out, key=lambda c: c.t_ns)


def read_truth_twist(rec: Recording | str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``/truth/twist`` -> ``t_ns`` (n,), ``twist`` (n, 6) (vx vy vz [m/s], wx wy wz [rad/s]),
    ``position`` (n, 3) m and ``quat_xyzw`` (n, 4), world frame."""
    t, tw, pos, quat = [], [], [], []
    for m in _rec(rec).messages([topics.TRUTH_TWIST]):
        d = m.data
        lin, ang, p, q = d["linear"], d["angular"], d["position"], d["orientation"]
        t.append(m.publish_time_ns)
        tw.append([lin["x"], lin["y"], lin["z"], ang["x"], ang["y"], ang["z"]])
        pos.append([p["x"], p["y"], p["z"]])
        quat.append([q["x"], q["y"], q["z"], q["w"]])
    n = len(t)
    return _sorted(t, np.array(tw, dtype=np.float64).reshape(n, 6), np.array(pos, dtype=np.float64).reshape(n, 3),
                   np.array(quat, dtype=np.float64).reshape(n, 4))  # type: ignore[return-value]


def read_truth_style(rec: Recording | str | os.PathLike) -> dict | None:
    """The ``/truth/style`` message (synthetic recordings) with ``t_ns`` added, or None."""
    for m in _rec(rec).messages([topics.TRUTH_STYLE]):
        d = dict(m.data)
        d["t_ns"] = stamp_ns(d["timestamp"])
        return d
    return None
