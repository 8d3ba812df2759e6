"""Offline hand detection: a recording's stored frames -> a new recording with the detector's hands.

``cchp collect detect REC.mcap --detector mediapipe -o NEW.mcap`` reads the JPEG frames a recording stored
(``collect record --save-images``), detects the hand in each (one worker process per camera, so two cameras
use two cores, each with its own tracker fed the frames in order), triangulates each frame pair with the
recording's own calibration and writes a new recording: every message of the raw one, in the same order and
with the same times, except that each camera frame's ``/{cam}/hand2d`` and each pair's ``/hand/keypoints``
(and ``/hand/scene``) are the new detector's. The raw recording is only read. The new one has a new
recording id, the raw one's in its ``detection`` metadata record, and takes ``annotate derive`` as any other.

``--detector openpose:DIR0,DIR1`` goes through the same path: the OpenPose JSON of frame *i* of a camera
(its *i*-th stored frame) replaces that frame's keypoints; it needs no stored images.

A stored frame that does not decode (a corrupt or empty JPEG) is counted, its keypoints are missing and a
``detector_error`` health event says so; a camera frame without a stored image is a gap, counted too.
Pairs are found again from the raw recording's times: a pair's time is the mean of its two frames' times.
"""

from __future__ import annotations

import base64
import json
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from collect import frame_messages, messages, topics
from collect.detectors.base import N_KEYPOINTS, DetectorError, Keypoints2D

_REPLACED = {topics.HAND_3D, topics.HAND_SCENE}


@dataclass
class DetectSummary:
    """What ``detect_recording`` did (JSON-able via ``vars``); frames/seen/errors/no_image per camera."""

    path: str
    source: str
    detector: str
    recording_id: str
    frames: dict = field(default_factory=dict)
    seen: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)
    no_image: dict = field(default_factory=dict)
    pairs: int = 0
    pairs_seen: int = 0
    seconds: float = 0.0
    frames_per_s: float = 0.0


def _decode(payload: bytes) -> np.ndarray:
    """The BGR image of one foxglove.CompressedImage message (JSON bytes); DetectorError when it does not decode."""
    import cv2

    try:
        data = base64.b64decode(json.loads(payload)["data"])
    except (ValueError, KeyError, TypeError) as e:
        raise DetectorError(f"stored frame is not a readable CompressedImage message ({e})") from e
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if img is None or img.size == 0:
        raise DetectorError(f"stored frame does not decode ({len(data)} bytes of JPEG)")
    return img


def _worker(spec: str, hand: str, cam: str, inbox, outbox, max_hands: int = 1) -> None:
    """One camera's detector process: (t_ns, index, payload) in, (t_ns, uv, conf, error) out; None ends it."""
    det = None
    try:
        det = _make_detector(spec, hand, None, max_hands)
        while True:
            job = inbox.get()
            if job is None:
                break
            t_ns, index, payload = job
            try:
                kp = det.detect(cam, index, t_ns, _decode(payload))
                outbox.put(("kp", cam, t_ns, kp.uv, kp.conf, ""))
            except DetectorError as e:
                outbox.put(("kp", cam, t_ns, None, None, str(e)))
    except BaseException as e:  # the parent reports it as one line
        outbox.put(("fatal", cam, f"{type(e).__name__}: {e}"))
    finally:
        if det is not None:
            det.close()
        outbox.put(("done", cam))


def _make_detector(spec: str, hand: str, calib, max_hands: int = 1):
    from collect.cli_rig import detector_from_spec

    return detector_from_spec(spec, calib, live=False, hand=hand, max_hands=max_hands)


def _frames(rec, cams) -> dict[str, list[tuple[int, int]]]:
    """Per camera, the (capture time, log time) of each recorded frame (its /{cam}/hand2d message)."""
    out: dict[str, list[tuple[int, int]]] = {c: [] for c in cams}
    by_topic = {topics.per_camera(topics.HAND_2D, c): c for c in cams}
    for topic, _, m in rec.raw_messages(list(by_topic)):
        out[by_topic[topic]].append((m.publish_time, m.log_time))
    return out


