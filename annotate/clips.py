"""Clip windows cut from the cue events, and their time bases.

A cue ``index`` has a ``start`` and an ``end`` event on ``/cue``. Its clip
spans ``[start - margin_before_s, end + margin_after_s]`` sampled at
``rate_hz`` from the first sample on. A cue without an ``end`` event uses
``start + duration_s`` and is flagged ``no_end_event``; an ``end`` without a
``start`` is flagged ``no_start_event`` and placed ``duration_s`` before its
end. The clip carries the cue's label and type.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from annotate.dataset import RATE_RANGE_HZ
from cchp.core.errors import DataError
from collect.protocol import Motion


#: the most a clip may reach beyond its cue on either side [s]
MAX_MARGIN_S = 10.0


@dataclass(frozen=True)
class ClipConfig:
    """margin_before_s / margin_after_s: seconds kept before the cue start and after its end
    (default 0: a clip is the cue, as in the paper's data and the synthetic clip table);
    rate_hz: the clip rate; max_gap_s: hand gaps bridged by interpolation; max_missing_frac:
    a clip whose frames miss the wrist more often than this is flagged ``hand_missing``."""

    margin_before_s: float = 0.0
    margin_after_s: float = 0.0
    rate_hz: float = 30.0
    max_gap_s: float = 0.2
    max_missing_frac: float = 0.1

    def __post_init__(self) -> None:
        for name, v in (("--margin-before", self.margin_before_s), ("--margin-after", self.margin_after_s)):
            if not 0 <= v <= MAX_MARGIN_S:
                raise DataError(f"{name} must be within 0..{MAX_MARGIN_S:g} s (a cue lasts seconds), got {v:g}")
        if not RATE_RANGE_HZ[0] <= self.rate_hz <= RATE_RANGE_HZ[1]:
            raise DataError(f"clip rate must be within {RATE_RANGE_HZ[0]:g}..{RATE_RANGE_HZ[1]:g} Hz, "
                            f"got {self.rate_hz}")
        if not self.max_gap_s > 0 or not 0 <= self.max_missing_frac <= 1:
            raise DataError("need max_gap_s > 0 and 0 <= max_missing_frac <= 1")
        if self.max_gap_s > MAX_MARGIN_S:
            raise DataError(f"--max-gap must be at most {MAX_MARGIN_S:g} s, got {self.max_gap_s:g}")


@dataclass(frozen=True)
class ClipWindow:
    """One cue's clip: ``start_ns``/``end_ns`` the cue events, ``t_ns`` (n,) int64 the clip's
    sample times (margins included), ``flags`` what was odd about its cue events."""

    index: int
    label: str
    type: int
    start_ns: int
    end_ns: int
    t_ns: np.ndarray
    flags: tuple[str, ...] = ()


def clip_windows(cues: Sequence, config: ClipConfig = ClipConfig()) -> list[ClipWindow]:
    """Windows for every cue index in ``cues`` (``CueEvent``-like: ``t_ns, event, index,
    label, type, duration_s``), in index order. DataError when there are no start/end events."""
    starts: dict[int, int] = {}
    ends: dict[int, int] = {}
    info: dict[int, Any] = {}
    for c in cues:
        if c.event == "start":
            starts.setdefault(c.index, c.t_ns)
        elif c.event == "end":
            ends.setdefault(c.index, c.t_ns)
        else:
            continue
        info.setdefault(c.index, c)
    if not info:
        raise DataError("the recording has no cue start/end events on /cue: clips are cut from the cues; "
                        "record with the cue display running (cchp collect record --protocol ...)")
    out = []
    step = 1e9 / config.rate_hz
    for index in sorted(info):
        c = info[index]
        Motion.parse(c.label)
        flags = []
        dur_ns = int(round(c.duration_s * 1e9))
        if index not in ends:
            flags.append("no_end_event")
        if index not in starts:
            flags.append("no_start_event")
        start = starts.get(index, ends.get(index, 0) - dur_ns)
        end = ends.get(index, start + dur_ns)
        if end <= start:
            raise DataError(f"cue {index}: end event at {end} ns is not after its start at {start} ns")
        t0 = start - int(round(config.margin_before_s * 1e9))
        t1 = end + int(round(config.margin_after_s * 1e9))
        n = int(np.floor((t1 - t0) / step)) + 1
        t_ns = t0 + np.round(np.arange(n) * step).astype(np.int64)
        out.append(ClipWindow(index, c.label, int(c.type), int(start), int(end), t_ns, tuple(flags)))
    return out
