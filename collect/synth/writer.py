"""Write a simulated :class:`~collect.synth.session.Session` as the recorder writes a recording.

Topics and times (int ns): per camera and delivered frame ``/{cam}/hand2d``
and ``/{cam}/aruco`` at the camera's capture stamp (log time = receive);
dropped frames give a ``/health`` ``drop`` event at the camera's next
frame. For each frame pair both cameras delivered, at the pair's mean
capture time: ``/box/track`` (``/health`` ``tracking_lost`` when the box is
lost) and ``/hand/keypoints``, with the viewer topics ``/box/pose``,
``/tf`` and ``/hand/scene`` when ``viewer_topics``. Cue events on ``/cue``
(``collect.cue_display.cue_schedule`` from the first pair). This is what
``collect.recorder`` writes for the same frames. Ground truth at
the true exposure times: ``/truth/twist`` and ``/truth/hand`` every frame,
``/truth/style`` once. Metadata ``session`` (``synthetic: "true"``) and
``synthetic`` (the generator's parameters, JSON-encoded where structured).

Byte-identical output for the same inputs: the writer's clock (attachment
and end record times) is the session's clock, not the wall clock.
"""

from __future__ import annotations

import gc
import json
from typing import cast
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from collect import messages as msg
from collect import topics
from collect.cue_display import cue_schedule
from collect.recording import RecordingWriter
from cchp.core.public import software_version
from cchp.core.so3 import from_matrix
from collect.synth import encode as enc
from collect.synth.session import Session

DETECTOR = "synthetic-openpose"


class _SessionClock:
    """The writer's clock (attachment and end times, ns): the session start, then its end."""

    def __init__(self, t_ns: int) -> None:
        self.t_ns = int(t_ns)

    def __call__(self) -> int:
        return self.t_ns


