"""The synthetic generator's truth as a clip data set (collect hands its truth over; annotate owns the format).

:func:`write_truth_dataset` turns a ``collect.synth.generate`` result made
with ``keep_truth=True`` into a clip data set: ``x`` the recorder's sensed
keypoints (metres, world frame, NaN where missing), ``y`` the handler's true
box twist (m/s, rad/s, world frame), one clip per cue. The manifest records
the generator version, seed and recordings folder under ``synthetic``.
"""

from __future__ import annotations

from pathlib import Path

from annotate.dataset import Clip, write_dataset
from cchp.core.errors import DataError
from collect.synth import GENERATOR_VERSION, GenerateResult

__all__ = ["write_truth_dataset"]


def write_truth_dataset(result: GenerateResult, out: str | Path) -> Path:
    """Write ``result.truth`` as a clip data set at ``out``; returns its folder."""
    if not result.truth:
        raise DataError("the generator kept no truth clips: run it with keep_truth=True")
    clips = [Clip(id=c.id, user=c.user, label=c.label, type=c.type, x=c.x, conf=c.conf, y=c.y, t=c.t,
                  source=dict(c.source), extra=dict(c.extra)) for c in result.truth]
    facts = {u["user"]: {k: v for k, v in u.items() if k != "user"} for u in result.users}
    recordings = str(result.recordings[0].parent) if result.recordings else ""
    return write_dataset(out, clips, facts, rate_hz=result.config.sensing.fps,
                         extra={"synthetic": {"generator_version": GENERATOR_VERSION, "seed": result.config.seed,
                                              "recordings": recordings}})
