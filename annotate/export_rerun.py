"""Export a recording or a clip data set to a rerun ``.rrd`` file (rerun-sdk 0.41).

Everything goes on one timeline ``time`` (seconds since the first sample; for
a data set the clips follow one another with a one-second gap), in bulk with
``rr.send_columns``:

- ``world/hand``: the 21 keypoints per frame (missing ones left out), metres,
  world frame, with keypoint ids for the skeleton;
- ``world/box``: the box transform (translation + quaternion), world frame,
  with a static box shape;
- ``twist/v/{x,y,z}`` [m/s] and ``twist/w/{x,y,z}`` [rad/s]: the box twist
  (smoothed from the poses for a recording, the label ``y`` for a data set);
- ``cues``: the cue events (recording) or clip ids and labels (data set) as text.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError

_AXES = ("x", "y", "z")


def export_rerun(source: str | os.PathLike, out: str | os.PathLike, user: str | None = None) -> dict:
    """Write ``out`` (.rrd) from a recording (MCAP file) or a data set folder; returns a summary."""
    src = Path(source)
    if src.is_dir():
        t, x, y, pose, texts = _from_dataset(src, user)
    elif src.is_file():
        if user is not None:
            raise DataError("--user applies to data sets only (a recording has one user)")
        t, x, y, pose, texts = _from_recording(src)
    else:
        raise DataError(f"{src} is neither a recording file nor a data set folder")
    _write(Path(out), t, x, y, pose, texts)
    return {"out": str(out), "frames": int(t.size), "clips": sum(1 for _, s in texts if s.startswith("clip")),
            "cues": len(texts)}


def _from_recording(path: Path):
    from annotate.twists import box_twists
    from collect import open_recording
    from collect.streams import read_box_track, read_cues, read_hand3d

    rec = open_recording(path)
    t_h, xyz, _ = read_hand3d(rec)
    box = read_box_track(rec)
    if t_h.size == 0 and box.t_ns.size == 0:
        raise DataError(f"{path}: no hand keypoints and no box track to export")
    t0 = int(min([a[0] for a in (t_h, box.t_ns) if a.size]))
    pose = y = None
    if box.valid.sum() >= 10:
        bt = box_twists(box.t_ns, box.position, box.quat_xyzw, box.valid)
        y = ((bt.t_ns - t0) * 1e-9, bt.twist)
        pose = ((bt.t_ns - t0) * 1e-9, bt.position, bt.quat_xyzw)
    texts = [((c.t_ns - t0) * 1e-9, f"cue {c.index} {c.event} {c.label}") for c in read_cues(rec)]
    return (t_h - t0) * 1e-9, xyz, y, pose, texts


def _from_dataset(root: Path, user: str | None):
    from annotate.dataset import ClipDataset

    ds = ClipDataset(root)
    ids = ds.ids_of(user) if user else ds.ids
    if not ids:
        raise DataError(f"{root}: no clips" + (f" of user {user!r} (users: {ds.user_ids()})" if user else ""))
    ts, xs, ys, texts, offset = [], [], [], [], 0.0
    for cid in ids:
        c = ds.clip(cid)
        ts.append(offset + c.t - c.t[0])
        xs.append(c.x)
        ys.append(c.y)
        texts.append((offset, f"clip {c.id} {c.label} type {c.type}"))
        offset = ts[-1][-1] + 1.0
    t = np.concatenate(ts)
    return t, np.concatenate(xs), (t, np.concatenate(ys)), None, texts


def _write(out: Path, t, x, y, pose, texts) -> None:
    import rerun as rr

    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("cchp-annotate")
    rec.save(str(out))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    ok = np.all(np.isfinite(x), axis=2)  # (n, 21)
    rr.send_columns("world/hand", indexes=[rr.TimeColumn("time", duration=t)],
                    columns=rr.Points3D.columns(positions=x[ok], keypoint_ids=np.nonzero(ok)[1],
                                                radii=np.full(int(ok.sum()), 0.006)).partition(ok.sum(axis=1)),
                    recording=rec)
    if pose is not None:
        tp, pos, quat = pose
        rec.log("world/box", rr.Boxes3D(half_sizes=[[0.06, 0.06, 0.06]]), static=True)
        rr.send_columns("world/box", indexes=[rr.TimeColumn("time", duration=tp)],
                        columns=rr.Transform3D.columns(translation=pos, quaternion=quat), recording=rec)
    if y is not None:
        ty, tw = y
        for i in range(6):
            name = f"twist/{'v' if i < 3 else 'w'}/{_AXES[i % 3]}"
            rr.send_columns(name, indexes=[rr.TimeColumn("time", duration=ty)],
                            columns=rr.Scalars.columns(scalars=tw[:, i].astype(np.float64)), recording=rec)
    if texts:
        rr.send_columns("cues", indexes=[rr.TimeColumn("time", duration=[s for s, _ in texts])],
                        columns=rr.TextLog.columns(text=[m for _, m in texts]), recording=rec)
    rec.flush()
    rec.disconnect()
