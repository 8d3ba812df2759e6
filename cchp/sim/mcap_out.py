"""The simulated arm as an MCAP that Foxglove plays: joint states, per-link transforms, the box.

Topics (JSON encoding, jsonschema schemas):

- ``/sim/joint_states`` ``cchp.JointState``: ``{"timestamp", "frame_id": "base_link",
  "name": [7 joint names], "position": [rad], "velocity": [rad/s], "clip": str, "version": 1}``
  (the layout of ROS ``sensor_msgs/JointState``, which Foxglove plots);
- ``/tf`` ``foxglove.FrameTransform``: ``world -> base_link`` and each link
  from its parent (Kinova's link names), plus ``end_effector_link -> box_link``;
- ``/sim/box/pose`` and ``/sim/box/true_pose`` ``foxglove.PoseInFrame``: the
  achieved box pose and where the true (labelled) motion puts the box, in ``base_link``;
- ``/sim/robot`` ``foxglove.SceneUpdate`` (once): the arm's collision
  capsules as cylinders and the box as a cube, frame-locked to the links, so
  the 3D panel draws the arm moving with ``/tf``. The generated URDF is
  attached as ``gen3.urdf``.

Clips follow each other on one time base with a 1 s gap; the metadata record
``"validate"`` lists their ids and start times. The file is written by
:class:`collect.recording.RecordingWriter` like every recording of the toolkit
(zstd chunks of at most 1 MiB or 1 s, CRCs, indexes, the ``end`` record, every
schema from :mod:`collect.schemas`); the writer's clock is the simulation's
(0 for the attachment, the end of the last clip for ``end``), so the same
replays give the same bytes. :func:`collect.mcap_reader.open_recording` reads it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import from_matrix
from cchp.sim import gen3
from cchp.sim.replay import Replay, integrate_twists, world_twists_to_base
from collect.messages import joint_state_message, stamp
from collect.recording import RecordingWriter

_PARENTS = ("base_link",) + gen3.LINKS[1:] + (gen3.EE_LINK,)
_CHILDREN = gen3.LINKS[1:] + (gen3.EE_LINK, "box_link")
_GAP_NS = 1_000_000_000


def _quat(R: np.ndarray) -> dict:
    """A rotation matrix (3, 3) as a Foxglove Quaternion."""
    return dict(zip("xyzw", map(float, from_matrix(R))))


def _tf(t_ns: int, parent: str, child: str, T: np.ndarray) -> dict:
    return {"timestamp": stamp(t_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": dict(zip("xyz", map(float, T[:3, 3]))), "rotation": _quat(T[:3, :3])}


def pose_message(t_ns: int, T: np.ndarray) -> dict:
    """foxglove.PoseInFrame of the pose ``T`` (4, 4) in ``base_link`` (the simulated box's, ``/sim/box/pose``)."""
    return {"timestamp": stamp(t_ns), "frame_id": "base_link",
            "pose": {"position": dict(zip("xyz", map(float, T[:3, 3]))), "orientation": _quat(T[:3, :3])}}


class _SimClock:
    """The writer's clock (attachment and ``end`` record times, ns): simulation time, set by the caller."""

    def __init__(self) -> None:
        self.t_ns = 0

    def __call__(self) -> int:
        return self.t_ns


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _robot_scene(box) -> dict:
    """A SceneUpdate with one frame-locked entity per link (cylinder along the link) and the box."""
    from cchp.sim.urdf import _LINK_RADIUS, _align_z

    ends = [np.array(j.xyz) for j in gen3.JOINTS] + [np.array(gen3.EE_XYZ)]
    forever = {"sec": 0, "nsec": 0}
    entities = []
    for i, (name, end) in enumerate(zip(gen3.LINKS, ends)):
        length = float(np.linalg.norm(end))
        R = _align_z(end / length)
        d = 2 * _LINK_RADIUS[i]
        entities.append({
            "timestamp": stamp(0), "frame_id": name, "id": name, "lifetime": forever, "frame_locked": True,
            "metadata": [], "arrows": [], "cubes": [], "lines": [], "triangles": [], "texts": [], "models": [],
            "cylinders": [{"pose": {"position": dict(zip("xyz", map(float, end / 2))), "orientation": _quat(R)},
                           "size": {"x": d, "y": d, "z": length}, "bottom_scale": 1.0, "top_scale": 1.0,
                           "color": _color(0.75, 0.75, 0.78)}],
            "spheres": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _quat(np.eye(3))},
                         "size": {"x": d, "y": d, "z": d}, "color": _color(0.3, 0.4, 0.8)}]})
    entities.append({
        "timestamp": stamp(0), "frame_id": "box_link", "id": "box", "lifetime": forever, "frame_locked": True,
        "metadata": [], "arrows": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [], "texts": [],
        "models": [], "cubes": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                          "orientation": _quat(np.eye(3))},
                                 "size": dict(zip("xyz", map(float, box.size))), "color": _color(0.85, 0.6, 0.3)}]})
    return {"deletions": [], "entities": entities}


