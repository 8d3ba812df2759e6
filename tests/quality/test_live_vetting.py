"""The live new-user flow (quality.live_vetting) fed as the recorder feeds it: cue events and frame pairs.

The hand is an array gesture per cue (conftest ``fakes``); a clip made to disagree is the mirrored motion.
A small driver plays the recorder: the schedule's due events, then the frame pair, at 30 Hz on the
capture clock, waiting for each clip's verdict so that the runs are deterministic.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from collect.cue_display import CueScheduler
from collect.protocol import CueSpec, Protocol
from collect.recorder import PairResult
from quality.context import load_context
from quality.live_vetting import LiveNewUser, SittingConfig

T0 = 1_800_000_000 * 10**9
STEP = 33_333_333
LABELS = ["tx+", "ry-", "tz+", "rx+", "tx+", "ry-", "tz+", "rx+"]
MIRROR = {"tx+": "tx-", "ry-": "ry+", "tz+": "tz-", "rx+": "rx-"}


def _protocol() -> Protocol:
    return Protocol("live-test", tuple(CueSpec(i, lab, 1.5, 0.5) for i, lab in enumerate(LABELS)), countdown_s=0.5)


class Drive:
    """Plays a session into ``flow``: ``bad`` session cues perform the mirrored motion (or, for a dict, the
    motion it gives per session cue) instead of the cued one; ``stop_at_s``
    ends the session early (capture seconds from the start); returns when the schedule is finished."""

    def __init__(self, fakes, flow: LiveNewUser, schedule: CueScheduler, bad=(), stop_at_s=None):
        self.fakes, self.flow, self.schedule = fakes, flow, schedule
        self.bad = bad if isinstance(bad, dict) else {i: None for i in bad}
        self.stop_at_s = stop_at_s
        self.events, self.rng = [], np.random.default_rng(0)

    def gesture(self, cue: CueSpec) -> np.ndarray:
        label = self.flow._cue(cue.index).label
        if cue.index in self.bad:
            label = self.bad[cue.index] or MIRROR[label]
        return self.fakes.fake_x(label, self.rng, n=46)

    def run(self) -> None:
        rest = self.fakes.fake_x("tx+", self.rng, n=2)[0]
        self.schedule.start(T0)
        t, current, k = T0, None, 0
        while not self.schedule.finished(t, tail_s=1.0):
            if self.stop_at_s is not None and t - T0 >= self.stop_at_s * 1e9:
                return
            for ev in self.schedule.due(t):
                self.flow.on_cue(ev)
                if ev.event == "start":
                    current, k = self.gesture(ev.cue), 0
                elif ev.event == "end":
                    current = None
            x = rest if current is None else current[min(k, len(current) - 1)]
            k += 1
            self.flow.on_pair(PairResult(t, 0, x, np.ones(21), SimpleNamespace(valid=False)), None)
            self.flow.wait_judged()
            t += STEP


def _flow(budget_s=60.0, **kw):
    p = _protocol()
    sched = CueScheduler(p, lead_in_s=1.0)
    events = []
    flow = LiveNewUser(p, "NEW01", sched, SittingConfig(budget_s=budget_s, **kw), lambda n, f: events.append((n, f)),
                       started=0.0)
    flow.startup_s = 0.0  # the session clock starts at the first pair (no command start-up here)
    return p, sched, flow, events


def test_first_clips_wait_for_their_pair_then_are_kept(fakes, tmp_path):
    p, sched, flow, events = _flow()
    Drive(fakes, flow, sched).run()
    verdicts = [f for n, f in events if n == "verdict"]
    first = {f["cue"]: f["verdict"] for f in verdicts[:4]}
    assert first == {0: "waiting", 1: "waiting", 2: "waiting", 3: "waiting"}
    flow.finish()
    assert all(s.verdict == "kept" and s.attempts == 1 for s in flow.slots.values())
    assert not [n for n, _ in events if n == "redo"] and sched.n_cues == len(p.cues)
    r = flow.write(tmp_path / "ctx", "session.mcap", "protocol finished")
    assert r["clips_kept"] == 8 and r["clips_redone"] == 0 and r["complete"] and r["status"] == "accepted"
    assert len(load_context(tmp_path / "ctx")) == 8


def test_a_clip_that_disagrees_is_cued_again_in_the_same_session(fakes, tmp_path):
    p, sched, flow, events = _flow()
    Drive(fakes, flow, sched, bad={4}).run()
    flow.finish()
    redos = [f for n, f in events if n == "redo"]
    assert [(f["cue"], f["label"], f["session_cue"]) for f in redos] == [(4, "tx+", 8)]  # the newer clip first
    assert sched.n_cues == 9 and flow.redo_of == {8: 4}
    slot = flow.slots[4]
    assert slot.verdict == "kept" and slot.attempts == 2 and slot.session_cue == 8
    cue_events = [(f["cue"], f["phase"], f["redo_of"]) for n, f in events if n == "cue"]
    assert cue_events[-3:] == [(8, "countdown", 4), (8, "start", 4), (8, "end", 4)]
    r = flow.write(tmp_path / "ctx", "session.mcap", "protocol finished")
    assert (r["clips_kept"], r["clips_redone"], r["clips_rejected"]) == (8, 1, 0)
    m = json.loads((tmp_path / "ctx" / "manifest.json").read_text())
    src = {c["id"]: c["source"] for c in m["clips"]}
    assert src["NEW01-004"]["attempt"] == 1 and src["NEW01-004"]["session_cue"] == 8
    assert src["NEW01-000"]["attempt"] == 0 and not (tmp_path / "ctx" / "redo-protocol.json").exists()


def test_no_time_left_for_a_redo_rejects_the_pair(fakes, tmp_path):
    p, sched, flow, events = _flow(budget_s=p_total() + 2.0)
    Drive(fakes, flow, sched, bad={4}).run()
    flow.finish()
    assert [n for n, _ in events if n == "no_time"] and sched.n_cues == 8
    assert flow.slots[4].verdict == "rejected" and flow.slots[0].verdict == "rejected"
    assert "no time left" in flow.slots[4].reason
    r = flow.write(tmp_path / "ctx", "session.mcap", "protocol finished")
    assert (r["clips_kept"], r["clips_rejected"]) == (6, 2) and len(load_context(tmp_path / "ctx")) == 6
    redo = Protocol.load(tmp_path / "ctx" / "redo-protocol.json")
    assert sorted(c.index for c in redo.cues) == [0, 4]


def p_total() -> float:
    return 1.0 + _protocol().total_s


def test_a_redo_that_still_disagrees_moves_on_to_the_other_clip(fakes, tmp_path):
    p, sched, flow, events = _flow(budget_s=90.0)
    Drive(fakes, flow, sched, bad={0: "tx-", 8: "tz-"}).run()  # the first tx+ is odd, so is the first redo
    flow.finish()
    redos = [(f["cue"], f["session_cue"]) for n, f in events if n == "redo"]
    # cue 4 first (the newer), then cue 0 (the redo still disagreed), then cue 4 again (not the one just redone)
    assert redos == [(4, 8), (0, 9), (4, 10)]
    assert flow.slots[0].verdict == "kept" and flow.slots[4].verdict == "kept" and flow.slots[4].attempts == 3


def test_stopped_mid_cue_keeps_what_passed(fakes, tmp_path):
    p, sched, flow, events = _flow()
    stop = 1.0 + 6 * 2.5 + 1.0  # in the middle of cue 6
    Drive(fakes, flow, sched, stop_at_s=stop).run()
    flow.finish()
    assert [c["session_cue"] for c in flow.cut_short] == [6]
    assert flow.slots[6].verdict == "pending" and flow.slots[7].verdict == "pending"
    assert flow.slots[2].verdict == "waiting"  # its second clip was cut short
    r = flow.write(tmp_path / "ctx", "session.mcap", "stopped")
    assert not r["complete"] and r["clips_kept"] == 4 and r["clips_waiting"] == 2
    assert len(load_context(tmp_path / "ctx")) == 4
    assert sorted(c.index for c in Protocol.load(tmp_path / "ctx" / "redo-protocol.json").cues) == [2, 3, 6, 7]


def test_config_is_checked():
    from cchp.core.errors import DataError

    with pytest.raises(DataError):
        SittingConfig(max_attempts=0)
    with pytest.raises(DataError):
        SittingConfig(budget_s=0)
