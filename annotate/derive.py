"""Recording -> labelled clips: the whole annotate pipeline for one or more recordings.

Per recording (:func:`derive_recording`):

1. session facts (the user id) from the ``session`` metadata record; the
   capture clock is checked (publish times that jump backwards are an error);
2. box twists from ``/box/track`` (:mod:`annotate.twists`);
3. hand keypoints from ``/hand/keypoints`` resampled on each clip's time
   base (:mod:`annotate.resample`): ``x`` (n, 21, 3), ``conf`` (n, 21);
4. the handler's lag (:mod:`annotate.lag`), reported per recording (with its
   correlation peak, the spread of the per-cue delays, and the box's total
   reaction time behind the cues) and, with ``compensate_lag``, removed when
   reliable (peak >= MIN_LAG_PEAK and standard error <= MAX_LAG_STDERR_S):
   the clip's ``y`` at time t is then the box twist at ``t + lag``;
5. clips from the cue events (:mod:`annotate.clips`), ids ``<user>-<index:03d>``.

Anything odd about a clip goes into its manifest entry's ``flags``:
``box_lost`` (the box was untracked for part of the clip: ``y`` there is the
smoother's guess), ``hand_missing`` (the wrist is missing in more than
``max_missing_frac`` of the frames), ``no_end_event`` / ``no_start_event``,
``keypoint_glitch`` (below).

A triangulation glitch does not cost the recording: a keypoint farther than
``annotate.dataset.MAX_ABS_COORD_M`` from the world origin (or infinite) is set
missing in the hand messages before anything reads them (lag, clips; a short
run of them is bridged like any hand gap, up to ``max_gap_s``), and each clip
whose span held one is flagged ``keypoint_glitch`` with the reason in its
``keypoint_glitch`` extra (messages, farthest distance). A clip the data set
format still refuses (a box twist beyond its range, say) is left out and
named in the report's ``skipped`` with the reason; the recording fails only
when no clip of it is left. The raw recording is never changed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from annotate.clips import ClipConfig, ClipWindow, clip_windows
from annotate.dataset import MAX_ABS_COORD_M, Clip, write_dataset
from annotate.lag import (articulation_offset, box_speed, cue_speed, estimate_lag, estimate_lag_per_cue, hand_speed,
                          pose_offset, shape_offset, wrist_speed)
from annotate.resample import resample_keypoints
from annotate.twists import BoxTwist, TwistConfig, box_twists
from cchp.core.errors import DataError

#: publish times may step back this much between consecutive messages of one topic
#: (late frames re-ordered by the recorder); more means the clock went backwards.
MAX_REORDER_NS = 200_000_000
#: the lag search keeps this much of each cue's aftermath: the handler finishes late, and the
#: box's return home (which follows the hand's return) carries the sharpest timing
LAG_TAIL_S = 2.5
#: below this correlation peak the lag estimate is not trusted (and not compensated)
MIN_LAG_PEAK = 0.75
#: nor when the per-cue delays spread so much that their median's standard error exceeds this
#: [s] (half a frame at 30 Hz: an error of one frame is then two standard errors out)
MAX_LAG_STDERR_S = 1 / 60


@dataclass(frozen=True)
class DeriveConfig:
    """clip / twist: stage configs; compensate_lag: shift ``y`` by the estimated lag;
    lag_min_s / lag_max_s: the lag search range [s]; user: override the session's user id."""

    clip: ClipConfig = field(default_factory=ClipConfig)
    twist: TwistConfig = field(default_factory=TwistConfig)
    compensate_lag: bool = False
    lag_min_s: float = -0.5
    lag_max_s: float = 2.0
    user: str | None = None

    def __post_init__(self) -> None:
        if not self.lag_min_s < self.lag_max_s:
            raise DataError("DeriveConfig: need lag_min_s < lag_max_s")
        if self.user is not None and not self.user.replace("_", "").replace("-", "").isalnum():
            raise DataError(f"user id {self.user!r} must be letters, digits, '-' or '_'")


@dataclass(eq=False)
class Derived:
    """One recording's result: its clips, the user's facts and a report (plain JSON types)."""

    user: str
    clips: list[Clip]
    facts: dict
    report: dict
    box: BoxTwist | None = None


