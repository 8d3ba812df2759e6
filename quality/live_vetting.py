"""The one-sitting new-user flow of ``cchp context new-user --live``: cue, cut, vet, redo, all in one recording.

The recorder (:func:`collect.recorder.record`) runs the session and writes ONE raw MCAP; this module is
its live consumer (:class:`LiveNewUser`):

- each cue event (``cue_sink``) goes to the cue page and the ``--json`` events; at a cue's ``end`` the
  session is held open (:meth:`collect.cue_display.CueScheduler.hold`) until that clip is judged;
- each frame pair (``on_pair``) is kept; once the capture clock passes a cue's end, its clip is cut from
  the pairs exactly as ``cchp annotate`` cuts one from a recording (:func:`annotate.clip_windows`,
  :func:`annotate.resample_keypoints`, 30 Hz, the cue's commanded twist as labels);
- a worker thread vets the clip at once against the user's clips so far (:func:`quality.vet.vet_user`,
  the filter of ``cchp quality vet``) and gives every performed cue a verdict: ``kept`` (its nearest
  clip of the same motion is close), ``redo`` (vetting names it, or excludes it: hand hardly seen),
  ``waiting`` (no second clip of its motion yet to compare with);
- a clip to redo is cued again at the end of the running schedule (a redo cue, numbered on after the
  protocol's cues), one motion at a time, while the budget lasts; the new clip replaces the old one.

The budget (``SittingConfig.budget_s``, 300 s) counts session time from the command's start: a redo cue is
scheduled only when its rest ends ``tail_s + finish_s`` before the budget runs out. At the end (the
schedule done, ``stop`` set by Ctrl-C, or a camera ended) the context data set is written from the clips
kept (:func:`quality.context.write_context`), clips still to redo are listed in ``redo-protocol.json``,
and :meth:`LiveNewUser.summary` says what happened. Times: int ns capture clock; seconds elsewhere.
"""

from __future__ import annotations

import bisect
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from annotate import ClipConfig, clip_windows, resample_keypoints
from annotate.dataset import Clip
from cchp.core.errors import DataError
from collect import CueEvent
from collect.cue_display import CueScheduler, ScheduledCue
from collect.protocol import CueSpec, Protocol
from quality.context import RATE_HZ, RecordedClip, _to_clip, write_context, write_redo_protocol
from quality.vet import ClipInput, UserVerdict, VetConfig, vet_user

VERDICTS = ("pending", "waiting", "kept", "redo", "rejected")


@dataclass(frozen=True)
class SittingConfig:
    """budget_s: the sitting (s of session time from the command's start); finish_s: kept free at the end
    for the last vetting and writing the context; tail_s: the recorder's tail after the last cue;
    max_attempts: performances of one cue at most (the first and its redos)."""

    budget_s: float = 300.0
    finish_s: float = 3.0
    tail_s: float = 1.0
    max_attempts: int = 3
    vet: VetConfig = field(default_factory=VetConfig)
    clips: ClipConfig = field(default_factory=ClipConfig)

    def __post_init__(self) -> None:
        if not self.budget_s > 0 or self.finish_s < 0 or self.tail_s < 0:
            raise DataError("budget_s must be > 0, finish_s and tail_s >= 0")
        if self.max_attempts < 1:
            raise DataError("max_attempts must be >= 1 (the first performance counts)")


@dataclass
class Slot:
    """One cue of the protocol: its clip in hand (the latest performance), how often it was performed, the
    session cue that gave the clip, its verdict and why, and the redo cue in flight (if any)."""

    cue: CueSpec
    attempts: int = 0
    clip: Clip | None = None
    session_cue: int | None = None
    verdict: str = "pending"
    reason: str = ""
    redo_cue: int | None = None

    def row(self) -> dict:
        return {"cue": self.cue.index, "label": self.cue.label, "attempts": self.attempts,
                "verdict": self.verdict, "reason": self.reason, "session_cue": self.session_cue}