def _clip_starts(replays: Sequence[Replay]) -> list[int]:
    """Start time (ns) of each clip on the file's time base: back to back with a 1 s gap."""
    starts, t0 = [], 0
    for rep in replays:
        starts.append(t0)
        t0 += rep.n * int(round(rep.dt * 1e9)) + _GAP_NS
    return starts


def _write_clip(w: RecordingWriter, clip_id: str, rep: Replay, truth: np.ndarray, tool: np.ndarray,
                t0: int) -> None:
    """One clip from ``t0`` (ns): per sim step a joint state, the link transforms and the box poses."""
    dt_ns = int(round(rep.dt * 1e9))
    names = [j.name for j in gen3.JOINTS]
    for k in range(rep.n + 1):
        t = t0 + k * dt_ns
        qd = rep.qd[min(k, rep.n - 1)] if rep.n else np.zeros(7)
        w.write("/sim/joint_states", "cchp.JointState", joint_state_message(t, clip_id, names, rep.q[k], qd), t)
        P = gen3.link_poses(rep.q[k], tool)
        frames = list(P[:9]) + [P[9]]
        w.write("/tf", "foxglove.FrameTransform", _tf(t, "world", "base_link", np.eye(4)), t)
        for parent, child, A, B in zip(_PARENTS, _CHILDREN, frames[:-1], frames[1:]):
            w.write("/tf", "foxglove.FrameTransform", _tf(t, parent, child, np.linalg.inv(A) @ B), t)
        w.write("/sim/box/pose", "foxglove.PoseInFrame", pose_message(t, rep.box[k]), t)
        if k < len(truth):
            w.write("/sim/box/true_pose", "foxglove.PoseInFrame", pose_message(t, truth[k]), t)


def write_sim_mcap(path: str | Path, clip_ids: Sequence[str], replays: Sequence[Replay],
                   labels: Sequence[np.ndarray], cfg, metadata: dict[str, str] | None = None) -> Path:
    """Write the replays (with the true box motion from the (n, 6) world-frame ``labels``) to ``path``.

    ``cfg`` is the :class:`cchp.sim.replay.ReplayConfig` the replays ran with.
    """
    from cchp.sim.urdf import gen3_urdf

    if not (len(clip_ids) == len(replays) == len(labels)):
        raise DataError("write_sim_mcap: clip_ids, replays and labels must have one entry per clip")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tool = cfg.box.tool()
    starts = _clip_starts(replays)
    meta = {"validate": {"clips": json.dumps(list(clip_ids)),
                         "clip_start_ns": json.dumps(dict(zip(clip_ids, starts))), **(metadata or {})}}
    clock = _SimClock()
    with RecordingWriter(path, metadata=meta, overwrite=True, clock_ns=clock) as w:
        w.add_attachment("gen3.urdf", gen3_urdf(cfg.box).encode(), "application/xml")
        w.write("/sim/robot", "foxglove.SceneUpdate", _robot_scene(cfg.box), 0)
        for cid, rep, y, t0 in zip(clip_ids, replays, labels, starts):
            truth = integrate_twists(rep.box[0], world_twists_to_base(y, cfg), rep.dt)
            _write_clip(w, cid, rep, truth, tool, t0)
            clock.t_ns = t0 + rep.n * int(round(rep.dt * 1e9))
    return path
