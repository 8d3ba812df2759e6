"""The recorder: two camera sources -> ArUco box track + triangulated hand + cues -> one MCAP file.

Per camera frame: ArUco markers (``/{cam}/aruco``), 2D hand keypoints from
the detector backend (``/{cam}/hand2d``) and, with ``save_images``, the
JPEG frame (``/{cam}/image``, foxglove.CompressedImage). Per frame pair
(paired by capture time, :mod:`collect.pairing`): the fused box pose
(``/box/track`` every pair, viewer topics for valid poses) and the
triangulated hand (``/hand/keypoints``). Cue events of the protocol go to
``/cue`` and to the cue display; drops, duplicates, late frames, a stalled
camera, detector errors and lost box tracking go to ``/health``. Every
message's ``publish_time`` is the capture time (of the frame, or the pair's
mean); its ``log_time`` is the wall-clock time the recorder received the
frame or produced the result.

The returned summary says how well the box model fitted the markers seen
(``box_fit``, :mod:`collect.box_fit`): a model whose face ids or marker turns
differ from the cube rejects markers in most frames, and the command line
prints "box model does not fit the markers seen" with the numbers.

The file is finished cleanly on the end of a source, a stalled camera,
``stop`` being set, the end of the protocol, ``max_seconds`` or Ctrl-C; a
crash or SIGKILL leaves a file whose closed chunks (one a second at most)
``cchp collect recover`` restores.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cchp.core.errors import DataError
from collect import foxglove_messages, frame_messages, messages, topics
from collect.box import BoxModel, BoxPose, detect_markers, estimate_box_pose, make_detector
from collect.box_fit import BoxFit
from collect.cameras import FrameSource
from collect.cue_display import CueScheduler, ScheduledCue
from collect.detectors.base import DetectorError, HandDetector, Keypoints2D
from collect.geometry import Calibration
from collect.pairing import FramePairer, HealthEvent
from collect.protocol import Protocol
from collect.recent_pairs import RecentPairs
from collect.triangulation import TriangulationConfig, triangulate

if TYPE_CHECKING:
    from collect.recording import RecordingWriter


@dataclass(frozen=True)
class RecorderConfig:
    """Session facts and recorder options (seconds, JPEG quality 1-100). ``chunk_seconds`` below one second
    keeps the data a SIGKILL can lose (the chunk being filled) under a second."""

    user_id: str
    handler_id: str
    save_images: bool = False
    jpeg_quality: int = 85
    max_seconds: float | None = None
    lead_in_s: float = 1.0
    tail_s: float = 1.0
    prior_max_age_s: float = 0.2
    status_interval_s: float = 0.5
    synthetic: bool = False
    chunk_seconds: float = 0.8
    triangulation: TriangulationConfig = field(default_factory=TriangulationConfig)

    def __post_init__(self) -> None:
        for name in ("user_id", "handler_id"):
            v = getattr(self, name)
            if not v or not str(v).strip():
                raise DataError(f"{name} must not be empty (it goes into the recording's metadata)")
        if not 1 <= self.jpeg_quality <= 100:
            raise DataError("jpeg_quality must be in 1..100")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise DataError("max_seconds must be positive")
        if self.lead_in_s < 0 or self.tail_s < 0 or not 0 < self.chunk_seconds <= 1.0:
            raise DataError("lead-in and tail must be >= 0 s and chunk_seconds in (0, 1] s")


@dataclass
class RecordStatus:
    """Live status: elapsed capture time (s), fps per camera, frames per camera, pairs, dropped frames, the
    last pair's marker count, box and hand; over the recent pairs (:class:`collect.recent_pairs.RecentPairs`)
    the box and hand tracking rates (fractions in [0, 1]) and the latency from a pair's later frame arriving
    to its box and hand being written (ms, median and max); ``time_left_s``: capture time left until the
    protocol ends or ``max_seconds`` (the sooner; None: no limit); ``health``: totals by ``source.kind``;
    ``detector``: per camera, a detector process's rate (``rate_hz``, frames/s) and the frames it could not
    take in time (``drops``; :class:`collect.detectors.pool.DetectorPool`; empty for other detectors)."""

    elapsed_s: float = 0.0
    fps: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)
    pairs: int = 0
    drops: int = 0
    markers: int = 0
    box_valid: bool = False
    hand_seen: bool = False
    cue: str = ""
    box_rate: float = 0.0
    hand_rate: float = 0.0
    latency_ms_p50: float = 0.0
    latency_ms_max: float = 0.0
    time_left_s: float | None = None
    health: dict = field(default_factory=dict)
    detector: dict = field(default_factory=dict)

    def line(self) -> str:
        fps = " ".join(f"{k} {v:4.1f}fps" for k, v in self.fps.items())
        box = f"box {'ok' if self.box_valid else '--'} {100 * self.box_rate:3.0f}% ({self.markers} markers)"
        hand = f"hand {'yes' if self.hand_seen else 'no '} {100 * self.hand_rate:3.0f}%"
        lat = f"lat {self.latency_ms_p50:.0f}/{self.latency_ms_max:.0f}ms"
        left = "" if self.time_left_s is None else f"  left {_clock(self.time_left_s)}"
        det = "".join(f"  det {k} {v['rate_hz']:4.1f}/s -{v['drops']}" for k, v in self.detector.items())
        return (f"{self.elapsed_s:7.1f}s  {fps}  pairs {self.pairs}  drops {self.drops}  {box}  {hand}  {lat}"
                f"{det}{left}  {self.cue}")


def _clock(seconds: float) -> str:
    """``m:ss`` of a non-negative duration in seconds."""
    s = max(int(round(seconds)), 0)
    return f"{s // 60}:{s % 60:02d}"


@dataclass(frozen=True, eq=False)
class PairResult:
    """What one frame pair gave, as passed to ``record(on_pair=...)``.

    ``t_ns``: the pair's capture time (ns, the recording's clock); ``arrival_ns``: when the later of its
    two frames reached the recorder (``time.monotonic_ns``; a latency measured from here covers pairing,
    triangulation and box tracking); ``xyz`` (21, 3) m world frame, NaN where not triangulated;
    ``conf`` (21,) in [0, 1]; ``box``: the box pose as last fitted, that of the previous pair (the hand goes to
    a live consumer before this pair's box is fitted, about 3 ms sooner; ``box.valid`` False when not tracked,
    and for the first pair).
    """

    t_ns: int
    arrival_ns: int
    xyz: np.ndarray
    conf: np.ndarray
    box: BoxPose


@dataclass
class RecordingSummary:
    """What a recording run produced (JSON-able via ``vars``); ``box_fit``: :meth:`collect.box_fit.BoxFit.summary`."""

    path: str
    recording_id: str
    stop_reason: str
    pairs: int
    frames: dict
    duration_s: float
    health: dict
    box_valid_fraction: float
    hand_seen_fraction: float
    cues_written: int
    box_fit: dict = field(default_factory=dict)


def check_sources(calibration: Calibration, sources: tuple[FrameSource, FrameSource]) -> None:
    """Both sources must be named after calibrated cameras."""
    for s in sources:
        calibration.camera(s.name)
    if sources[0].name == sources[1].name:
        raise DataError("the two sources must be different cameras")


def _jpeg(image: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise DataError("JPEG encoding failed")
    return buf.tobytes()


def session_metadata(cfg: RecorderConfig, protocol: Protocol | None, sources, recording_id: str) -> dict:
    from cchp.core.public import software_version
    from collect.recording import _utc_now

    return {"session": {"user_id": str(cfg.user_id), "handler_id": str(cfg.handler_id),
                        "protocol": protocol.name if protocol else "", "software_version": software_version(),
                        "camera_serials": ",".join(s.serial or s.name for s in sources),
                        "synthetic": "true" if cfg.synthetic else "false", "recording_id": recording_id,
                        "started_utc": _utc_now()}}


class _Session:
    """State of one running recording (used by :func:`record`)."""

    def __init__(self, writer, calibration, sources, box_model, detector, protocol, cfg, cue_sink, clock,
                 on_pair=None, schedule=None):
        self.w, self.calib, self.sources, self.model = writer, calibration, sources, box_model
        self.detector, self.protocol, self.cfg, self.cue_sink, self.clock = detector, protocol, cfg, cue_sink, clock
        self.on_pair = on_pair
        self.arrival_ns = 0
        self.last_pose = BoxPose.invalid("no pair yet")  # the box as last fitted (PairResult.box)
        self.cams = [calibration.camera(s.name) for s in sources]
        self.aruco = make_detector(box_model)
        self.pairer = FramePairer((sources[0].name, sources[1].name), 1.0 / min(s.fps for s in sources))
        self.schedule = schedule or (CueScheduler(protocol, cfg.lead_in_s) if protocol is not None else None)
        self.t0_ns: int | None = None
        self.prior: BoxPose | None = None
        self.prior_t = 0
        self.health: dict[str, int] = {}
        self.status = RecordStatus(fps={s.name: 0.0 for s in sources}, frames={s.name: 0 for s in sources},
                                   health=self.health, time_left_s=self.time_left_s())
        self.recent = RecentPairs()
        self.n_box_valid = self.n_hand = self.cues_written = 0
        self.box_fit = BoxFit()
        self.last_pair_t = 0
        self._fps_window: dict[str, list[float]] = {s.name: [] for s in sources}
        self._pool = detector if hasattr(detector, "submit") and hasattr(detector, "pop_drops") else None

    def submit(self, c: int, frame, block: bool) -> None:
        """Start a detector process on camera ``c``'s frame as it arrives (a :class:`DetectorPool` only)."""
        if self._pool is not None:
            self._pool.submit(self.sources[c].name, frame.index, frame.t_ns, frame.image, block=block)

    def health_event(self, ev: HealthEvent) -> None:
        self.w.write(topics.HEALTH, "cchp.Health",
                     messages.health_message(ev.t_ns, ev.source, ev.kind, ev.count, ev.detail[:200]), ev.t_ns,
                     time.time_ns())
        key = f"{ev.source}.{ev.kind}"
        self.health[key] = self.health.get(key, 0) + ev.count
        if ev.kind == "drop" and not ev.source.endswith(".detector"):
            self.status.drops += ev.count

    def frame(self, c: int, frame, arrival_ns: int | None = None) -> None:
        """Markers, hand keypoints (and JPEG) of one camera frame; then pairing.

        ``arrival_ns``: when the frame reached the recorder (monotonic ns; None: now)."""
        self.arrival_ns = time.monotonic_ns() if arrival_ns is None else int(arrival_ns)
        cam_name = self.sources[c].name
        recv = time.time_ns()
        dets = detect_markers(self.aruco, frame.image, self.model.marker_ids)
        ids = sorted(dets)
        self.w.write(topics.per_camera(topics.ARUCO, cam_name), "cchp.ArucoDetections",
                     messages.aruco_message(frame.t_ns, cam_name, ids, np.array([dets[i] for i in ids])),
                     frame.t_ns, recv)
        try:
            kp = self.detector.detect(cam_name, frame.index, frame.t_ns, frame.image)
        except DetectorError as e:
            kp = Keypoints2D.missing()
            self.health_event(HealthEvent(frame.t_ns, cam_name, "detector_error", 1, str(e)))
        if self._pool is not None:
            for cam, n in self._pool.pop_drops().items():
                self.health_event(HealthEvent(frame.t_ns, f"{cam}.detector", "drop", n,
                                              "the detector process was busy: frame not detected"))
            self.status.detector = self._pool.stats()
        self.w.write(topics.per_camera(topics.HAND_2D, cam_name), "cchp.HandKeypoints2D",
                     messages.hand2d_message(frame.t_ns, cam_name, kp.uv, kp.conf, self.detector.name),
                     frame.t_ns, recv)
        if self.cfg.save_images:
            self.w.write(topics.per_camera(topics.IMAGE, cam_name), "foxglove.CompressedImage",
                         foxglove_messages.compressed_image(frame.t_ns, cam_name, _jpeg(frame.image, self.cfg.jpeg_quality)),
                         frame.t_ns, recv)
        self.status.frames[cam_name] += 1
        win = self._fps_window[cam_name]
        win.append(frame.t_ns / 1e9)
        del win[:-30]
        if len(win) > 1 and win[-1] > win[0]:
            self.status.fps[cam_name] = (len(win) - 1) / (win[-1] - win[0])
        live_recv = recv if self.sources[c].live else None
        for pair in self.pairer.push(c, frame.t_ns, (dets, kp), live_recv):
            self.pair(pair.t_ns, pair.items)
        for ev in self.pairer.pop_events():
            self.health_event(ev)

    def pair(self, t_ns: int, items) -> None:
        """Box pose and triangulated hand of one frame pair."""
        if self.t0_ns is None:
            self.t0_ns = t_ns
            if self.schedule is not None:
                self.schedule.start(t_ns)
        self.cues_until(t_ns)
        if self.clock is not None:
            self.clock(t_ns)
        (d0, k0), (d1, k1) = items
        uv = np.stack([k0.uv, k1.uv])[:, None]
        conf = np.stack([k0.conf, k1.conf])[:, None]
        tri = triangulate(self.cams, uv, conf, self.cfg.triangulation)
        now = time.time_ns()
        self.w.write_all(frame_messages.hand_messages(t_ns, tri.xyz[0], tri.conf[0], tri.reproj_px[0]), t_ns, now)
        ready = time.monotonic_ns()
        try:  # the control path first: a live policy does not wait for this pair's box fit
            if self.on_pair is not None:
                self.on_pair(PairResult(t_ns, self.arrival_ns, tri.xyz[0], tri.conf[0], self.last_pose), self.w)
        finally:
            self._box(t_ns, d0, d1, now)
            self._count(t_ns, tri, ready)

    def _box(self, t_ns: int, d0, d1, now: int) -> None:
        """The pair's fused box pose, written and kept as the tracking prior and ``last_pose``."""
        prior = self.prior if self.prior is not None and t_ns - self.prior_t <= self.cfg.prior_max_age_s * 1e9 else None
        pose = estimate_box_pose(self.cams, [d0, d1], self.model, prior=prior)
        self.w.write_all(frame_messages.box_messages(t_ns, pose.position, pose.quat_xyzw, pose.n_markers, pose.reproj_px,
                                                     pose.flags, n_rejected=pose.n_rejected), t_ns, now)
        self.box_fit.add(pose.valid, pose.n_markers, pose.n_rejected, pose.flags, pose.reproj_px)
        if pose.valid:
            self.prior, self.prior_t = pose, t_ns
            self.n_box_valid += 1
        elif self.status.box_valid:
            self.health_event(HealthEvent(t_ns, "box", "tracking_lost", 1, ",".join(pose.flags)))
        self.last_pose = pose

    def _count(self, t_ns: int, tri, ready_ns: int) -> None:
        """The status of the pair just written."""
        pose = self.last_pose
        seen = bool(np.any(tri.conf[0] > 0))
        self.recent.add(pose.valid, seen, ready_ns - self.arrival_ns)
        self.n_hand += seen
        self.last_pair_t = t_ns
        s = self.status
        s.pairs, s.markers, s.box_valid, s.hand_seen = s.pairs + 1, pose.n_markers, pose.valid, seen
        assert self.t0_ns is not None  # set by the first pair
        s.elapsed_s = (t_ns - self.t0_ns) / 1e9
        s.box_rate, s.hand_rate, s.latency_ms_p50, s.latency_ms_max = self.recent.figures()
        s.time_left_s = self.time_left_s()

    def cues_until(self, t_ns: int) -> None:
        for ev in (self.schedule.due(t_ns) if self.schedule is not None else ()):
            self.w.write(topics.CUE, "cchp.Cue", messages.cue_message(ev.t_ns, ev.event, ev.cue, self.protocol),
                         ev.t_ns, time.time_ns())
            self.cues_written += 1
            assert self.schedule is not None
            self.status.cue = f"cue {ev.cue.index + 1}/{self.schedule.n_cues} {ev.cue.label} {ev.event}"
            if self.cue_sink is not None:
                self.cue_sink(ev)

    def time_left_s(self) -> float | None:
        """Capture time (s) left until the protocol's end (lead-in + cues, appended ones included, + tail) or
        ``max_seconds``, the sooner; None when neither limits the recording."""
        elapsed = 0.0 if self.t0_ns is None else (self.last_pair_t - self.t0_ns) / 1e9
        limits = [] if self.cfg.max_seconds is None else [self.cfg.max_seconds]
        if self.schedule is not None:
            end = self.schedule.end_ns
            if end is None or self.t0_ns is None:
                cues_s = self.cfg.lead_in_s + self.protocol.total_s
            else:
                cues_s = (end - self.t0_ns) / 1e9
            limits.append(cues_s + self.cfg.tail_s)
        return max(min(limits) - elapsed, 0.0) if limits else None

    def protocol_done(self) -> bool:
        return self.schedule is not None and self.schedule.finished(self.last_pair_t, self.cfg.tail_s)


