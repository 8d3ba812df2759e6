"""What is in a recording: topics, counts, rates, gaps and drops, metadata, attachments.

:func:`recording_info` checks the file first (summary, chunk and
data-section CRCs), so a cut or corrupt file raises one
:class:`~collect.mcap_parse.RecordingError` line instead of a partial answer.

Per topic, times are publish (capture) times. A gap is an interval longer
than ``gap_factor`` times the topic's median interval; the frames a gap is
estimated to have lost are ``round(gap / median) - 1``. Sequence jumps are
messages missing from the writer's per-channel counter (written but lost
later, e.g. by ``recover``). Latency is ``log_time - publish_time`` (median and
maximum, seconds): how long the recorder took to receive a frame; a topic whose log times come before
its publish times (a file source, stamped from its media clock, not the recorder's) has no latency
(None). ``box``
says how well the box model fitted the markers seen (:mod:`collect.box_fit`,
from ``/box/track``; None without that topic). ``detectors``: per camera, the hand
detector named in ``/{cam}/hand2d``, its frames, those with a hand, the frames a
detector process could not take in time (``drop`` health events of source
``{cam}.detector``) and the rate of frames it detected (frames/s).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cchp.core.errors import DataError
from collect import topics as T
from collect.box_fit import BoxFit
from collect.mcap_parse import RecordingError
from collect.mcap_reader import Recording, open_recording

#: topics written once (or at irregular times): no rate or gap statistics for them
_EVENT_TOPICS = (T.CUE, T.HEALTH, T.TRUTH_STYLE)


@dataclass(frozen=True)
class InfoConfig:
    """``gap_factor``: an interval longer than this many median intervals counts as a gap."""

    gap_factor: float = 2.5

    def __post_init__(self) -> None:
        if not self.gap_factor > 1.0:
            raise DataError(f"gap_factor must be > 1, got {self.gap_factor}")


def topic_stats(t_ns: np.ndarray, seq: np.ndarray, config: InfoConfig = InfoConfig(),
                log_ns: np.ndarray | None = None) -> dict[str, Any]:
    """Rate and gap statistics of one topic: ``t_ns`` (n,) int64 publish times, ``seq`` (n,) sequence
    numbers, ``log_ns`` (n,) log times (for the recorder latency ``log - publish``, seconds)."""
    t = np.sort(np.asarray(t_ns, dtype=np.int64))
    n = int(t.size)
    lat = None if log_ns is None or n == 0 else (np.asarray(log_ns, dtype=np.int64) - np.asarray(t_ns)) * 1e-9
    if lat is not None and lat.min() < 0:  # not a recorder's clock: a latency cannot be negative
        lat = None
    out: dict[str, Any] = {"count": n, "first_ns": int(t[0]) if n else None, "last_ns": int(t[-1]) if n else None,
                           "duration_s": float((t[-1] - t[0]) * 1e-9) if n else 0.0, "rate_hz": None,
                           "median_period_s": None, "gaps": 0, "max_gap_s": None, "dropped_estimate": 0,
                           "sequence_jumps": _sequence_jumps(seq),
                           "latency_median_s": None if lat is None else float(np.median(lat)),
                           "latency_max_s": None if lat is None else float(lat.max())}
    if n < 3:
        return out
    dt = np.diff(t).astype(np.float64) * 1e-9
    med = float(np.median(dt))
    if med <= 0:
        return out
    big = dt[dt > config.gap_factor * med]
    out.update(rate_hz=(n - 1) / out["duration_s"] if out["duration_s"] > 0 else None, median_period_s=med,
               gaps=int(big.size), max_gap_s=float(dt.max()),
               dropped_estimate=int(np.sum(np.maximum(np.round(big / med) - 1, 0))))
    return out


def _sequence_jumps(seq: np.ndarray) -> int:
    s = np.sort(np.asarray(seq, dtype=np.int64))
    if s.size < 2:
        return 0
    d = np.diff(s)
    return int(np.sum(d[d > 1] - 1))


def recording_info(path: str | os.PathLike, config: InfoConfig = InfoConfig(),
                   wrap: Callable[[Iterable, int], Iterable] | None = None) -> dict[str, Any]:
    """Summary of one recording as a JSON-able dict (see the module docstring).

    ``wrap(iterable, total)`` may wrap the message loop in a progress bar.
    """
    rec = open_recording(path)
    rec.verify()
    times: dict[str, list[int]] = {}
    logs: dict[str, list[int]] = {}
    seqs: dict[str, list[int]] = {}
    health: dict[str, int] = {}
    dets: dict[str, dict] = {}  # per camera: the hand detector's frames, hands and drops
    box = BoxFit()
    total = sum(rec.counts.values())
    it: Iterable = rec.raw_messages()
    if wrap is not None:
        it = wrap(it, total)
    import json

    for topic, schema_name, m in it:
        times.setdefault(topic, []).append(m.publish_time)
        logs.setdefault(topic, []).append(m.log_time)
        seqs.setdefault(topic, []).append(m.sequence)
        if schema_name == "cchp.Health":
            try:
                d = json.loads(m.data)
                health[d["kind"]] = health.get(d["kind"], 0) + int(d["count"])
                if d["kind"] == "drop" and str(d["source"]).endswith(".detector"):
                    cam = str(d["source"])[:-len(".detector")]
                    _det(dets, cam)["drops"] += int(d["count"])
            except (ValueError, KeyError, TypeError) as e:
                raise RecordingError(f"{rec.path}: malformed /health message ({e})") from e
        elif schema_name == "cchp.HandKeypoints2D":
            try:
                d = json.loads(m.data)
                st = _det(dets, str(d["frame_id"]))
                st["detector"], st["frames"] = str(d["detector"]), st["frames"] + 1
                st["with_hand"] += any(p is not None for p in d["keypoints"])
            except (ValueError, KeyError, TypeError) as e:
                raise RecordingError(f"{rec.path}: malformed {topic} message ({e})") from e
        elif schema_name == "cchp.BoxTrack":
            _add_box(box, m.data, rec.path)
    out = _assemble(rec, times, logs, seqs, health, config)
    out["box"] = box.summary() if box.frames else None
    for cam, st in dets.items():
        topic = T.per_camera(T.HAND_2D, cam)
        dur = out["topics"].get(topic, {}).get("duration_s") or 0.0
        st["rate_hz"] = round((st["frames"] - st["drops"]) / dur, 2) if dur > 0 else None
    out["detectors"] = dets
    return out


def _det(dets: dict, cam: str) -> dict:
    """The hand detector's figures of camera ``cam``: its name, frames, frames with a hand, frames it dropped."""
    return dets.setdefault(cam, {"detector": "", "frames": 0, "with_hand": 0, "drops": 0, "rate_hz": None})


