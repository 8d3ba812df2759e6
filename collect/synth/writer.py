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

Byte-identical output for the same inputs: the attachment times and the
end record's time come from the session clock, not the wall clock.
"""

from __future__ import annotations

import json
from contextlib import ExitStack
from pathlib import Path
from unittest import mock

import numpy as np

from collect import messages as msg
from collect import recording as _recording
from collect import topics
from collect.cue_display import cue_schedule
from collect.recording import RecordingWriter
from collect.synth._so3 import quat_from_matrix
from collect.synth.session import Session

DETECTOR = "synthetic-openpose"


def _utc(t_ns: int) -> str:
    import datetime as dt

    return dt.datetime.fromtimestamp(t_ns / 1e9, tz=dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class _SessionClockWriter(RecordingWriter):
    """A :class:`RecordingWriter` whose attachment and end times come from a given clock (reproducible files)."""

    def __init__(self, path: Path, *, clock_ns: int, end_ns: int, **kwargs) -> None:
        self._clock_ns, self._end_ns = int(clock_ns), int(end_ns)
        super().__init__(path, **kwargs)

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        self._mcap.add_attachment(create_time=self._clock_ns, log_time=self._clock_ns, name=name,
                                  media_type=media_type, data=bytes(data))

    def close(self, status: str = "ok", detail: str = "") -> None:
        with ExitStack() as stack:
            stack.enter_context(mock.patch.object(_recording, "_utc_now", lambda: _utc(self._end_ns)))
            super().close(status, detail)


def session_metadata(s: Session, recording_id: str, generator: dict[str, str]) -> dict[str, dict[str, str]]:
    """The ``session`` and ``synthetic`` metadata records of a synthetic recording."""
    serials = ",".join(c.serial for c in s.calibration.cameras)
    session = {"user_id": s.user.id, "handler_id": f"H-{s.user.id}", "protocol": s.protocol.name,
               "software_version": _recording._software_version(), "camera_serials": serials,
               "synthetic": "true", "recording_id": recording_id, "started_utc": _utc(s.t0_ns)}
    synthetic = dict(generator)
    synthetic |= {"user": json.dumps(s.user.params(), sort_keys=True),
                  "handler": json.dumps(s.handler.params(), sort_keys=True)}
    return {"session": session, "synthetic": synthetic}


def write_session(path: str | Path, s: Session, *, recording_id: str, generator: dict[str, str],
                  viewer_topics: bool = True, overwrite: bool = False) -> Path:
    """Write session ``s`` to ``path`` (MCAP); returns the path."""
    path = Path(path)
    tl, clock = s.timeline, s.clock
    cams = [c.name for c in s.calibration.cameras]
    n = len(tl.t)
    end_ns = int(clock.receive_ns.max()) + 10_000_000
    q_box = quat_from_matrix(s.box.R)
    # round once, in bulk: micrometres, millipixels, 1e-4 confidences (the precision a detector reports)
    uv = np.round(s.uv, 3)
    conf2d = np.round(s.uv_conf, 4)
    xyz = np.round(s.hand3d.xyz, 6)
    conf3d = np.round(s.hand3d.conf, 4)
    reproj = np.round(s.hand3d.reproj_px, 3)
    truth = np.round(s.hand.keypoints, 6)
    twist = np.round(s.box.twist, 7)
    ids = np.asarray(s.box_model.marker_ids)
    corners = np.round(s.marker_px, 3)
    track = s.track
    pair_t = ((clock.capture_ns[0] + clock.capture_ns[1]) // 2) if len(cams) == 2 else clock.capture_ns[0]
    first_pair = int(pair_t[np.flatnonzero(s.pairs)[0]]) if s.pairs.any() else int(clock.exposure_ns[0])
    cue_events = cue_schedule(s.protocol, first_pair, tl.cues[0].countdown_s if tl.cues else 1.0)
    ci = 0
    meta = session_metadata(s, recording_id, generator)
    with _SessionClockWriter(path, clock_ns=s.t0_ns, end_ns=end_ns, metadata=meta, calibration=s.calibration,
                             protocol=s.protocol, overwrite=overwrite) as w:
        style = s.user
        w.write(topics.TRUTH_STYLE, "cchp.TruthStyle",
                msg.truth_style_message(s.t0_ns, style.id, style.family, style.params(), style.lag_s,
                                        style.consistent), s.t0_ns)
        lost = [0] * len(cams)
        last_t = [0] * len(cams)
        box_was_valid = False
        for k in range(n):
            t_exp = int(clock.exposure_ns[k])
            for c, cam in enumerate(cams):
                if clock.dropped[c, k]:
                    lost[c] += 1
                    continue
                t_c, t_r = int(clock.capture_ns[c, k]), int(clock.receive_ns[c, k])
                if lost[c]:  # the recorder notices a drop at the next delivered frame
                    w.write(topics.HEALTH, "cchp.Health", msg.health_message(
                        t_c, cam, "drop", lost[c], f"{(t_c - last_t[c]) / 1e6:.1f} ms gap"), t_c)
                    lost[c] = 0
                last_t[c] = t_c
                m = np.flatnonzero(s.marker_seen[c, k])
                w.write(topics.per_camera(topics.ARUCO, cam), "cchp.ArucoDetections",
                        msg.aruco_message(t_c, cam, ids[m].tolist(), corners[c, k, m]), t_c, t_r)
                w.write(topics.per_camera(topics.HAND_2D, cam), "cchp.HandKeypoints2D",
                        msg.hand2d_message(t_c, cam, uv[c, k], conf2d[c, k], DETECTOR), t_c, t_r)
            if s.pairs[k]:
                t_p = int(pair_t[k])
                while ci < len(cue_events) and cue_events[ci].t_ns <= t_p:
                    ev = cue_events[ci]
                    w.write(topics.CUE, "cchp.Cue", msg.cue_message(ev.t_ns, ev.event, ev.cue, s.protocol), ev.t_ns)
                    ci += 1
                ok = bool(track.valid[k])
                w.write_box(t_p, track.position[k] if ok else None, track.quat_xyzw[k] if ok else None,
                            int(track.n_markers[k]), None if not np.isfinite(track.reproj_px[k])
                            else round(float(track.reproj_px[k]), 4), track.flags[k], viz_topics=viewer_topics)
                if box_was_valid and not ok:
                    w.write(topics.HEALTH, "cchp.Health",
                            msg.health_message(t_p, "box", "tracking_lost", 1, ",".join(track.flags[k])), t_p)
                box_was_valid = ok
                w.write_hand3d(t_p, xyz[k], conf3d[k], reproj[k], scene=viewer_topics)
            w.write(topics.TRUTH_TWIST, "cchp.TruthTwist",
                    msg.truth_twist_message(t_exp, twist[k], s.box.position[k], q_box[k]), t_exp)
            w.write(topics.TRUTH_HAND, "cchp.TruthHand", msg.truth_hand_message(t_exp, truth[k]), t_exp)
        for ev in cue_events[ci:]:
            w.write(topics.CUE, "cchp.Cue", msg.cue_message(ev.t_ns, ev.event, ev.cue, s.protocol), ev.t_ns)
    return path