def _first_frames(sources, calibration):
    """Read one frame of each source and check its size against the calibration."""
    firsts = []
    for s in sources:
        f = s.read()
        if f is None:
            raise DataError(f"camera {s.name} delivered no frame ({s.end_reason or 'no data'})")
        cam = calibration.camera(s.name)
        h, w = f.image.shape[:2]
        if (w, h) != (cam.width, cam.height):
            raise DataError(f"camera {s.name} delivers {w}x{h} images but is calibrated for "
                            f"{cam.width}x{cam.height}; calibrate at the recording resolution")
        firsts.append(f)
    return firsts


def record(path: str | Path, sources: tuple[FrameSource, FrameSource], calibration: Calibration,
           box_model: BoxModel, detector: HandDetector, protocol: Protocol | None, config: RecorderConfig,
           status: Callable[[RecordStatus], None] | None = None,
           cue_sink: Callable[[ScheduledCue], None] | None = None,
           stop: threading.Event | None = None,
           clock: Callable[[int], None] | None = None,
           on_pair: Callable[[PairResult, "RecordingWriter"], None] | None = None,
           tap: Callable[[str, str, bytes, int], None] | None = None,
           schedule: CueScheduler | None = None) -> RecordingSummary:
    """Record one session into the new MCAP file ``path`` (see the module docstring); returns its summary.

    ``sources`` are named after calibrated cameras (``cam0``, ``cam1``); ``status`` is called about every
    ``config.status_interval_s`` of wall time; ``cue_sink`` receives each cue event as it is written and
    ``clock`` every frame pair's capture time (ns; the cue display animates with it). ``on_pair`` gets each
    frame pair's :class:`PairResult` once it is written, and the open writer (a live policy runs here, and
    what it writes with the writer goes into the same file, in capture-time order with the pair).
    ``tap`` sees every message written (:class:`collect.recording.RecordingWriter`). ``schedule``: a
    :class:`collect.cue_display.CueScheduler` of ``protocol`` that the caller holds, to append cues to the
    running session (redo cues) and hold its end; default: the protocol's cues only.
    An exception raised by ``on_pair`` or ``tap`` ends the recording; the file is finished cleanly first.
    """
    from collect.recording import RecordingWriter

    check_sources(calibration, sources)
    if schedule is not None and schedule.protocol is not protocol:
        raise DataError("the cue schedule given to record() must be built from the protocol given to it")
    rec_id = uuid.uuid4().hex
    with sources[0], sources[1]:
        firsts = _first_frames(sources, calibration)
        meta = session_metadata(config, protocol, sources, rec_id)
        with RecordingWriter(path, metadata=meta, calibration=calibration, protocol=protocol,
                             chunk_seconds=config.chunk_seconds, tap=tap) as writer:
            sess = _Session(writer, calibration, sources, box_model, detector, protocol, config, cue_sink, clock,
                            on_pair, schedule)
            reason = _run(sess, sources, firsts, config, status, stop)
            sess.pairer.finish()
            for ev in sess.pairer.pop_events():
                sess.health_event(ev)
            if reason.startswith("camera "):
                t = sess.last_pair_t or firsts[0].t_ns
                src = next(s for s in sources if s.end_reason and s.end_reason not in ("end of file", "end of folder"))
                sess.health_event(HealthEvent(t, src.name, "stall", 1, reason))
    if status is not None:
        status(sess.status)
    n = max(sess.status.pairs, 1)
    return RecordingSummary(str(path), rec_id, reason, sess.status.pairs, dict(sess.status.frames),
                            sess.status.elapsed_s, dict(sess.health), sess.n_box_valid / n, sess.n_hand / n,
                            sess.cues_written, sess.box_fit.summary())