def _add_box(box: BoxFit, data: bytes, path) -> None:
    import json

    try:
        d = json.loads(data)
        box.add(bool(d["valid"]), int(d["n_markers"]), d.get("n_markers_rejected"), d.get("flags", ()),
                d["reprojection_error_px"])
    except (ValueError, KeyError, TypeError) as e:
        raise RecordingError(f"{path}: malformed /box/track message ({e})") from e


def _assemble(rec: Recording, times: dict, logs: dict, seqs: dict, health: dict,
              config: InfoConfig) -> dict[str, Any]:
    topics_out = {}
    for topic, (schema_name, count) in rec.topics().items():
        st = topic_stats(np.array(times.get(topic, []), dtype=np.int64), np.array(seqs.get(topic, [])), config,
                         np.array(logs.get(topic, []), dtype=np.int64))
        if st["count"] != count:
            raise RecordingError(f"{rec.path}: index says {count} messages on {topic}, chunks hold {st['count']}")
        if topic in _EVENT_TOPICS:
            st.update(rate_hz=None, median_period_s=None, gaps=0, max_gap_s=None, dropped_estimate=0)
        topics_out[topic] = {"schema": schema_name, **st}
    firsts = [v["first_ns"] for v in topics_out.values() if v["first_ns"] is not None]
    lasts = [v["last_ns"] for v in topics_out.values() if v["last_ns"] is not None]
    start, end = (min(firsts), max(lasts)) if firsts else (None, None)
    compressions = sorted({c.compression or "none" for c in rec.chunks})
    return {
        "path": str(rec.path), "bytes": Path(rec.path).stat().st_size, "content_hash": rec.content_hash(),
        "library": rec.library, "start_ns": start, "end_ns": end,
        "duration_s": (end - start) * 1e-9 if end is not None and start is not None else 0.0,
        "messages": sum(v["count"] for v in topics_out.values()), "chunks": len(rec.chunks),
        "compression": compressions, "topics": topics_out, "health": health,
        "metadata": rec.metadata,
        "attachments": [{"name": k, "media_type": rec.attachment_types.get(k, ""), "bytes": len(v)}
                        for k, v in rec.attachments.items()],
    }


def format_info(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`recording_info`'s result."""
    lines = [f"file        {info['path']}  ({info['bytes'] / 1e6:.2f} MB, {info['chunks']} chunks, "
             f"{'/'.join(info['compression']) or '-'})",
             f"hash        {info['content_hash']}",
             f"duration    {info['duration_s']:.2f} s, {info['messages']} messages",
             "", f"{'topic':<24} {'schema':<28} {'count':>7} {'rate Hz':>8} {'gaps':>5} {'drops':>6} {'max gap s':>9} {'lat ms':>7}"]
    for topic, t in info["topics"].items():
        rate = f"{t['rate_hz']:.2f}" if t["rate_hz"] else "-"
        mg = f"{t['max_gap_s']:.3f}" if t["max_gap_s"] is not None else "-"
        drops = t["dropped_estimate"] + t["sequence_jumps"]
        lat = f"{t['latency_median_s'] * 1e3:.1f}" if t["latency_median_s"] is not None else "-"
        lines.append(f"{topic:<24} {t['schema']:<28} {t['count']:>7} {rate:>8} {t['gaps']:>5} {drops:>6} {mg:>9}"
                     f" {lat:>7}")
    if info["health"]:
        lines += ["", "health      " + ", ".join(f"{k}: {v}" for k, v in sorted(info["health"].items()))]
    for cam, d in sorted((info.get("detectors") or {}).items()):
        rate = f"{d['rate_hz']:.1f} frames/s detected" if d["rate_hz"] is not None else "rate -"
        lines.append(f"detector    {cam}: {d['detector'] or '-'}, {rate}, hand in {d['with_hand']} of {d['frames']} "
                     f"frames, {d['drops']} frames dropped by the detector")
    if info.get("box"):
        b = info["box"]
        lines += ["", f"box         tracked in {b['tracked']} of {b['frames']} frame pairs; {b['verdict']}"]
    lines.append("")
    for name, values in info["metadata"].items():
        lines.append(f"metadata    {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    for a in info["attachments"]:
        lines.append(f"attachment  {a['name']} ({a['media_type']}, {a['bytes']} bytes)")
    return "\n".join(lines)
