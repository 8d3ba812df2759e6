"""A recording session's timeline: cue events and the intended box twist at every frame.

The session follows a :class:`collect.protocol.Protocol`: for each cue a
countdown (``countdown_s``), the cued motion (``duration_s``, the protocol's
minimum-jerk twist) and a rest (``rest_s``). During the rest the box is
brought back: the intended twist is the cue's displacement undone with a
minimum-jerk profile over :data:`RETURN_FRACTION` of the rest. Times are
seconds from the session start (``lead_in_s`` before the first countdown).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.protocol import CueSpec, Protocol, min_jerk_velocity

RETURN_FRACTION = 0.75


@dataclass(frozen=True, eq=False)
class CueWindow:
    """One cue on the session clock: countdown, start and end times (s), frame index range ``[a, b)``
    of the cued motion, the rest's return window (s)."""

    cue: CueSpec
    countdown_s: float
    start_s: float
    end_s: float
    a: int
    b: int
    return_start_s: float
    return_end_s: float


@dataclass(frozen=True, eq=False)
class Timeline:
    """``t`` (n,) s frame times at ``rate_hz``; ``intent`` (n, 6) m/s, rad/s world frame; ``cues``."""

    t: np.ndarray
    intent: np.ndarray
    cues: tuple[CueWindow, ...]
    rate_hz: float
    duration_s: float


def session_timeline(protocol: Protocol, rate_hz: float = 30.0, lead_in_s: float = 1.0,
                     tail_s: float = 1.0) -> Timeline:
    """The frame clock and intended twist of a whole session of ``protocol``."""
    if not rate_hz > 0 or lead_in_s < 0 or tail_s < 0:
        raise DataError("rate_hz must be > 0 and lead-in/tail >= 0 s")
    total = lead_in_s + protocol.total_s + tail_s
    n = int(np.floor(total * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    intent = np.zeros((n, 6))
    windows = []
    clock = lead_in_s
    for cue in protocol.cues:
        start = clock + protocol.countdown_s
        end = start + cue.duration_s
        amp = np.array([protocol.lin_amplitude_m] * 3 + [protocol.ang_amplitude_rad] * 3) * cue.motion.direction()
        intent += min_jerk_velocity((t - start) / cue.duration_s)[:, None] / cue.duration_s * amp
        r0 = end + 0.1 * cue.rest_s
        r1 = r0 + RETURN_FRACTION * cue.rest_s
        if cue.rest_s > 0:
            intent -= min_jerk_velocity((t - r0) / (r1 - r0))[:, None] / (r1 - r0) * amp
        a, b = int(np.ceil(start * rate_hz - 1e-9)), int(np.floor(end * rate_hz + 1e-9)) + 1
        windows.append(CueWindow(cue, clock, start, end, a, min(b, n), r0, r1))
        clock = end + cue.rest_s
    return Timeline(t, intent, tuple(windows), float(rate_hz), float(total))