def session_user(rec, override: str | None = None) -> str:
    """The recording's user id (``session.user_id`` metadata) or ``override``."""
    if override:
        return override
    user = rec.metadata.get("session", {}).get("user_id", "").strip()
    if not user:
        raise DataError(f"{rec.path}: no session.user_id metadata; pass --user ID to name the user")
    return user


class _Prefetched:
    """Marker base; see :func:`prefetch`."""


def prefetch(rec, topics: Sequence[str]):
    """Read ``topics`` of ``rec`` in one pass (the stream readers then read from memory) and check
    the capture clock: DataError when a topic's publish times, in arrival order, jump backwards by
    more than MAX_REORDER_NS."""
    from collect import Recording

    class Prefetched(Recording, _Prefetched):
        _cache: list

        def messages(self, topics=None, start_ns=None, end_ns=None):
            wanted = None if topics is None else set(topics)
            return (m for m in self._cache if wanted is None or m.topic in wanted)

    out = Prefetched(**{f.name: getattr(rec, f.name) for f in fields(rec)})
    cache: list = []
    last: dict[str, int] = {}
    for m in rec.messages(topics):
        prev = last.get(m.topic)
        if prev is not None and m.publish_time_ns < prev - MAX_REORDER_NS:
            raise DataError(f"{rec.path}: {m.topic} timestamps go backwards ({prev} -> {m.publish_time_ns} ns, "
                            f"{(prev - m.publish_time_ns) * 1e-9:.3f} s): the capture clock was reset; "
                            "split the recording at that point before deriving")
        last[m.topic] = m.publish_time_ns if prev is None else max(prev, m.publish_time_ns)
        cache.append(m)
    out._cache = cache
    return out


def _dedupe(t_ns: np.ndarray, *arrays: np.ndarray) -> tuple[int, tuple[np.ndarray, ...]]:
    """Drop repeated timestamps (keeping the first); returns (dropped count, arrays)."""
    keep = np.concatenate([[True], np.diff(t_ns) > 0]) if t_ns.size else np.zeros(0, bool)
    return int((~keep).sum()), (t_ns[keep],) + tuple(a[keep] for a in arrays)


def derive_recording(path: str | os.PathLike, config: DeriveConfig = DeriveConfig(),
                     index_offset: dict[str, int] | None = None) -> Derived:
    """Clips of one recording (see the module docstring); ``index_offset[user]`` is added to
    cue indices so that several recordings of one user get distinct clip ids."""
    from collect import topics
    from collect import open_recording
    from collect.streams import read_box_track, read_cues, read_hand3d

    rec = open_recording(path)
    user = session_user(rec, config.user)
    rec = prefetch(rec, [topics.HAND_3D, topics.BOX_TRACK, topics.CUE])
    windows = clip_windows(read_cues(rec), config.clip)
    box = read_box_track(rec)
    if box.t_ns.size == 0:
        raise DataError(f"{rec.path}: no box poses (/box/track is empty): the box twist labels come from "
                        "the tracked box; record with the marked box in view")
    n_dup_box, (bt_t, bt_p, bt_q, bt_v) = _dedupe(box.t_ns, box.position, box.quat_xyzw, box.valid)
    bt = box_twists(bt_t, bt_p, bt_q, bt_v, config.twist)
    t_h, xyz, conf = read_hand3d(rec)
    if t_h.size == 0:
        raise DataError(f"{rec.path}: no hand keypoints (/hand/keypoints is empty)")
    n_dup_hand, (t_h, xyz, conf) = _dedupe(t_h, xyz, conf)
    xyz, conf, far = mask_glitches(xyz, conf)
    lag = _lag(t_h, xyz, conf, bt, windows, rec.protocol, config)
    compensate = config.compensate_lag and lag["reliable"]
    shift = int(round(lag["lag_s"] * 1e9)) if compensate else 0
    offset = (index_offset or {}).get(user, 0)
    source = {"recording": rec.content_hash(), "path": Path(rec.path).name}
    clips, skipped = [], []
    for w in windows:
        try:
            clips.append(_clip(w, user, offset, t_h, xyz, conf, bt, shift, source, config.clip, far))
        except DataError as e:
            skipped.append({"cue_index": w.index, "reason": str(e)})
    if not clips:
        raise DataError(f"{rec.path}: no clip of it could be derived ({skipped[0]['reason']})")
    session = rec.metadata.get("session", {})
    facts = {k: session[k] for k in ("handler_id", "protocol", "synthetic") if k in session}
    facts["lag_s"] = lag["lag_s"]
    report = {"recording": str(rec.path), "hash": source["recording"], "user": user, "clips": len(clips),
              "recording_id": session.get("recording_id"),
              "flagged": sum(1 for c in clips if c.extra["flags"]), "lag": lag,
              "lag_compensated": compensate, "box_noise": bt.noise,
              "duplicates_dropped": {"box": n_dup_box, "hand": n_dup_hand},
              "glitch_messages": int(np.count_nonzero(far > 0)), "skipped": skipped}
    return Derived(user, clips, facts, report, bt)