class PairBuffer:
    """Every frame pair's capture time (ns), hand (21, 3) m world frame and confidences (21,), in time order."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.xyz: list[np.ndarray] = []
        self.conf: list[np.ndarray] = []

    def add(self, t_ns: int, xyz: np.ndarray, conf: np.ndarray) -> None:
        self.t.append(int(t_ns))
        self.xyz.append(np.asarray(xyz, np.float32))
        self.conf.append(np.asarray(conf, np.float32))

    def span(self, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs within ``[t0_ns, t1_ns]``: (n,) int64, (n, 21, 3), (n, 21)."""
        a, b = bisect.bisect_left(self.t, t0_ns), bisect.bisect_right(self.t, t1_ns)
        if b <= a:
            return np.zeros(0, np.int64), np.zeros((0, 21, 3), np.float32), np.zeros((0, 21), np.float32)
        return np.asarray(self.t[a:b], np.int64), np.stack(self.xyz[a:b]), np.stack(self.conf[a:b])


class TrackRates:
    """Box and hand tracking rates and the pairing latency over the last ``n`` frame pairs."""

    def __init__(self, n: int = 60) -> None:
        self.n = n
        self.box: list = []
        self.hand: list = []
        self.lat_ms: list = []

    def add(self, box_valid: bool, hand_seen: bool, latency_ms: float) -> None:
        for lst, v in ((self.box, bool(box_valid)), (self.hand, bool(hand_seen)), (self.lat_ms, float(latency_ms))):
            lst.append(v)
            del lst[:-self.n]

    def figures(self) -> dict:
        """box_rate, hand_rate in [0, 1]; latency_ms (median) from a pair's later frame arriving to its hand."""
        if not self.box:
            return {"box_rate": 0.0, "hand_rate": 0.0, "latency_ms": 0.0}
        return {"box_rate": float(np.mean(self.box)), "hand_rate": float(np.mean(self.hand)),
                "latency_ms": float(np.median(self.lat_ms))}


