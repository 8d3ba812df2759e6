"""The simulated live rig: cameras paced like cameras, a user who performs the cue it is shown, and the
recorder running it with a cue appended to the running schedule."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from collect.cue_display import CueScheduler
from collect.protocol import CueSpec, Protocol
from collect.recorder import RecorderConfig, record
from collect import open_recording
from collect.streams import read_cues, read_hand3d
from collect.synth.live_rig import LiveUser, SimulatedCamera, simulated_rig
from collect.synth.rig import default_rig
from collect.synth.sensing import SensingSpec
from collect.synth.users import sample_users
from collect.triangulation import triangulate

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

SPEC = replace(sample_users(1, seed=2, n_inconsistent=0)[0], consistency=1.0)


def test_camera_runs_on_the_nominal_clock_at_its_speed():
    cam = SimulatedCamera("cam0", (64, 48), start_ns=10**12, fps=30.0, speed=10.0,
                          sensing=SensingSpec(drop_prob=0.2), seed=1, max_frames=60)
    t0 = time.monotonic()
    with cam:
        frames = []
        while (f := cam.read()) is not None:
            frames.append(f)
    wall = time.monotonic() - t0
    assert cam.realtime and not cam.live and cam.end_reason == "end of file"
    assert 30 <= len(frames) < 60  # some frames dropped by the camera
    assert frames[0].image.shape == (48, 64, 3)
    t = np.array([f.t_ns for f in frames])
    assert np.all(np.diff(t) > 0)
    k = (t - 10**12) * 30 / 1e9  # frame numbers on the nominal clock, jitter within a few ms
    assert np.all(np.abs(k - np.round(k)) < 0.2)
    assert wall >= 59 / 300 * 0.9  # paced: 60 frames at 10 x 30 fps take 0.2 s at least
    with pytest.raises(Exception):
        SimulatedCamera("cam1", (64, 48), 0, speed=0)


def _wrist_path(user: LiveUser, cue: CueSpec, countdown_ns: int, protocol: Protocol) -> np.ndarray:
    """Triangulated wrist (n, 3) m over the cue, from what the two cameras detect."""
    calib = user.calibration
    t = countdown_ns + int(protocol.countdown_s * 1e9) + np.arange(int(cue.duration_s * 30) + 15) * 33_333_333
    uv = np.stack([[user.detections(c.name, int(ti)).uv for ti in t] for c in calib.cameras])
    conf = np.stack([[user.detections(c.name, int(ti)).conf for ti in t] for c in calib.cameras])
    return triangulate(calib.cameras, uv, conf).xyz[:, 0]


def test_user_performs_the_cue_it_is_shown_and_mirrors_an_improvised_one():
    from collect.cue_display import ScheduledCue

    p = Protocol("p", (CueSpec(0, "tx+", 2.0, 1.0), CueSpec(1, "tx+", 2.0, 1.0), CueSpec(2, "tx+", 2.0, 1.0)))
    user = LiveUser(SPEC, p, default_rig(), start_ns=0, improvise={1})
    at_rest = _wrist_path(user, p.cues[0], 0, p)  # nothing cued yet: the hand stays at rest
    assert np.linalg.norm(np.nanmedian(at_rest[-8:], axis=0) - np.nanmedian(at_rest[:8], axis=0)) < 0.015
    moves = []
    for i, cue in enumerate(p.cues):
        t = (10 + 5 * i) * 10**9
        user.on_cue(ScheduledCue(t, "countdown", cue))
        w = _wrist_path(user, cue, t, p)
        moves.append(np.nanmedian(w[-8:], axis=0) - np.nanmedian(w[:8], axis=0))  # misses are NaN
    assert user.performed == [(0, "tx+", False), (1, "tx+", True), (2, "tx+", False)]
    own, mirrored, again = moves
    assert np.linalg.norm(own) > 0.05  # a visible gesture
    assert np.dot(own, again) / (np.linalg.norm(own) * np.linalg.norm(again)) > 0.9
    assert np.dot(own, mirrored) / (np.linalg.norm(own) * np.linalg.norm(mirrored)) < -0.8


def test_record_with_the_simulated_rig_and_a_cue_appended_while_it_runs(tmp_path):
    p = Protocol("tiny", (CueSpec(0, "tz+", 0.6, 0.2), CueSpec(1, "rz-", 0.6, 0.2)), countdown_s=0.2)
    rig = simulated_rig(SPEC, p, speed=4.0)
    sched = CueScheduler(p, lead_in_s=0.2)
    events = []

    def sink(ev):
        rig.user.on_cue(ev)
        events.append(ev)
        if ev.event == "end" and ev.cue.index == 0:
            sched.append(CueSpec(2, "tz+", 0.6, 0.2))

    ends = []  # capture time at which the recording will end, as the status line counts down to it
    s = record(tmp_path / "s.mcap", rig.sources, rig.calibration, rig.box_model, rig.detector, p,
               RecorderConfig("NEW01", "none", synthetic=True, lead_in_s=0.2, tail_s=0.2, status_interval_s=0.02),
               cue_sink=sink, schedule=sched, status=lambda st: ends.append(st.elapsed_s + st.time_left_s))
    assert s.stop_reason == "protocol finished" and s.cues_written == 9
    assert ends[0] == pytest.approx(0.2 + 2 * 1.0 + 0.2, abs=0.01)
    assert any(e == pytest.approx(0.2 + 3 * 1.0 + 0.2, abs=0.01) for e in ends)  # the appended cue counted
    rec = open_recording(s.path)
    cues = [(c.index, c.event) for c in read_cues(rec)]
    assert cues[-3:] == [(2, "countdown"), (2, "start"), (2, "end")]
    assert [e.cue.index for e in events if e.event == "start"] == [0, 1, 2]
    t, xyz, conf = read_hand3d(rec)
    assert np.isfinite(xyz).all(axis=2).mean() > 0.5  # the hand seen through the sensing model
    assert (t[-1] - t[0]) / 1e9 >= 0.2 + 3 * 1.0 + 0.2 - 0.1  # the appended cue was recorded to its end
    with pytest.raises(Exception, match="built from the protocol"):
        record(tmp_path / "t.mcap", rig.sources, rig.calibration, rig.box_model, rig.detector,
               replace(p, name="other"), RecorderConfig("NEW01", "none"), schedule=sched)