def detect_recording(src: str | Path, out: str | Path, spec: str, hand: str = "right",
                     wrap: Callable | None = None, workers: bool = True, max_hands: int = 1) -> DetectSummary:
    """Detect hands on the frames ``src`` stored and write the new recording ``out`` (see the module docstring).

    ``spec``: a ``--detector`` value other than 'none'; ``wrap(iterable, total)``: a progress bar over the
    frames; ``workers``: a detector process per camera (False: in this process, one after the other);
    ``max_hands``: hands the built-in detector looks for in a frame."""
    from collect.mcap_reader import open_recording
    from collect.triangulation import triangulate

    from collect.cli_rig import check_detector_spec

    t_start = time.monotonic()
    src, out = Path(src), Path(out)
    if check_detector_spec(spec) == "none":
        raise DataError("offline detection needs a detector (the built-in one or OpenPose folders), not 'none'")
    rec = open_recording(src)
    calib = rec.calibration
    if calib is None or len(calib.cameras) < 2:
        raise DataError(f"{src} holds no two-camera calibration (calibration.json attachment): cannot triangulate")
    cams = [c.name for c in calib.cameras[:2]]
    counts = {t: n for t, (_, n) in rec.topics().items()}
    openpose = spec.split(":", 1)[0] == "openpose"
    image_topics = {topics.per_camera(topics.IMAGE, c): c for c in cams}
    if not openpose and not all(counts.get(t, 0) for t in image_topics):
        raise DataError(f"{src} stored no camera frames ({', '.join(image_topics)}): detection needs a recording "
                        "made with `cchp collect record --save-images`, or OpenPose folders (--detector "
                        "openpose:DIR0,DIR1)")
    if out.exists():
        raise DataError(f"{out} exists; recordings are never overwritten, choose another name")
    frames = _frames(rec, cams)
    detected: dict[str, dict[int, tuple]] = {c: {} for c in cams}
    total = sum(counts.get(t, 0) for t in image_topics) if not openpose else sum(len(v) for v in frames.values())
    wrap = wrap or (lambda it, total: it)
    if openpose:
        _detect_openpose(spec, hand, calib, frames, detected, wrap, total)
    else:
        _detect_images(rec, spec, hand, image_topics, frames, detected, wrap, total, workers, max_hands)

    # pairs: each /hand/keypoints time is the mean of one frame of each camera
    times = {c: np.array([t for t, _ in frames[c]], dtype=np.int64) for c in cams}
    sets = {c: set(times[c].tolist()) for c in cams}
    pair_ts = [m.publish_time for _, _, m in rec.raw_messages([topics.HAND_3D])]
    uv = np.full((2, len(pair_ts), N_KEYPOINTS, 2), np.nan)
    conf = np.zeros((2, len(pair_ts), N_KEYPOINTS))
    for i, T in enumerate(pair_ts):
        ta = _partner(times[cams[0]], sets[cams[1]], T)
        if ta is None:
            continue
        for c, t in zip((0, 1), ta):
            got = detected[cams[c]].get(t)
            if got is not None and got[0] is not None:
                uv[c, i], conf[c, i] = got[0], got[1]
    tri = triangulate([calib.camera(c) for c in cams], uv, conf) if pair_ts else None

    rec_id = uuid.uuid4().hex
    meta = {k: dict(v) for k, v in rec.metadata.items() if k != "end"}
    if "session" in meta:
        meta["session"]["recording_id"] = rec_id
    from cchp.core.public import software_version

    det_name = _detector_name(spec)
    meta["detection"] = {"detector": det_name, "hand": hand, "source": src.name,
                         "source_recording_id": rec.metadata.get("session", {}).get("recording_id", ""),
                         "software_version": software_version()}
    summary = DetectSummary(str(out), str(src), det_name, rec_id)
    for cam in cams:
        d = detected[cam]
        summary.frames[cam] = len(frames[cam])
        summary.seen[cam] = sum(1 for v in d.values() if v[0] is not None and np.any(v[1] > 0))
        summary.errors[cam] = sum(1 for v in d.values() if v[0] is None)
        summary.no_image[cam] = 0 if openpose else sum(1 for t, _ in frames[cam] if t not in d)
    part = out.with_name(out.name + ".part")  # the new recording appears under its name only when complete
    part.unlink(missing_ok=True)
    try:
        _write(rec, part, meta, detected, cams, pair_ts, tri, det_name, summary)
        os.link(part, out)  # never replaces a file that appeared meanwhile
    finally:
        part.unlink(missing_ok=True)
    summary.seconds = time.monotonic() - t_start
    summary.frames_per_s = total / summary.seconds if summary.seconds > 0 else 0.0
    return summary


def _write(rec, out: Path, meta, detected, cams, pair_ts, tri, det_name: str, summary: DetectSummary) -> None:
    """The new recording: the raw one's messages, the hand topics replaced (see the module docstring)."""
    from collect.recording import RecordingWriter

    pair_index = {T: i for i, T in enumerate(pair_ts)}
    hand2d_topics = {topics.per_camera(topics.HAND_2D, c): c for c in cams}
    missing = Keypoints2D.missing()
    with RecordingWriter(out, metadata=meta) as w:
        for name, data in rec.attachments.items():
            w.add_attachment(name, data, rec.attachment_types.get(name, "application/octet-stream"))
        for topic, schema, m in rec.raw_messages():
            if topic in hand2d_topics:
                c = hand2d_topics[topic]
                got = detected[c].get(m.publish_time, (None, None, "no stored image"))
                if got[0] is None:
                    w.write(topics.HEALTH, "cchp.Health",
                            messages.health_message(m.publish_time, c, "detector_error", 1, got[2][:200]),
                            m.publish_time, m.log_time)
                kp_uv, kp_conf = (got[0], got[1]) if got[0] is not None else (missing.uv, missing.conf)
                w.write(topic, schema, messages.hand2d_message(m.publish_time, c, kp_uv, kp_conf, det_name),
                        m.publish_time, m.log_time)
            elif topic == topics.HAND_3D:
                i = pair_index[m.publish_time]
                summary.pairs += 1
                summary.pairs_seen += bool(np.any(tri.conf[i] > 0))
                w.write_all(frame_messages.hand_messages(m.publish_time, tri.xyz[i], tri.conf[i], tri.reproj_px[i]),
                            m.publish_time, m.log_time)
            elif topic in _REPLACED:
                continue
            else:
                w.write_encoded(topic, schema, m.data, m.publish_time, m.log_time)