class LiveNewUser:
    """The live consumer of one new-user session (see the module docstring).

    ``schedule`` is the recorder's :class:`CueScheduler` of ``protocol``; ``events(name, fields)`` gets
    every cue, verdict, redo and no-time event (the ``--json`` lines); ``page`` (optional) a
    :class:`quality.cue_page.NewUserPage`; ``started``: ``time.monotonic()`` at the command's start (the
    wall time until the first frame pair counts as session time: the start-up of a real sitting).
    Call :meth:`on_cue` and :meth:`on_pair` from the recorder, then :meth:`finish` once it returned.
    """

    def __init__(self, protocol: Protocol, user: str, schedule: CueScheduler, cfg: SittingConfig = SittingConfig(),
                 events: Callable[[str, dict], None] = lambda name, fields: None, page=None,
                 started: float | None = None) -> None:
        if schedule.protocol is not protocol:
            raise DataError("the schedule must be built from the session's protocol")
        self.protocol, self.user, self.schedule, self.cfg = protocol, user, schedule, cfg
        self.events, self.page = events, page
        self.started = time.monotonic() if started is None else float(started)
        self.slots = {c.index: Slot(c) for c in protocol.cues}
        self.redo_of: dict[int, int] = {}  # session cue index -> protocol cue index
        self.pairs, self.rates = PairBuffer(), TrackRates()
        self.startup_s: float | None = None  # session time before the first pair (the command starting up)
        self._last_pair_wall = self.started
        self._starts: dict[int, int] = {}
        self._to_cut: list[tuple[int, int, int]] = []  # (session cue, start ns, end ns)
        self.cut_short: list[dict] = []
        self.performances: list[dict] = []
        self.verdict: UserVerdict | None = None
        self.vet_s: list[float] = []
        self._next_index = max(c.index for c in protocol.cues) + 1
        self._no_time_said = False
        self._last_redo: dict[str, int] = {}  # motion label -> the protocol cue redone last
        self._lock = threading.Lock()
        self._jobs: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="new-user-vetting", daemon=True)
        self._worker.start()
        self.error: BaseException | None = None

    # --- the session clock ---------------------------------------------------------------------
    def session_s(self, t_ns: int) -> float | None:
        """Session time (s from the command's start) at capture time ``t_ns``; None before the first pair."""
        t0 = self.schedule.t0_ns
        if t0 is None or self.startup_s is None:
            return None
        return self.startup_s + (int(t_ns) - t0) / 1e9

    def time_left(self, t_ns: int) -> float | None:
        s = self.session_s(t_ns)
        return None if s is None else max(self.cfg.budget_s - s, 0.0)

    def _deadline_ns(self) -> int:
        """Latest capture time a redo cue's rest may end at (the budget less the tail and the finish)."""
        assert self.startup_s is not None and self.schedule.t0_ns is not None  # asked once the session runs
        keep = self.cfg.budget_s - self.cfg.tail_s - self.cfg.finish_s - self.startup_s
        return self.schedule.t0_ns + int(round(keep * 1e9))

    # --- recorder side (capture thread) --------------------------------------------------------
    def on_cue(self, ev: ScheduledCue) -> None:
        """A cue event as the recorder writes it."""
        i = ev.cue.index
        if ev.event == "start":
            self._starts[i] = ev.t_ns
        elif ev.event == "end":
            self.schedule.hold()  # released once this clip is judged
            self._to_cut.append((i, self._starts.get(i, ev.t_ns - int(ev.cue.duration_s * 1e9)), ev.t_ns))
        self.events("cue", {"phase": ev.event, "cue": i, "label": ev.cue.label, "redo_of": self.redo_of.get(i),
                            "t_s": self.session_s(ev.t_ns)})
        if self.page is not None:
            self.page.on_event(ev)

    def on_pair(self, pr, writer=None) -> None:
        """A frame pair (:class:`collect.recorder.PairResult`): kept, and the clips whose cue ended are cut."""
        if self.startup_s is None:
            self.startup_s = time.monotonic() - self.started
        self.pairs.add(pr.t_ns, pr.xyz, pr.conf)
        self._last_pair_wall = time.monotonic()
        self.rates.add(pr.box.valid, bool(np.any(pr.conf > 0)), (time.monotonic_ns() - pr.arrival_ns) / 1e6)
        while self._to_cut and self._to_cut[0][2] <= pr.t_ns:
            i, start, end = self._to_cut.pop(0)
            self._jobs.put((i, self._cut(i, start, end)))

    def _cue(self, i: int) -> CueSpec:
        return self.slots[self.redo_of.get(i, i)].cue

    def _cut(self, i: int, start_ns: int, end_ns: int) -> RecordedClip:
        """The clip of session cue ``i`` (as :func:`quality.context._recording_clips` cuts one)."""
        cue = self._cue(i)
        evs = [CueEvent(t, e, i, cue.label, cue.motion.type, cue.duration_s) for t, e in ((start_ns, "start"),
                                                                                      (end_ns, "end"))]
        w = clip_windows(evs, self.cfg.clips)[0]
        pad = int(self.cfg.clips.max_gap_s * 1e9) + 10**8
        t_h, xyz, conf = self.pairs.span(int(w.t_ns[0]) - pad, int(w.t_ns[-1]) + pad)
        if t_h.size == 0:
            x, c = np.full((w.t_ns.size, 21, 3), np.nan, np.float32), np.zeros((w.t_ns.size, 21), np.float32)
        else:
            x, c, _ = resample_keypoints(t_h, xyz, conf, w.t_ns, self.cfg.clips.max_gap_s)
        t = (w.t_ns - w.t_ns[0]) * 1e-9
        src = {"live": True, "session_cue": i, "start_ns": int(start_ns), "end_ns": int(end_ns)}
        return RecordedClip(t, x.astype(np.float32), c.astype(np.float32), None, (w.start_ns - w.t_ns[0]) * 1e-9, src)

    # --- the vetting worker --------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                self._jobs.task_done()
                return
            try:
                self._judge(*job)
            except BaseException as e:  # the recorder goes on; finish() raises it
                self.error = self.error or e
            finally:
                self.schedule.release()
                self._jobs.task_done()

    def wait_judged(self) -> None:
        """Wait until every clip cut so far has its verdict (and its redo cue, if any, is scheduled)."""
        self._jobs.join()

    def _judge(self, i: int, rc: RecordedClip) -> None:
        """Take session cue ``i``'s clip, vet the user's clips so far, give verdicts, cue redos."""
        with self._lock:
            slot = self.slots[self.redo_of.get(i, i)]
            slot.attempts += 1
            slot.clip = _to_clip(self.user, slot.cue, self.protocol, rc, slot.attempts - 1)
            slot.session_cue = i
            if slot.redo_cue == i:
                slot.redo_cue = None
            before = {k: s.verdict for k, s in self.slots.items()}
            self._vet()
            self.performances.append({"session_cue": i, **slot.row()})
            changed = [s for k, s in self.slots.items() if s.verdict != before[k] or k == slot.cue.index]
            for s in changed:
                self.events("verdict", s.row())
            self._redos()
            rows, counts = self.rows(), self.counts()
        if self.page is not None:
            self.page.show_clips([r for r in rows if r["verdict"] != "pending"], counts)

    def _vet(self) -> None:
        have = [s for s in self.slots.values() if s.clip is not None]
        t0 = time.perf_counter()
        clips = [s.clip for s in have]
        v = vet_user(self.user, [ClipInput(c.id, c.label, c.x) for c in clips if c is not None], RATE_HZ,
                     self.cfg.vet)
        self.vet_s.append(time.perf_counter() - t0)
        self.verdict = v
        diag = {c.id: c for c in v.clips}
        for s in have:
            assert s.clip is not None
            s.verdict, s.reason = _clip_verdict(s.clip.id, v, diag.get(s.clip.id), self.cfg.vet)

    def _redos(self) -> None:
        """Cue one redo per motion that has clips to redo and none in flight.

        Which clip of the motion: the fewest tries first; then not the one redone last (when its redo still
        disagrees with the other clip, the other is the suspect); then the newest."""
        busy = {s.cue.label for s in self.slots.values() if s.redo_cue is not None}
        todo = [s for s in self.slots.values() if s.verdict == "redo" and s.attempts < self.cfg.max_attempts]
        for label in sorted({s.cue.label for s in todo} - busy):
            last = self._last_redo.get(label)
            s = min((s for s in todo if s.cue.label == label),
                    key=lambda s: (s.attempts, s.cue.index == last, -(s.session_cue or 0)))
            i = self._next_index
            self.redo_of[i] = s.cue.index  # before the cue is out: its events name what it redoes
            ev = self.schedule.append(CueSpec(i, s.cue.label, s.cue.duration_s, s.cue.rest_s),
                                      deadline_ns=self._deadline_ns())
            if ev is None:
                del self.redo_of[i]
                if not self._no_time_said:
                    self._no_time_said = True
                    self.events("no_time", {"cue": s.cue.index, "label": label,
                                            "time_left_s": self.time_left(self.pairs.t[-1] if self.pairs.t else 0)})
                return
            self._next_index += 1
            self._last_redo[label] = s.cue.index
            s.redo_cue = i
            self.events("redo", {"cue": s.cue.index, "label": label, "session_cue": i, "attempt": s.attempts,
                                 "countdown_s": self.session_s(ev.t_ns), "reason": s.reason})

    # --- views ---------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        return [s.row() for s in self.slots.values()]

    def counts(self) -> dict:
        n = {v: 0 for v in VERDICTS}
        for s in self.slots.values():
            n[s.verdict] += 1
        return {"kept": n["kept"], "to_redo": n["redo"], "waiting": n["waiting"], "to_come": n["pending"],
                "redone": sum(p["session_cue"] in self.redo_of for p in self.performances)}

    # --- the end -------------------------------------------------------------------------------
    def finish(self, timeout_s: float = 30.0) -> None:
        """After the recording: cut and judge the clips whose cue ended, stop the worker; a cue that had
        started but not ended is cut short (listed, not kept); clips still to redo become ``rejected``."""
        for i, start, end in self._to_cut:  # ended, but no frame pair came after the end
            self._jobs.put((i, self._cut(i, start, end)))
        self._to_cut = []
        self._jobs.put(None)
        self._worker.join(timeout_s)
        if self.error is not None:
            raise self.error
        judged = {p["session_cue"] for p in self.performances}
        self.cut_short = [{"session_cue": i, "label": self._cue(i).label, "redo_of": self.redo_of.get(i)}
                          for i in self._starts if i not in judged]
        for s in self.slots.values():
            if s.verdict == "redo":
                s.verdict = "rejected"
                s.reason += " (no redo left)" if s.attempts >= self.cfg.max_attempts else " (no time left to redo it)"

    def write(self, out, recording: str, stop_reason: str) -> dict:
        """Write the context of the kept clips to ``out`` (none when no clip was kept) and return the summary."""
        kept = {k: s.clip for k, s in self.slots.items() if s.verdict == "kept" and s.clip is not None}
        path = None
        verdict = None
        if kept:
            verdict = vet_user(self.user, [ClipInput(c.id, c.label, c.x) for c in kept.values()], RATE_HZ,
                               self.cfg.vet)
            for k, s in self.slots.items():
                if s.verdict in ("waiting", "rejected", "pending"):
                    verdict.messages.append(f"cue {k} ({s.cue.label}) left out: {s.verdict}"
                                            + (f", {s.reason}" if s.reason else ""))
            path = write_context(out, kept, self.protocol, verdict, self.cfg.vet,
                                 (self.session_s(self.pairs.t[-1]) or 0.0) if self.pairs.t else 0.0)
            write_redo_protocol(path, self.protocol,
                                [k for k, s in self.slots.items() if s.verdict in ("waiting", "rejected", "pending")])
        return self.summary(path, recording, stop_reason, verdict)

    def summary(self, context, recording: str, stop_reason: str, verdict: UserVerdict | None) -> dict:
        c = self.counts()
        last = self.pairs.t[-1] if self.pairs.t else None
        total = self.session_s(last) if last is not None else 0.0
        total = total or 0.0
        complete = stop_reason == "protocol finished"
        return {"user": self.user, "context": None if context is None else str(context), "recording": recording,
                "stop_reason": stop_reason, "complete": complete,
                "clips_kept": c["kept"], "clips_redone": c["redone"],
                "clips_rejected": sum(s.verdict == "rejected" for s in self.slots.values()),
                "clips_waiting": c["waiting"], "clips_not_performed": c["to_come"],
                "session_s": total, "total_s": total + time.monotonic() - self._last_pair_wall,
                "startup_s": self.startup_s, "budget_s": self.cfg.budget_s,
                "status": None if verdict is None else verdict.status,
                "p_value": None if verdict is None else verdict.p_value,
                "max_vet_s": max(self.vet_s) if self.vet_s else 0.0, "cut_short": self.cut_short,
                "redo_cues": {str(k): v for k, v in self.redo_of.items()},
                "clips": self.rows(), "performances": self.performances}


def _clip_verdict(cid: str, v: UserVerdict, diag, cfg: VetConfig) -> tuple[str, str]:
    """A clip's verdict and reason from the vetting of the user's clips so far."""
    if cid in v.excluded:
        return "redo", v.excluded[cid]
    if diag is None or not np.isfinite(diag.same_nearest):
        return "waiting", "no second clip of this motion yet to compare with"
    if diag.redo:
        return "redo", (f"far from its other {diag.label} clip ({diag.ratio:.2f} of the median distance to other "
                        f"motions, limit {cfg.redo_ratio:g})")
    return "kept", f"close to its other {diag.label} clip ({diag.ratio:.2f} of the median distance to other motions)"
