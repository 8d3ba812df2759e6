"""Cue schedule (same clock as the synthetic sessions) and the cue display animation."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.cue_display import CueDisplay, cue_displacement, cue_schedule
from collect.protocol import default_protocol
from collect.synth.motions import session_timeline


def test_schedule_matches_the_synthetic_session_timeline():
    proto = default_protocol(seed=3)
    sched = cue_schedule(proto, t0_ns=5 * 10**9, lead_in_s=1.0)
    assert len(sched) == 3 * len(proto.cues)
    assert [e.event for e in sched[:3]] == ["countdown", "start", "end"]
    tl = session_timeline(proto, rate_hz=30.0, lead_in_s=1.0)
    starts = [(e.t_ns - 5 * 10**9) / 1e9 for e in sched if e.event == "start"]
    ends = [(e.t_ns - 5 * 10**9) / 1e9 for e in sched if e.event == "end"]
    np.testing.assert_allclose(starts, [w.start_s for w in tl.cues], atol=1e-9)
    np.testing.assert_allclose(ends, [w.end_s for w in tl.cues], atol=1e-9)
    assert all(a.t_ns <= b.t_ns for a, b in zip(sched, sched[1:]))
    with pytest.raises(DataError):
        cue_schedule(proto, 0, lead_in_s=-1)


def test_displacement_follows_min_jerk_and_reaches_the_amplitude():
    proto = default_protocol()
    cue = next(c for c in proto.cues if c.label == "tx+ry-")
    d_end = cue_displacement(proto, cue, cue.duration_s)
    np.testing.assert_allclose(d_end, [proto.lin_amplitude_m, 0, 0, 0, -proto.ang_amplitude_rad, 0])
    np.testing.assert_allclose(cue_displacement(proto, cue, 0.0), 0.0)
    half = cue_displacement(proto, cue, cue.duration_s / 2)
    np.testing.assert_allclose(half, d_end / 2)
    # its time derivative is the protocol's commanded twist
    t = 1.3
    num = (cue_displacement(proto, cue, t + 1e-5) - cue_displacement(proto, cue, t - 1e-5)) / 2e-5
    np.testing.assert_allclose(num, proto.twist(cue, np.array([t]))[0], rtol=1e-5, atol=1e-9)


def test_display_serves_on_localhost_and_animates():
    proto = default_protocol()
    sched = cue_schedule(proto, 0)
    with CueDisplay(proto, port=18931) as disp:
        assert disp.url == "http://127.0.0.1:18931"
        disp.on_event(sched[1])  # start of cue 0
        disp.update(sched[1].t_ns + int(proto.cues[0].duration_s * 1e9))
        d = cue_displacement(proto, proto.cues[0], proto.cues[0].duration_s)
        np.testing.assert_allclose(np.asarray(disp._box.position), d[:3] + np.array([0, 0, 0.1]), atol=1e-6)