def _detector_name(spec: str) -> str:
    kind, _, rest = spec.partition(":")
    return f"mediapipe:{rest or 'lite'}" if kind == "mediapipe" else kind


def _partner(ta: np.ndarray, tb: set, T: int) -> tuple[int, int] | None:
    """The frame times (a, b) of the pair at mean time ``T`` (``(a + b) // 2 == T``), the closest such."""
    i = int(np.searchsorted(ta, T))
    best = None
    for j in range(max(i - 3, 0), min(i + 3, len(ta))):
        a = int(ta[j])
        for b in (2 * T - a, 2 * T - a + 1):
            if b in tb and (a + b) // 2 == T and (best is None or abs(a - b) < abs(best[0] - best[1])):
                best = (a, b)
    return best


def _detect_openpose(spec, hand, calib, frames, detected, wrap, total) -> None:
    det = _make_detector(spec, hand, calib)
    jobs = [(c, i, t) for c, fr in frames.items() for i, (t, _) in enumerate(fr)]
    for c, i, t in wrap(jobs, total):
        try:
            kp = det.detect(c, i, t, None)
            detected[c][t] = (kp.uv, kp.conf, "")
        except DetectorError as e:
            detected[c][t] = (None, None, str(e))


def _detect_images(rec, spec, hand, image_topics, frames, detected, wrap, total, workers: bool,
                   max_hands: int = 1) -> None:
    """The detector on every stored frame: a process per camera (``workers``) or here."""
    index = {c: {t: i for i, (t, _) in enumerate(fr)} for c, fr in frames.items()}
    stream = rec.raw_messages(list(image_topics))
    if not workers:
        det = _make_detector(spec, hand, None, max_hands)
        try:
            for topic, _, m in wrap(stream, total):
                c = image_topics[topic]
                try:
                    kp = det.detect(c, index[c].get(m.publish_time, 0), m.publish_time, _decode(m.data))
                    detected[c][m.publish_time] = (kp.uv, kp.conf, "")
                except DetectorError as e:
                    detected[c][m.publish_time] = (None, None, str(e))
        finally:
            det.close()
        return
    import multiprocessing as mp

    _make_detector(spec, hand, None, max_hands).close()  # a missing package or model is told here, in one line
    ctx = mp.get_context("spawn")
    cams = list(image_topics.values())
    inboxes = {c: ctx.Queue(maxsize=8) for c in cams}
    outbox = ctx.Queue()
    procs = {c: ctx.Process(target=_worker, args=(spec, hand, c, inboxes[c], outbox, max_hands), daemon=True,
                            name=f"detect-{c}") for c in cams}
    for p in procs.values():
        p.start()
    done: set = set()
    fatal: list[str] = []

    def drain(block: bool) -> None:
        import queue

        while True:
            try:
                item = outbox.get(timeout=1.0) if block else outbox.get_nowait()
            except queue.Empty:
                if block and any(not p.is_alive() for c, p in procs.items() if c not in done):
                    raise DataError("a detector process ended without a word") from None
                if block:
                    continue
                return
            if item[0] == "done":
                done.add(item[1])
            elif item[0] == "fatal":
                fatal.append(f"{item[1]}: {item[2]}")
            else:
                _, c, t, uv, conf, err = item
                detected[c][t] = (uv, conf, err)
            if block:
                return

    try:
        for topic, _, m in wrap(stream, total):
            c = image_topics[topic]
            while True:
                try:
                    inboxes[c].put((m.publish_time, index[c].get(m.publish_time, 0), m.data), timeout=1.0)
                    break
                except Exception:
                    drain(False)
                    if fatal:
                        raise DataError(f"detector process failed: {fatal[0]}")
                    if not procs[c].is_alive():
                        raise DataError(f"the detector process of {c} ended without a word")
            drain(False)
            if fatal:
                raise DataError(f"detector process failed: {fatal[0]}")
        for c in cams:
            inboxes[c].put(None)
        while len(done) < len(cams):
            drain(True)
            if fatal:
                raise DataError(f"detector process failed: {fatal[0]}")
    finally:
        for p in procs.values():
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
