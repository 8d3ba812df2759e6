"""Clips straight from a simulated session (no annotation step), in the clip data set format.

For each cue: ``x`` the recorder's triangulated keypoints (metres, world
frame, NaN where missing or where a camera dropped the frame) and ``conf``
on the frames from the cue's start to its end (the session's 30 Hz frame
clock, frame exposure times), ``y`` the handler's true box twist on the
same frames, ``t`` seconds from the cue start. Labels and types come from
the cue. Clip ids are ``<user>-<index:03d>``.
"""

from __future__ import annotations

import numpy as np

from annotate.dataset import Clip
from collect.synth.session import Session


def session_clips(s: Session, recording_hash: str = "") -> list[Clip]:
    """The session's clips, one per cue, in cue order."""
    xyz = np.where(s.pairs[:, None, None], s.hand3d.xyz, np.nan)
    conf = np.where(s.pairs[:, None], s.hand3d.conf, 0.0)
    out = []
    variants = s.hand.variants
    for i, w in enumerate(s.timeline.cues):
        a, b = w.a, w.b
        t = s.timeline.t[a:b] - s.timeline.t[a]
        own = bool(variants[i].own) if i < len(variants) else True
        out.append(Clip(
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
