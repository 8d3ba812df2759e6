"""One simulated recording session: a user, a handler, the rig and the sensors, as arrays.

:func:`simulate_session` runs the whole chain for one user on the frame
clock: timeline -> user's hand -> handler's box -> 2D detections and ArUco
corners in both cameras -> the recorder's 3D hand (collect.triangulation)
and box track (collect.box objective, :mod:`collect.synth.box_track`).
Nothing is written here; :mod:`collect.synth.writer` turns a session into
an MCAP recording.
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import cast

import numpy as np

from collect.box import BoxModel, default_box, marker_corners_box_frame
from collect.geometry import Calibration
from collect.protocol import Protocol
from collect.synth.box_track import BoxTrack, track_box
from collect.synth.handler import BoxMotion, HandlerSpec, box_motion
from collect.synth.motions import Timeline, session_timeline
from collect.synth.sensing import FrameClock, SensingSpec, frame_clock, sense_hand, sense_markers
from collect.synth.users import HandTrajectory, SimulatedUser, UserSpec
from collect.triangulation import Triangulated, triangulate


@dataclass(frozen=True, eq=False)
class Session:
    """Everything about one session. ``pairs`` (n,) bool: frames both cameras delivered."""

    user: UserSpec
    handler: HandlerSpec
    protocol: Protocol
    calibration: Calibration
    box_model: BoxModel
    t0_ns: int
    timeline: Timeline
    hand: HandTrajectory
    box: BoxMotion
    clock: FrameClock
    uv: np.ndarray
    uv_conf: np.ndarray
    marker_px: np.ndarray
    marker_seen: np.ndarray
    pairs: np.ndarray
    hand3d: Triangulated
    track: BoxTrack


def simulate_session(user: UserSpec, handler: HandlerSpec, protocol: Protocol, calibration: Calibration,
                     sensing: SensingSpec, seed: int, t0_ns: int, box_model: BoxModel | None = None) -> Session:
    """Simulate one user's session of ``protocol``; deterministic for ``(user, handler, seed)``."""
    model = box_model or default_box()
    rng = np.random.default_rng([seed, user.seed, 23])
    tl = session_timeline(protocol, rate_hz=sensing.fps)
    cut = [int(round(w.countdown_s * tl.rate_hz)) for w in tl.cues] + [len(tl.t)]
    hand = SimulatedUser(user, seed=seed).perform(tl.t, tl.intent, list(zip(cut[:-1], cut[1:])))
    box = box_motion(tl, handler, user.lag_s, rng)
    cams = calibration.cameras
    clock = frame_clock(tl.t, len(cams), t0_ns, sensing, rng)
    uv, conf = sense_hand(cams, hand.keypoints, hand.R_hand, sensing, rng)
    mc = marker_corners_box_frame(model)
    corners_b = np.stack([mc[i] for i in model.marker_ids])
    normals_b = np.stack([f.R[:, 2] for f in model.faces])
    mpx, mseen = sense_markers(cams, corners_b, normals_b, box.position, box.R, sensing, rng)
    # a dropped frame delivers nothing from that camera
    uv[clock.dropped] = np.nan
    conf[clock.dropped] = 0.0
    mseen[clock.dropped] = False
    pairs = cast(np.ndarray, ~clock.dropped.any(axis=0))
    hand3d = triangulate(cams, uv, conf)
    track = track_box(cams, mpx, mseen, model)
    return Session(user, handler, protocol, calibration, model, int(t0_ns), tl, hand, box, clock, uv, conf,
                   mpx, mseen, pairs, hand3d, track)
