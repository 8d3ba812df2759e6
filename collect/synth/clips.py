"""The simulation's truth per cue, handed to annotate (``annotate.truth``), which writes it as a clip data set.

For each cue: ``x`` the recorder's triangulated keypoints (metres, world
frame, NaN where missing or where a camera dropped the frame) and ``conf``
on the frames from the cue's start to its end (the session's 30 Hz frame
clock, frame exposure times), ``y`` the handler's true box twist on the
same frames, ``t`` seconds from the cue start. Labels and types come from
the cue. Clip ids are ``<user>-<index:03d>``.
"""

from __future__ import annotations

import numpy as np

from dataclasses import dataclass, field

from collect.synth.session import Session


@dataclass(frozen=True, eq=False)
class TruthClip:
    """One cue of a simulated session as the generator knows it (no annotation step).

    x: (n, 21, 3) sensed keypoints, metres, world frame (NaN where missing);
    conf: (n, 21) in [0, 1]; y: (n, 6) the handler's true box twist (m/s,
    rad/s, world frame); t: (n,) seconds from the cue start. ``source`` and
    ``extra`` are the manifest fields of the clip data set.
    """

    id: str
    user: str
    label: str
    type: int
    x: np.ndarray
    conf: np.ndarray
    y: np.ndarray
    t: np.ndarray
    source: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


def session_clips(s: Session, recording_hash: str = "") -> list[TruthClip]:
    """The session's truth clips, one per cue, in cue order."""
    xyz = np.where(s.pairs[:, None, None], s.hand3d.xyz, np.nan)
    conf = np.where(s.pairs[:, None], s.hand3d.conf, 0.0)
    out = []
    variants = s.hand.variants
    for i, w in enumerate(s.timeline.cues):
        a, b = w.a, w.b
        t = s.timeline.t[a:b] - s.timeline.t[a]
        own = bool(variants[i].own) if i < len(variants) else True
        out.append(TruthClip(
            id=f"{s.user.id}-{w.cue.index:03d}", user=s.user.id, label=w.cue.label, type=w.cue.motion.type,
            x=xyz[a:b], conf=conf[a:b], y=s.box.twist[a:b], t=t,
            source={"recording": recording_hash, "t0_ns": int(s.clock.exposure_ns[a])},
            extra={"synthetic_own_style": own}))
    return out


def user_facts(s: Session) -> dict:
    """What the manifest says about a simulated user (family, consistency, lags)."""
    u = s.user
    return {"family": u.family, "consistent": bool(u.consistent), "consistency": round(u.consistency, 4),
            "lag": round(u.lag_s, 4), "handler_delay_s": round(s.handler.delay_s, 4), "synthetic": True}
