"""The cue schedule and the cue display (a viser web page, 127.0.0.1 by default).

Schedule (seconds after the session start, the same clock as the synthetic
sessions of :mod:`collect.synth.motions`): after ``lead_in_s``, each cue has
a ``countdown`` event, its ``start`` ``countdown_s`` later, its ``end``
``duration_s`` after the start, then ``rest_s`` of rest before the next
countdown. The recorder writes each event as a ``cchp.Cue`` message when the
capture clock passes it and hands it to the display. A :class:`CueScheduler`
holds these events while a recording runs; cues appended to it are cued
after the last one (the redo cues of ``cchp context new-user --live``).

The display shows a box that performs the cued motion (the protocol's
minimum-jerk profile) during the countdown as a preview and then live, the
label, the countdown and the progress through the protocol.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.protocol import CueSpec, Protocol
from collect.viser_camera import frame_view

if TYPE_CHECKING:
    import viser


@dataclass(frozen=True)
class ScheduledCue:
    """A cue event at ``t_ns`` (capture clock): ``event`` is countdown, start or end of ``cue``."""

    t_ns: int
    event: str
    cue: CueSpec


def cue_schedule(protocol: Protocol, t0_ns: int, lead_in_s: float = 1.0) -> list[ScheduledCue]:
    """All cue events of ``protocol`` for a session starting at ``t0_ns``, in time order."""
    if lead_in_s < 0:
        raise DataError("lead_in_s must be >= 0")
    out = []
    clock = lead_in_s
    for cue in protocol.cues:
        start = clock + protocol.countdown_s
        end = start + cue.duration_s
        for t, ev in ((clock, "countdown"), (start, "start"), (end, "end")):
            out.append(ScheduledCue(int(t0_ns + round(t * 1e9)), ev, cue))
        clock = end + cue.rest_s
    return out


class CueScheduler:
    """The cue events of one running recording (thread-safe): the protocol's from the first frame pair on,
    then the cues :meth:`append`-ed while it runs, each after the rest of the one before.

    The recorder calls :meth:`start` at its first pair, :meth:`due` at every pair and :meth:`finished` to
    know whether the session is over; another thread may :meth:`append` cues and :meth:`hold` the end
    (a cue still being judged may need a redo). Times are capture-clock nanoseconds.
    """

    def __init__(self, protocol: Protocol, lead_in_s: float = 1.0) -> None:
        if lead_in_s < 0:
            raise DataError("lead_in_s must be >= 0")
        self.protocol, self.lead_in_s = protocol, float(lead_in_s)
        self._lock = threading.Lock()
        self._events: list[ScheduledCue] = []
        self._appended: list[CueSpec] = []
        self._t0_ns: int | None = None
        self._end_ns = 0
        self._now_ns = 0
        self._holds = 0

    @property
    def t0_ns(self) -> int | None:
        """The session start (the first pair's capture time), None before it."""
        return self._t0_ns

    @property
    def n_cues(self) -> int:
        """Cues of the session so far: the protocol's and the appended ones."""
        return len(self.protocol.cues) + len(self._appended)

    @property
    def end_ns(self) -> int | None:
        """When the rest of the last scheduled cue ends (None before :meth:`start`)."""
        return None if self._t0_ns is None else self._end_ns

    def start(self, t0_ns: int) -> None:
        """Schedule the protocol from ``t0_ns`` (the first call counts; later calls do nothing)."""
        with self._lock:
            if self._t0_ns is not None:
                return
            self._t0_ns = self._now_ns = int(t0_ns)
            self._events = cue_schedule(self.protocol, self._t0_ns, self.lead_in_s)
            self._end_ns = self._t0_ns + int(round((self.lead_in_s + self.protocol.total_s) * 1e9))

    def append(self, cue: CueSpec, deadline_ns: int | None = None) -> ScheduledCue | None:
        """Cue ``cue`` after the last scheduled one (or at once when the schedule has run out); returns its
        countdown event, or None (nothing scheduled) when its rest would end after ``deadline_ns``."""
        with self._lock:
            if self._t0_ns is None:
                raise DataError("the session has not started: cues are appended once the first frame pair came")
            clock = max(self._end_ns, self._now_ns)
            start = clock + int(round(self.protocol.countdown_s * 1e9))
            end = start + int(round(cue.duration_s * 1e9))
            stop = end + int(round(cue.rest_s * 1e9))
            if deadline_ns is not None and stop > deadline_ns:
                return None
            evs = [ScheduledCue(clock, "countdown", cue), ScheduledCue(start, "start", cue), ScheduledCue(end, "end", cue)]
            self._events.extend(evs)
            self._appended.append(cue)
            self._end_ns = stop
            return evs[0]

    def due(self, t_ns: int) -> list[ScheduledCue]:
        """The events at or before ``t_ns`` not handed out yet, in time order."""
        with self._lock:
            self._now_ns = max(self._now_ns, int(t_ns))
            k = 0
            while k < len(self._events) and self._events[k].t_ns <= t_ns:
                k += 1
            out, self._events = self._events[:k], self._events[k:]
            return out

    def hold(self) -> None:
        """Keep the session open (until as many :meth:`release` calls) even when no cue is left."""
        with self._lock:
            self._holds += 1

    def release(self) -> None:
        with self._lock:
            self._holds = max(0, self._holds - 1)

    def finished(self, t_ns: int, tail_s: float = 0.0) -> bool:
        """True once every event is out, nothing holds the session and ``t_ns`` is ``tail_s`` past the end."""
        with self._lock:
            if self._t0_ns is None or self._events or self._holds:
                return False
            return t_ns - self._end_ns >= tail_s * 1e9


def cue_displacement(protocol: Protocol, cue: CueSpec, t_s: float) -> np.ndarray:
    """(6,) displacement (m, rad) of the cued motion ``t_s`` seconds after its start (min-jerk position)."""
    s = float(np.clip(t_s / cue.duration_s, 0.0, 1.0))
    frac = 10 * s**3 - 15 * s**4 + 6 * s**5
    amp = np.array([protocol.lin_amplitude_m] * 3 + [protocol.ang_amplitude_rad] * 3)
    return frac * amp * cue.motion.direction()


class CueDisplay:
    """A viser page showing the next motion on an animated box, with a countdown (context manager).

    ``update(t_ns)`` animates at the capture clock; ``on_event(ScheduledCue)`` switches cues.
    """

    def __init__(self, protocol: Protocol, host: str = "127.0.0.1", port: int = 8090) -> None:
        self.protocol, self.host, self.port = protocol, host, int(port)
        self._server: viser.ViserServer | None = None
        self._current: ScheduledCue | None = None
        self._last_update_ns = -(10**18)
        self.min_interval_ns = 40_000_000  # animate at 25 Hz at most

    def __enter__(self) -> "CueDisplay":
        import contextlib
        import sys

        import viser

        try:
            with contextlib.redirect_stdout(sys.stderr):  # viser's banner: stdout is for results (--json lines)
                self._server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        except OSError as e:
            raise DataError(f"cannot start the cue display on {self.host}:{self.port}: {e.strerror}") from e
        s = self._server
        assert s is not None
        s.scene.add_grid("/grid", width=1.0, height=1.0, cell_size=0.1)
        self._box = s.scene.add_box("/box", dimensions=(0.12, 0.12, 0.12), color=(230, 150, 40))
        self._label = s.gui.add_markdown("**waiting for the first cue**")
        self._count = s.gui.add_markdown("")
        self._progress = s.gui.add_progress_bar(0.0)
        self._frame()
        return self

    def _frame(self) -> None:
        """Point the page's camera at the box and the reach of its cued motion (on load and at every cue)."""
        reach = 0.06 + float(self.protocol.lin_amplitude_m)
        frame_view(self._server, np.array([[-reach, -reach, -reach], [reach, reach, reach]]))

    def __exit__(self, *exc) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def on_event(self, ev: ScheduledCue) -> None:
        self._current = ev
        self._last_update_ns = -(10**18)
        if self._server is None:
            return
        self._label.content = self.cue_text(ev)
        self._progress.value = 100.0 * self.done_fraction(ev)  # type: ignore[misc]  # viser's setter
        if ev.event == "countdown":
            self._frame()

    def cue_text(self, ev: ScheduledCue) -> str:
        """The page's heading (markdown) for cue event ``ev``."""
        title = {"countdown": "next", "start": "NOW", "end": "rest"}[ev.event]
        return f"## {title}: `{ev.cue.label}`  (type {ev.cue.motion.type}, {ev.cue.duration_s:.0f} s)"

    def done_fraction(self, ev: ScheduledCue) -> float:
        """Share of the protocol's cues done at event ``ev``, in [0, 1] (the progress bar)."""
        return min((ev.cue.index + (ev.event == "end")) / len(self.protocol.cues), 1.0)

    def update(self, t_ns: int) -> None:
        """Animate the box and the countdown for capture time ``t_ns``."""
        ev = self._current
        if self._server is None or ev is None or 0 <= t_ns - self._last_update_ns < self.min_interval_ns:
            return
        self._last_update_ns = t_ns
        from cchp.core.so3 import exp_map, from_matrix

        dt = (t_ns - ev.t_ns) / 1e9
        if ev.event == "countdown":
            remaining = self.protocol.countdown_s - dt
            self._count.content = f"# {max(remaining, 0.0):.1f}"
            d = cue_displacement(self.protocol, ev.cue, (dt / max(self.protocol.countdown_s, 1e-3)) * ev.cue.duration_s)
        elif ev.event == "start":
            self._count.content = f"# go ({max(ev.cue.duration_s - dt, 0.0):.1f} s)"
            d = cue_displacement(self.protocol, ev.cue, dt)
        else:
            self._count.content = "# rest"
            d = np.zeros(6)
        q = from_matrix(exp_map(d[3:]))
        self._box.position = tuple(d[:3] + np.array([0.0, 0.0, 0.1]))
        self._box.wxyz = (q[3], q[0], q[1], q[2])