def mask_glitches(xyz: np.ndarray, conf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand messages ``xyz`` (m, 21, 3) m, ``conf`` (m, 21) with every keypoint farther than
    :data:`MAX_ABS_COORD_M` from the world origin in a coordinate, or infinite, set missing (NaN, conf 0),
    and ``far`` (m,): each message's farthest such coordinate [m] (0 where there is none)."""
    bad = np.any(np.isinf(xyz) | (np.abs(np.nan_to_num(xyz, nan=0.0)) > MAX_ABS_COORD_M), axis=2)
    if not bad.any():
        return xyz, conf, np.zeros(len(xyz))
    far = np.where(bad[:, :, None], np.abs(np.nan_to_num(xyz, nan=0.0, posinf=np.inf, neginf=np.inf)), 0.0)
    xyz, conf = xyz.copy(), conf.copy()
    xyz[bad], conf[bad] = np.nan, 0.0
    return xyz, conf, far.max(axis=(1, 2))


def _lag(t_h, xyz, conf, bt: BoxTwist, windows, protocol, config: DeriveConfig) -> dict:
    """The handler's lag behind the user and the box's total reaction behind the cues, on the
    clip-rate grid, inside the cue windows (plus ``LAG_TAIL_S``). The hand activity is chosen per
    cue (:func:`annotate.lag.estimate_lag_per_cue`) among the hand speed (displacement-coded
    styles, and pointing users' rotations), the wrist's speed (the hand's translation alone: pointing
    users' translations), the offset from the pre-cue pose (rate control), the wrist-relative shape
    offset and the fingers' articulation, or a pair of them (``"a+b"``: a cue that translates and
    rotates at once); ``feature`` is the one chosen for most cues, ``features`` counts them all;
    cues whose own delay is an outlier are left out of the delay (``n_outliers``)."""
    step = 1e9 / config.clip.rate_hz
    lo, hi = max(t_h[0], bt.t_ns[0]), min(t_h[-1], bt.t_ns[-1])
    if hi - lo < 5 * step:
        raise DataError("hand and box tracks do not overlap in time: cannot align them")
    grid = lo + np.round(np.arange(int((hi - lo) / step) + 1) * step).astype(np.int64)
    x, _, _ = resample_keypoints(t_h, xyz, conf, grid, config.clip.max_gap_s)
    tw, lost = bt.at(grid)
    lin, ang = 0.075, 0.4
    if protocol is not None and protocol.cues:
        dur = float(np.median([c.duration_s for c in protocol.cues]))
        lin, ang = 1.875 * protocol.lin_amplitude_m / dur, 1.875 * protocol.ang_amplitude_rad / dur
    inside, segments = _lag_windows(grid, windows)
    b = np.where(lost | ~inside, np.nan, box_speed(tw, lin, ang))
    dt = step * 1e-9
    candidates = {"hand_speed": np.where(inside, hand_speed(x, dt), np.nan),
                  "wrist_speed": np.where(inside, wrist_speed(x, dt), np.nan),
                  "pose_offset": pose_offset(x, grid, windows, dt, tail_s=LAG_TAIL_S),
                  "shape_offset": shape_offset(x, grid, windows, dt, tail_s=LAG_TAIL_S),
                  "articulation": articulation_offset(x, grid, windows, dt, tail_s=LAG_TAIL_S)}
    try:
        handler, chosen = estimate_lag_per_cue(candidates, b, dt, segments, config.lag_min_s, config.lag_max_s)
    except DataError:
        raise DataError("cannot estimate the handler's lag: too few frames with both hand and box tracked") from None
    counts = {k: chosen.count(k) for k in dict.fromkeys(c for c in chosen if c is not None)}  # "a+b": a pair
    feature = max(counts, key=lambda k: counts[k]) if counts else None
    try:
        reaction = estimate_lag(cue_speed(grid, windows), b, dt, 0.0, config.lag_max_s).to_dict()
    except DataError:
        reaction = None
    reliable = bool(handler.peak >= MIN_LAG_PEAK and handler.stderr_s <= MAX_LAG_STDERR_S)
    return {**handler.to_dict(), "feature": feature, "features": counts, "reliable": reliable,
            "box_behind_cue": reaction}


def _lag_windows(grid: np.ndarray, windows) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(n,) mask of the grid [ns] inside any cue plus ``LAG_TAIL_S``, and per cue the
    ``[start, stop)`` grid indices of that span, cut at the next cue's start."""
    inside = np.zeros(grid.size, bool)
    for w in windows:
        inside |= (grid >= w.start_ns) & (grid <= w.end_ns + int(LAG_TAIL_S * 1e9))
    ends = [w.end_ns + int(LAG_TAIL_S * 1e9) for w in windows]
    ends = [min(e, nxt.start_ns) for e, nxt in zip(ends, windows[1:])] + ends[len(windows) - 1:]
    segments = [(int(a), int(b)) for a, b in (np.searchsorted(grid, [w.start_ns, e]) for w, e in zip(windows, ends))]
    return inside, segments


def _clip(w: ClipWindow, user: str, offset: int, t_h, xyz, conf, bt: BoxTwist, shift_ns: int, source: dict,
          cfg: ClipConfig, far: np.ndarray) -> Clip:
    """One window's clip; ``far`` (m,) [m]: each hand message's glitch distance (0: none; :func:`mask_glitches`)."""
    x, c, gap = resample_keypoints(t_h, xyz, conf, w.t_ns, cfg.max_gap_s)
    y, lost = bt.at(w.t_ns + shift_ns)
    flags = list(w.flags)
    if lost.any():
        flags.append("box_lost")
    if gap[:, 0].mean() > cfg.max_missing_frac:
        flags.append("hand_missing")
    t = (w.t_ns - w.t_ns[0]) * 1e-9
    src = dict(source, t0_ns=int(w.t_ns[0]), cue_index=w.index, cue_start_s=(w.start_ns - w.t_ns[0]) * 1e-9,
               cue_end_s=(w.end_ns - w.t_ns[0]) * 1e-9, lag_shift_s=shift_ns * 1e-9)
    extra = {"flags": flags, "box_lost_frac": float(lost.mean()), "hand_gap_frac": float(gap.mean())}
    glitch = _glitch(w.t_ns, t_h, far, cfg.max_gap_s)
    if glitch:
        flags.append("keypoint_glitch")
        extra["keypoint_glitch"] = glitch
    return Clip(f"{user}-{w.index + offset:03d}", user, w.label, w.type, x, c, y, t, source=src, extra=extra)


def _glitch(t_ns: np.ndarray, t_h: np.ndarray, far: np.ndarray, max_gap_s: float) -> dict | None:
    """The masked glitch messages (``far`` (m,) m > 0, at ``t_h`` ns) in or within ``max_gap_s`` of a clip's
    times ``t_ns`` (ns; a gap that close may be bridged into it): count, farthest [m], reason; None if none."""
    reach = int(round(max_gap_s * 1e9))
    near = far[(t_h >= t_ns[0] - reach) & (t_h <= t_ns[-1] + reach)]
    near = near[near > 0]
    if not near.size:
        return None
    top = float(near.max())
    return {"messages": int(near.size), "max_m": top if np.isfinite(top) else None,
            "reason": f"keypoints up to {top:.3g} m from the origin in {near.size} hand messages (beyond "
                      f"{MAX_ABS_COORD_M:g} m: a triangulation glitch) set missing"}


def derive(paths: Iterable[str | os.PathLike], out: str | os.PathLike, config: DeriveConfig = DeriveConfig(),
           progress: Callable[[Iterable, str, int], Iterable] | None = None, processes: int | None = None) -> dict:
    """Derive every recording in ``paths`` into the data set folder ``out``; returns the report.

    Recordings of one user are numbered on: the second recording's clip ids
    continue after the first's. ``progress(iterable, desc, total)`` wraps the loop.
    ``processes`` worker processes derive the recordings side by side (None: one
    per CPU, at most one per recording); the data set is the one deriving them
    one after another gives, byte for byte.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise DataError("no recordings given")
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise DataError(f"recording not found: {missing[0]}")
    if processes is not None and processes < 1:
        raise DataError("processes must be at least 1")
    offsets: dict[str, int] = {}
    clips: list[Clip] = []
    users: dict[str, dict] = {}
    reports = []
    seen: dict[str, Path] = {}
    with _derived(paths, config, processes) as results:
        loop = progress(results, "derive", len(paths)) if progress else results
        for p, d in zip(paths, loop):
            _number_on(d, offsets.get(d.user, 0))
            for key in (d.report["hash"], d.report.get("recording_id")):
                if key and key in seen:
                    raise DataError(f"{p} and {seen[key]} are the same recording ({key[:23]}): derive each "
                                    "recording once (duplicate clips would leak across a split)")
            seen.update({k: p for k in (d.report["hash"], d.report.get("recording_id")) if k})
            _name_odd_clips(d, offsets.get(d.user, 0))
            last = max([c.source["cue_index"] for c in d.clips] + [k["cue_index"] for k in d.report["skipped"]])
            offsets[d.user] = max(offsets.get(d.user, 0), last + offsets.get(d.user, 0) + 1)
            clips += d.clips
            u = users.setdefault(d.user, {"recordings": []})
            u["recordings"].append(d.report["hash"])
            u.update({k: v for k, v in d.facts.items()})
            reports.append(d.report)
    write_dataset(out, clips, users, rate_hz=config.clip.rate_hz,
                  extra={"derived_by": "cchp annotate derive", "lag_compensated": config.compensate_lag})
    return {"dataset": str(out), "clips": len(clips), "flagged": sum(r["flagged"] for r in reports),
            "glitched": {k: v for r in reports for k, v in r["glitched"].items()},
            "skipped": {k["clip"]: k["reason"] for r in reports for k in r["skipped"]}, "recordings": reports}


def _name_odd_clips(d: Derived, offset: int) -> None:
    """The report's ``glitched`` ({clip id: reason}) and its ``skipped`` entries' ``clip`` ids, numbered on."""
    d.report["glitched"] = {c.id: c.extra["keypoint_glitch"]["reason"] for c in d.clips
                            if "keypoint_glitch" in c.extra}
    for k in d.report["skipped"]:
        k["clip"] = f"{d.user}-{k['cue_index'] + offset:03d}"


def _number_on(d: Derived, offset: int) -> None:
    """Clip ids of ``d`` (derived with no index offset) as ``derive_recording`` names them with ``offset``."""
    if offset:
        for c in d.clips:
            c.id = f"{d.user}-{c.source['cue_index'] + offset:03d}"


def _derive_one(args: tuple[Path, DeriveConfig]) -> Derived:
    path, config = args
    d = derive_recording(path, config)
    d.box = None  # the smoothed track stays in the worker: the data set does not need it
    return d


@contextmanager
def _derived(paths: list[Path], config: DeriveConfig, processes: int | None) -> Iterator[Iterator[Derived]]:
    """Each recording's :class:`Derived` (no index offset), in order: in this process, or from a pool of
    spawned workers that die with it (``cchp.core.workers``)."""
    procs = min(processes or os.cpu_count() or 1, len(paths))
    jobs = [(p, config) for p in paths]
    if procs == 1:
        yield map(_derive_one, jobs)
        return
    import multiprocessing as mp

    from cchp.core.workers import die_with_parent

    with mp.get_context("spawn").Pool(procs, initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        yield pool.imap(_derive_one, jobs)