def _run(sess: _Session, sources, firsts, cfg: RecorderConfig, status, stop) -> str:
    """The capture loop; returns why it stopped.

    Cameras (and files replayed in real time) are read by one thread each
    (:class:`collect.live.CameraThreads`), so a slow camera does not delay the
    other; files read as fast as possible (or a file beside a camera) are read
    in turn, every frame kept.
    """
    if all(getattr(s, "live", False) or getattr(s, "realtime", False) for s in sources):
        return _run_threaded(sess, sources, firsts, cfg, status, stop)
    pending = list(firsts)
    clock = _StatusClock(status, cfg.status_interval_s)
    try:
        while True:
            for c, src in enumerate(sources):  # both frames first: detector processes work on them at once
                pending[c] = pending[c] if pending[c] is not None else src.read()
                if pending[c] is not None:
                    sess.submit(c, pending[c], block=True)
            for c, src in enumerate(sources):
                f, pending[c] = pending[c], None
                if f is None:
                    return _end_reason(src)
                sess.frame(c, f)
            reason = _stop_reason(sess, cfg, stop)
            if reason:
                return reason
            clock.tick(sess.status)
    except KeyboardInterrupt:
        return "interrupted (Ctrl-C)"


def _run_threaded(sess: _Session, sources, firsts, cfg: RecorderConfig, status, stop) -> str:
    """The capture loop over one reader thread per camera; returns why it stopped."""
    from collect.live import CameraThreads

    clock, reported = _StatusClock(status, cfg.status_interval_s), [0] * len(sources)
    try:
        for c, f in enumerate(firsts):
            sess.submit(c, f, block=False)
        with CameraThreads(sources, firsts, on_frame=lambda c, f: sess.submit(c, f, block=False)) as threads:
            while True:
                got = threads.next(timeout_s=0.5)
                if got is not None and got.frame is None:
                    return _end_reason(sources[got.cam])
                if got is not None:
                    sess.frame(got.cam, got.frame, got.arrival_ns)
                for c, src in enumerate(sources):  # frames a full queue dropped, as health events
                    if threads.drops[c] > reported[c]:
                        t = sess.last_pair_t or firsts[c].t_ns
                        sess.health_event(HealthEvent(t, src.name, "drop", threads.drops[c] - reported[c],
                                                      "reader queue full: the recorder fell behind this camera"))
                        reported[c] = threads.drops[c]
                reason = _stop_reason(sess, cfg, stop)
                if reason:
                    return reason
                clock.tick(sess.status)
    except KeyboardInterrupt:
        return "interrupted (Ctrl-C)"


def _end_reason(src) -> str:
    """Why the capture stopped when ``src`` delivered no more frames."""
    if src.end_reason in ("end of file", "end of folder"):
        return f"{src.name}: {src.end_reason}"
    return f"camera {src.name}: {src.end_reason}"


def _stop_reason(sess: _Session, cfg: RecorderConfig, stop) -> str:
    """Why the capture should stop now ("" to go on): asked to, protocol finished, time limit."""
    if stop is not None and stop.is_set():
        return "stopped"
    if sess.protocol_done():
        return "protocol finished"
    if cfg.max_seconds is not None and sess.status.elapsed_s >= cfg.max_seconds:
        return "max_seconds reached"
    return ""


class _StatusClock:
    """Calls ``status(RecordStatus)`` at most every ``interval_s`` of wall time."""

    def __init__(self, status, interval_s: float) -> None:
        self.status, self.interval_s, self.last = status, interval_s, time.monotonic()

    def tick(self, current) -> None:
        if self.status is not None and time.monotonic() - self.last >= self.interval_s:
            self.status(current)
            self.last = time.monotonic()
