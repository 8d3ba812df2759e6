"""What the review app shows: the clips of a data set, or of a recording derived in memory.

Each :class:`ReviewClip` holds, on the clip's time base ``t`` (n,) s:
``x`` (n, 21, 3) keypoints [m, world], ``y`` (n, 6) box twist [m/s, rad/s, world],
``box_pos`` (n, 3) [m] and ``box_quat`` (n, 4) xyzw the box pose (for a
recording the smoothed tracked pose; for a data set, which stores no pose, the
pose integrated from ``y`` starting at a fixed home pose), and ``hand_speed``
(n,) [m/s]. Nothing here writes to the source.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cchp.core import so3
from annotate.lag import hand_speed
from cchp.core.errors import DataError

HOME_POS = np.array([0.5, 0.0, 0.1])


@dataclass(eq=False)
class ReviewClip:
    id: str
    user: str
    label: str
    type: int
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    box_pos: np.ndarray
    box_quat: np.ndarray
    hand_speed: np.ndarray
    flags: list = field(default_factory=list)


@dataclass(eq=False)
class ReviewSource:
    """``kind`` 'dataset' or 'recording'; ``name``; ``hash`` (recordings) and ``clips``."""

    kind: str
    path: Path
    hash: str | None
    clips: list[ReviewClip]

    def clip(self, clip_id: str) -> ReviewClip:
        for c in self.clips:
            if c.id == clip_id:
                return c
        raise DataError(f"no clip {clip_id!r}")

    def descriptor(self) -> dict:
        return {"kind": self.kind, "name": self.path.name, "hash": self.hash}


def _integrated_pose(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dt = np.diff(t)
    steps = 0.5 * (y[1:, :3] + y[:-1, :3]) * dt[:, None]
    pos = HOME_POS + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return pos, so3.integrate(np.array([0.0, 0.0, 0.0, 1.0]), y[:, 3:], dt)


def _speed(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1 / 30
    return np.nan_to_num(hand_speed(x, dt), nan=0.0)


def load_source(path: str | Path) -> ReviewSource:
    """Open a data set folder or an MCAP recording for review."""
    path = Path(path)
    if path.is_dir():
        from annotate.dataset import ClipDataset

        ds = ClipDataset(path, reviewed=False)  # the reviewer sees every clip, rejected ones too
        clips = []
        for c in ds.clips():
            pos, quat = _integrated_pose(c.t, c.y.astype(float))
            clips.append(ReviewClip(c.id, c.user, c.label, c.type, c.t, c.x.astype(float), c.y.astype(float),
                                    pos, quat, _speed(c.t, c.x.astype(float)), list(c.extra.get("flags", []))))
        src = ReviewSource("dataset", path, None, clips)
    elif path.is_file():
        from annotate.derive import derive_recording

        d = derive_recording(path)
        clips = []
        for c in d.clips:
            t_abs = c.source["t0_ns"] + np.round(c.t * 1e9).astype(np.int64)
            pos, quat = _pose_at(d.box, t_abs)
            clips.append(ReviewClip(c.id, c.user, c.label, c.type, c.t, c.x.astype(float), c.y.astype(float),
                                    pos, quat, _speed(c.t, c.x.astype(float)), list(c.extra["flags"])))
        src = ReviewSource("recording", path, d.report["hash"], clips)
    else:
        raise DataError(f"{path} is neither a clip data set folder nor a recording file")
    if not src.clips:
        raise DataError(f"{path} has no clips to review")
    return src


def _pose_at(box, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ts = (box.t_ns - box.t_ns[0]) * 1e-9
    tq = (t_ns - box.t_ns[0]) * 1e-9
    pos = np.stack([np.interp(tq, ts, box.position[:, i]) for i in range(3)], axis=1)
    quat = so3.normalize(np.stack([np.interp(tq, ts, box.quat_xyzw[:, i]) for i in range(4)], axis=1))
    return pos, quat
