"""Cue schedule (same clock as the synthetic sessions) and the cue display animation."""

from __future__ import annotations

import socket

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
    with socket.socket() as sock:  # a port nobody listens on now (another test run may be on this machine)
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with CueDisplay(proto, port=port) as disp:
        assert disp.url == f"http://127.0.0.1:{port}"
        disp.on_event(sched[1])  # start of cue 0
        disp.update(sched[1].t_ns + int(proto.cues[0].duration_s * 1e9))
        d = cue_displacement(proto, proto.cues[0], proto.cues[0].duration_s)
        np.testing.assert_allclose(np.asarray(disp._box.position), d[:3] + np.array([0, 0, 0.1]), atol=1e-6)


def _tiny():
    from collect.protocol import CueSpec, Protocol

    return Protocol("tiny", (CueSpec(0, "tx+", 1.0, 0.5), CueSpec(1, "ry-", 1.0, 0.5)), countdown_s=0.5)


def test_scheduler_gives_the_protocol_events_then_appended_cues_after_the_last_rest():
    from collect.cue_display import CueScheduler
    from collect.protocol import CueSpec

    proto = _tiny()
    s = CueScheduler(proto, lead_in_s=1.0)
    with pytest.raises(DataError):
        s.append(CueSpec(2, "tx+", 1.0, 0.5))  # before the session started
    t0 = 10**9
    s.start(t0)
    s.start(t0 + 5)  # a later start does nothing
    assert s.end_ns == t0 + int(1e9 * (1.0 + proto.total_s)) and s.n_cues == 2
    out = s.due(t0 + int(1.6e9))  # countdown (1.0) and start (1.5) of cue 0
    assert [(e.event, e.cue.index) for e in out] == [("countdown", 0), ("start", 0)]
    assert s.due(t0 + int(1.6e9)) == []
    ev = s.append(CueSpec(2, "tx+", 1.0, 0.5))
    assert ev.t_ns == t0 + int(1e9 * (1.0 + proto.total_s)) and s.n_cues == 3
    rest = s.due(t0 + 10**11)
    assert [(e.event, e.cue.index) for e in rest][-3:] == [("countdown", 2), ("start", 2), ("end", 2)]
    assert [e.t_ns for e in rest] == sorted(e.t_ns for e in rest)
    assert s.end_ns == ev.t_ns + int(1e9 * (0.5 + 1.0 + 0.5))


def test_scheduler_holds_the_end_and_cues_at_once_when_run_out():
    from collect.cue_display import CueScheduler
    from collect.protocol import CueSpec

    s = CueScheduler(_tiny(), lead_in_s=0.0)
    s.start(0)
    late = 20 * 10**9
    s.due(late)
    assert s.finished(late, tail_s=1.0)
    s.hold()
    assert not s.finished(late, tail_s=1.0)
    ev = s.append(CueSpec(2, "rz+", 1.0, 0.5))
    s.release()
    assert ev.t_ns == late  # the schedule had run out: countdown now
    assert not s.finished(late + 10**9, tail_s=1.0)  # its events are not out yet
    s.due(late + 3 * 10**9)
    assert not s.finished(late + 2 * 10**9, tail_s=1.0) and s.finished(late + 3 * 10**9, tail_s=1.0)
    assert s.append(CueSpec(3, "rz+", 1.0, 0.5), deadline_ns=late + 4 * 10**9) is None  # would end too late
    assert s.n_cues == 3