def _utc(t_ns: int) -> str:
    import datetime as dt

    return dt.datetime.fromtimestamp(t_ns / 1e9, tz=dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def session_metadata(s: Session, recording_id: str, generator: dict[str, str]) -> dict[str, dict[str, str]]:
    """The ``session`` and ``synthetic`` metadata records of a synthetic recording."""
    serials = ",".join(c.serial for c in s.calibration.cameras)
    session = {"user_id": s.user.id, "handler_id": f"H-{s.user.id}", "protocol": s.protocol.name,
               "software_version": software_version(), "camera_serials": serials,
               "synthetic": "true", "recording_id": recording_id, "started_utc": _utc(s.t0_ns)}
    synthetic = dict(generator)
    synthetic |= {"user": json.dumps(s.user.params(), sort_keys=True),
                  "handler": json.dumps(s.handler.params(), sort_keys=True)}
    return {"session": session, "synthetic": synthetic}


@contextmanager
def _gc_paused() -> Iterator[None]:
    """The cyclic garbage collector off for a while: the bulk encoders build millions of small lists that
    stay alive (none is garbage), and the collector would walk them again and again."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class _Frames:
    """The session's arrays rounded once, in bulk, to what a detector reports (micrometres, millipixels,
    1e-4 confidences), every per-frame message encoded once for all frames (:mod:`collect.synth.encode`:
    the builders' bytes), and the per-frame writing of camera frames, frame pairs and ground truth."""

    def __init__(self, w: RecordingWriter, s: Session, viewer_topics: bool) -> None:
        self.w, self.s, self.viewer = w, s, viewer_topics
        self.cams = [c.name for c in s.calibration.cameras]
        self.uv, self.conf2d = np.round(s.uv, 3), np.round(s.uv_conf, 4)
        self.xyz, self.conf3d = np.round(s.hand3d.xyz, 6), np.round(s.hand3d.conf, 4)
        self.reproj = np.round(s.hand3d.reproj_px, 3)
        self.truth, self.twist = np.round(s.hand.keypoints, 6), np.round(s.box.twist, 7)
        self.q_box = from_matrix(s.box.R)
        self.ids, self.corners = np.asarray(s.box_model.marker_ids), np.round(s.marker_px, 3)
        cap = s.clock.capture_ns
        self.pair_t = (cap[0] + cap[1]) // 2 if len(self.cams) == 2 else cap[0]
        first = int(self.pair_t[np.flatnonzero(s.pairs)[0]]) if s.pairs.any() else int(s.clock.exposure_ns[0])
        lead_in = s.timeline.cues[0].countdown_s if s.timeline.cues else 1.0
        self.cues = cue_schedule(s.protocol, first, lead_in)
        self.next_cue = 0
        self.lost = [0] * len(self.cams)
        self.last_t = [0] * len(self.cams)
        self.box_was_valid = False
        with _gc_paused():
            self._encode_all()

    def _encode_all(self) -> None:
        """Every per-frame message's bytes, for all frames at once (:mod:`collect.synth.encode`)."""
        s, cap = self.s, self.s.clock.capture_ns
        self.topic_aruco = [topics.per_camera(topics.ARUCO, cam) for cam in self.cams]
        self.topic_hand2d = [topics.per_camera(topics.HAND_2D, cam) for cam in self.cams]
        self.aruco = [enc.aruco_json(cap[c], cam, self.ids, self.corners[c], s.marker_seen[c])
                      for c, cam in enumerate(self.cams)]
        self.hand2d = [enc.hand2d_json(cap[c], cam, self.uv[c], self.conf2d[c], DETECTOR)
                       for c, cam in enumerate(self.cams)]
        self.dropped = s.clock.dropped.tolist()
        self.cap, self.recv = cap.tolist(), s.clock.receive_ns.tolist()
        tr, k = s.track, np.flatnonzero(s.pairs)
        self.pair_row = np.cumsum(s.pairs) - 1                   # frame -> its row among the pairs
        self.box, self.box_pose, self.box_tf = enc.box_json(
            self.pair_t[k], tr.position[k], tr.quat_xyzw[k], tr.valid[k], tr.n_markers[k], tr.reproj_px[k],
            [tr.flags[i] for i in k.tolist()], self.viewer)
        self.hand3d, self.scene = enc.hand3d_json(self.pair_t[k], self.xyz[k], self.conf3d[k], self.reproj[k],
                                                  self.viewer)
        t = s.clock.exposure_ns
        self.truth_twist = enc.truth_twist_json(t, self.twist, s.box.position, self.q_box)
        self.truth_hand = enc.truth_hand_json(t, self.truth)
        self.exposure = t.tolist()

    def camera_frame(self, c: int, k: int) -> None:
        """ArUco corners and 2D hand of camera ``c`` at frame ``k`` (or nothing, when it dropped the frame)."""
        w, cam = self.w, self.cams[c]
        if self.dropped[c][k]:
            self.lost[c] += 1
            return
        t_c, t_r = self.cap[c][k], self.recv[c][k]
        if self.lost[c]:  # the recorder notices a drop at the camera's next delivered frame
            gap_ms = (t_c - self.last_t[c]) / 1e6
            w.write(topics.HEALTH, "cchp.Health",
                    msg.health_message(t_c, cam, "drop", self.lost[c], f"{gap_ms:.1f} ms gap"), t_c)
            self.lost[c] = 0
        self.last_t[c] = t_c
        w.write_encoded(self.topic_aruco[c], "cchp.ArucoDetections", self.aruco[c][k], t_c, t_r)
        w.write_encoded(self.topic_hand2d[c], "cchp.HandKeypoints2D", self.hand2d[c][k], t_c, t_r)

    def cues_until(self, t_ns: int | None) -> None:
        """Cue events up to ``t_ns`` (all remaining ones for None)."""
        while self.next_cue < len(self.cues) and (t_ns is None or self.cues[self.next_cue].t_ns <= t_ns):
            ev = self.cues[self.next_cue]
            self.w.write(topics.CUE, "cchp.Cue", msg.cue_message(ev.t_ns, ev.event, ev.cue, self.s.protocol),
                         ev.t_ns)
            self.next_cue += 1

    def pair(self, k: int) -> None:
        """Box track and triangulated hand of frame pair ``k`` at its mean capture time
        (the messages of :func:`collect.frame_messages.box_messages` and ``hand_messages``)."""
        w, tr, i = self.w, self.s.track, int(self.pair_row[k])
        t_p = int(self.pair_t[k])
        self.cues_until(t_p)
        ok = bool(tr.valid[k])
        w.write_encoded(topics.BOX_TRACK, "cchp.BoxTrack", self.box[i], t_p)
        pose, tf = self.box_pose[i], self.box_tf[i]
        if pose is not None:
            w.write_encoded(topics.BOX_POSE, "foxglove.PoseInFrame", pose, t_p)
            w.write_encoded(topics.TF, "foxglove.FrameTransform", cast(bytes, tf), t_p)  # set with the pose
        if self.box_was_valid and not ok:
            w.write(topics.HEALTH, "cchp.Health",
                    msg.health_message(t_p, "box", "tracking_lost", 1, ",".join(tr.flags[k])), t_p)
        self.box_was_valid = ok
        w.write_encoded(topics.HAND_3D, "cchp.HandKeypoints3D", self.hand3d[i], t_p)
        if self.viewer:
            w.write_encoded(topics.HAND_SCENE, "foxglove.SceneUpdate", cast(bytes, self.scene[i]), t_p)

    def truth_frame(self, k: int) -> None:
        """True box twist and pose, and the true hand, at the exposure time of frame ``k``."""
        t = self.exposure[k]
        self.w.write_encoded(topics.TRUTH_TWIST, "cchp.TruthTwist", self.truth_twist[k], t)
        self.w.write_encoded(topics.TRUTH_HAND, "cchp.TruthHand", self.truth_hand[k], t)


def write_session(path: str | Path, s: Session, *, recording_id: str, generator: dict[str, str],
                  viewer_topics: bool = True, overwrite: bool = False) -> Path:
    """Write session ``s`` to ``path`` (MCAP); returns the path."""
    path = Path(path)
    end_ns = int(s.clock.receive_ns.max()) + 10_000_000
    meta = session_metadata(s, recording_id, generator)
    clock = _SessionClock(s.t0_ns)
    with RecordingWriter(path, metadata=meta, calibration=s.calibration, protocol=s.protocol, overwrite=overwrite,
                         clock_ns=clock) as w:
        u = s.user
        w.write(topics.TRUTH_STYLE, "cchp.TruthStyle",
                msg.truth_style_message(s.t0_ns, u.id, u.family, u.params(), u.lag_s, u.consistent), s.t0_ns)
        frames = _Frames(w, s, viewer_topics)
        for k in range(len(s.timeline.t)):
            for c in range(len(frames.cams)):
                frames.camera_frame(c, k)
            if s.pairs[k]:
                frames.pair(k)
            frames.truth_frame(k)
        frames.cues_until(None)
        clock.t_ns = end_ns
    return path
