"""One live new-user sitting wired together: rig -> recorder (one MCAP) -> :class:`LiveNewUser` -> cue page,
status line, ``--json`` events, the context data set and ``summary.json``.

:func:`run_sitting` is what ``cchp context new-user --live`` runs, with cameras or with the simulated rig
(:func:`collect.synth.live_rig.simulated_rig`, whose user is told every cue event). Output:
``out/`` the context data set (manifest.json, clips/, vetting.json, protocol.json, redo-protocol.json when
clips are still to redo), ``out/summary.json``, and the raw session MCAP (``out/session.mcap`` unless
given), written once by the recorder and never rewritten.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from cchp.core.errors import DataError
from cchp.core.files import atomic_write_json
from collect import CueScheduler, RecorderConfig, record
from collect.protocol import Protocol
from quality.cue_page import NewUserPage, clock_text
from quality.live_vetting import LiveNewUser, SittingConfig

SESSION_MCAP = "session.mcap"
SUMMARY = "summary.json"


def check_live_out(out: Path, recording: Path) -> None:
    """DataError (one line) when ``out`` is a folder with anything in it or ``recording`` exists: a live
    sitting writes a new context and a new raw session, never over an earlier one."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DataError(f"{out} exists and is not an empty folder; a live session writes a new context "
                        f"folder (choose another -o)")
    if recording.exists():
        raise DataError(f"{recording} exists; a session recording is never overwritten (choose another)")


@dataclass
class LiveStatus:
    """One status tick of the sitting: the recorder's figures (capture time s, fps and frames per camera,
    pairs, dropped frames, health totals by ``source.kind``), the box and hand tracking rates in [0, 1] and
    the median latency (ms) over the last pairs, the cue, the clip counts and the time left (s, None before
    the first pair). :meth:`line` is the terminal status line; the fields are the ``status`` event."""

    elapsed_s: float
    fps: dict
    frames: dict
    pairs: int
    drops: int
    box_rate: float
    hand_rate: float
    latency_ms: float
    time_left_s: float | None
    cue: str
    kept: int
    to_redo: int
    waiting: int
    to_come: int
    redone: int
    health: dict

    @classmethod
    def of(cls, st, flow: LiveNewUser) -> "LiveStatus":
        left = flow.time_left(flow.pairs.t[-1]) if flow.pairs.t else None
        return cls(st.elapsed_s, dict(st.fps), dict(st.frames), st.pairs, st.drops, **flow.rates.figures(),
                   time_left_s=left, cue=st.cue, **flow.counts(), health=dict(getattr(st, "health", {}) or {}))

    def line(self) -> str:
        fps = " ".join(f"{k} {v:4.1f}fps" for k, v in self.fps.items())
        left = clock_text(self.time_left_s) if self.time_left_s is not None else "-"
        return (f"{self.elapsed_s:6.1f}s {fps} drops {self.drops} box {100 * self.box_rate:3.0f}% "
                f"hand {100 * self.hand_rate:3.0f}% lat {self.latency_ms:3.0f}ms | {self.cue} | kept {self.kept} "
                f"redo {self.to_redo} waiting {self.waiting} | left {left}")


def run_sitting(rig, protocol: Protocol, user: str, out: Path, recording: Path, recorder: RecorderConfig,
                cfg: SittingConfig = SittingConfig(), events: Callable[[str, dict], None] = lambda n, f: None,
                status: Callable[[object], None] | None = None, stop: threading.Event | None = None,
                page: tuple[str, int] | None = None, started: float | None = None, speed: float = 1.0,
                log: Callable[[str], None] = lambda s: None, tap=None) -> dict:
    """Run one sitting on ``rig`` (a :class:`collect.cli_rig.Rig`, or a simulated one whose ``user`` is told
    the cues) into ``out`` and ``recording``; ``page``: (host, port) of the cue page, None for none;
    ``status(LiveStatus)`` every status tick;
    ``events(name, fields)`` every cue, verdict and redo; ``stop``: set to end the sitting early (Ctrl-C);
    ``started``: ``time.monotonic()`` at the command's start (the budget counts from it); ``speed``: the
    capture clock against wall time (reported in the summary); ``tap``: a live view of every message recorded
    (:class:`collect.foxglove_live.FoxgloveTap`). Returns the summary (also written to
    ``out/summary.json``)."""
    started = time.monotonic() if started is None else started
    check_live_out(out, recording)
    out.mkdir(parents=True, exist_ok=True)
    recording.parent.mkdir(parents=True, exist_ok=True)
    schedule = CueScheduler(protocol, recorder.lead_in_s)
    cfg = replace(cfg, tail_s=recorder.tail_s)
    flow = LiveNewUser(protocol, user, schedule, cfg, events, None, started)
    sim_user = getattr(rig, "user", None)

    def cue_sink(ev) -> None:
        if sim_user is not None:
            sim_user.on_cue(ev)  # the simulated user sees the cue as a person sees the page
        flow.on_cue(ev)

    def on_status(st) -> None:
        if status is not None:
            status(LiveStatus.of(st, flow))

    def go(display) -> dict:
        flow.page = display
        summary = record(recording, rig.sources, rig.calibration, rig.box_model, rig.detector, protocol, recorder,
                         status=on_status, cue_sink=cue_sink, stop=stop,
                         clock=display.update if display is not None else None, on_pair=flow.on_pair,
                         schedule=schedule, tap=tap)
        flow.finish()
        if summary.stop_reason != "protocol finished":
            log(f"session ended early ({summary.stop_reason}): the context holds the clips that passed so far")
        result = flow.write(out, str(recording), summary.stop_reason)
        result |= {"pairs": summary.pairs, "frames": summary.frames, "health": summary.health,
                   "hand_seen_fraction": summary.hand_seen_fraction, "recording_id": summary.recording_id,
                   "wall_s": time.monotonic() - started, "speed": speed}
        atomic_write_json(out / SUMMARY, result)
        if display is not None:
            display.show_end(f"{result['clips_kept']} clips kept -> `{out}`" if result["context"] else
                             "no clip passed: no context written")
        return result

    if page is None:
        return go(None)
    with NewUserPage(protocol, page[0], page[1], redo_of=flow.redo_of.get, n_cues=lambda: schedule.n_cues,
                     time_left=flow.time_left) as display:
        log(f"cue page: {display.url}")
        return go(display)


def no_context(result: dict, out: Path) -> None:
    """DataError (after the summary was written) when the sitting kept no clip."""
    if not result["context"]:
        raise DataError(f"no clip passed vetting ({result['stop_reason']}): no context written; the session is "
                        f"kept in {result['recording']} and what happened in {out / SUMMARY}")
