"""Write a simulated :class:`~collect.synth.session.Session` as the recorder writes a recording.

Topics and times (int ns): per camera and delivered frame ``/{cam}/hand2d``
and ``/{cam}/aruco`` at the camera's capture stamp (log time = receive);
a dropped frame gives a ``/health`` ``drop`` event instead. For each frame
pair both cameras delivered: ``/hand/keypoints`` (triangulated) and
``/box/track`` at cam0's capture stamp, logged after the later receive
plus processing, with the viewer topics ``/hand/scene``, ``/box/pose`` and
``/tf`` when ``viewer_topics``. Cue events on ``/cue``. Ground truth at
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
    cue_events = sorted([(int(s.t0_ns + round(w.countdown_s * 1e9)), 0, "countdown", w) for w in tl.cues]
                        + [(int(s.t0_ns + round(w.start_s * 1e9)), 1, "start", w) for w in tl.cues]
                        + [(int(s.t0_ns + round(w.end_s * 1e9)), 2, "end", w) for w in tl.cues],
                        key=lambda e: (e[0], e[1]))
    ci = 0
    meta = session_metadata(s, recording_id, generator)
    proc_ns = int(6e6)
    with _SessionClockWriter(path, clock_ns=s.t0_ns, end_ns=end_ns, metadata=meta, calibration=s.calibration,
                             protocol=s.protocol, overwrite=overwrite) as w:
        style = s.user
        w.write(topics.TRUTH_STYLE, "cchp.TruthStyle",
                msg.truth_style_message(s.t0_ns, style.id, style.family, style.params(), style.lag_s,
                                        style.consistent), s.t0_ns)
        for k in range(n):
            t_exp = int(clock.exposure_ns[k])
            while ci < len(cue_events) and cue_events[ci][0] <= t_exp:
                t_ev, _, event, win = cue_events[ci]
                w.write(topics.CUE, "cchp.Cue", msg.cue_message(t_ev, event, win.cue, s.protocol), t_ev)
                ci += 1
            for c, cam in enumerate(cams):
                t_c, t_r = int(clock.capture_ns[c, k]), int(clock.receive_ns[c, k])
                if clock.dropped[c, k]:
                    w.write(topics.HEALTH, "cchp.Health",
                            msg.health_message(t_c, cam, "drop", 1, f"frame {k} not delivered"), t_c, t_r)
                    continue
                w.write(topics.per_camera(topics.HAND_2D, cam), "cchp.HandKeypoints2D",
                        msg.hand2d_message(t_c, cam, uv[c, k], conf2d[c, k], DETECTOR), t_c, t_r)
                m = np.flatnonzero(s.marker_seen[c, k])
                w.write(topics.per_camera(topics.ARUCO, cam), "cchp.ArucoDetections",
                        msg.aruco_message(t_c, cam, ids[m].tolist(), corners[c, k, m]), t_c, t_r)
            if s.pairs[k]:
                t_p = int(clock.capture_ns[0, k])
                t_log = int(clock.receive_ns[:, k].max()) + proc_ns
                w.write_hand3d(t_p, xyz[k], conf3d[k], reproj[k], log_time_ns=t_log, scene=viewer_topics)
                ok = bool(track.valid[k])
                w.write_box(t_p, track.position[k] if ok else None, track.quat_xyzw[k] if ok else None,
                            int(track.n_markers[k]), None if not np.isfinite(track.reproj_px[k])
                            else round(float(track.reproj_px[k]), 4), track.flags[k], log_time_ns=t_log,
                            viz_topics=viewer_topics)
            w.write(topics.TRUTH_TWIST, "cchp.TruthTwist",
                    msg.truth_twist_message(t_exp, twist[k], s.box.position[k], q_box[k]), t_exp)
            w.write(topics.TRUTH_HAND, "cchp.TruthHand", msg.truth_hand_message(t_exp, truth[k]), t_exp)
        for t_ev, _, event, win in cue_events[ci:]:
            w.write(topics.CUE, "cchp.Cue", msg.cue_message(t_ev, event, win.cue, s.protocol), t_ev)
    return path
