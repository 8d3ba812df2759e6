"""Does the box model fit the markers the cameras see? Per-frame box quality, summed over a recording.

Per frame pair the tracker (:func:`collect.box.estimate_box_pose`) reports the
marker observations (markers x cameras) its pose rests on (``n_markers``), the
ones it rejected as outliers (``n_markers_rejected``; recordings written before
that field only carry the flag ``outlier_markers_rejected``) and the RMS corner
residual of the inliers (pixels). A model whose face ids or marker turns differ
from the real cube explains the observations of one face but not the others
seen with it, so it rejects markers in most frames that see two or more
distinct markers, while its residual stays small (each marker alone fits).

Verdict (:meth:`BoxFit.summary`): the model **does not fit** when more than
:data:`MAX_REJECTING_SHARE` of the tracked frames with at least two marker
observations rejected one or more of them; it is not judged (``fits`` None)
on fewer than :data:`MIN_FRAMES` such frames. A wrong layout that happens to
be a symmetry of the cube (every face consistent with another pose) cannot be
seen this way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

#: share of checked frames that may reject markers before the model is said not to fit
MAX_REJECTING_SHARE = 0.5
#: checked frames needed before a verdict
MIN_FRAMES = 5
MISFIT = "box model does not fit the markers seen"


@dataclass
class BoxFit:
    """Accumulates per-frame box quality (call :meth:`add` per frame pair, then :meth:`summary`)."""

    frames: int = 0
    tracked: int = 0
    checked: int = 0
    rejecting: int = 0
    seen: int = 0
    rejected: int = 0
    counts_known: bool = True
    residuals: list[float] = field(default_factory=list)

    def add(self, valid: bool, n_markers: int, n_rejected: int | None, flags: Sequence[str],
            reproj_px: float | None) -> None:
        """One frame pair: ``n_markers`` inlier and ``n_rejected`` outlier observations (None: unknown, then
        the ``outlier_markers_rejected`` flag tells), ``reproj_px`` RMS inlier residual (px, None = unknown)."""
        self.frames += 1
        if not valid:
            return
        self.tracked += 1
        flagged = "outlier_markers_rejected" in flags
        if n_rejected is None:
            self.counts_known = False
            rejects, observed = flagged, int(n_markers) + int(flagged)
        else:
            rejects, observed = n_rejected > 0, int(n_markers) + int(n_rejected)
            self.seen += observed
            self.rejected += int(n_rejected)
        if observed >= 2:
            self.checked += 1
            self.rejecting += int(rejects)
        if reproj_px is not None and math.isfinite(reproj_px):
            self.residuals.append(float(reproj_px))

    def summary(self) -> dict[str, Any]:
        """JSON-able numbers and the verdict (``fits``: True, False or None = too few frames to tell)."""
        share = self.rejecting / self.checked if self.checked else None
        fits = None if self.checked < MIN_FRAMES or share is None else share <= MAX_REJECTING_SHARE
        known = self.counts_known and self.tracked > 0
        res = sorted(self.residuals)
        out: dict[str, Any] = {"frames": self.frames, "tracked": self.tracked, "checked_frames": self.checked,
               "rejecting_frames": self.rejecting, "rejecting_share": share,
               "markers_seen": self.seen if known else None, "markers_rejected": self.rejected if known else None,
               "markers_rejected_share": self.rejected / self.seen if known and self.seen else None,
               "residual_median_px": res[len(res) // 2] if res else None, "residual_max_px": res[-1] if res else None,
               "fits": fits}
        out["verdict"] = verdict(out)
        return out


def verdict(s: dict[str, Any]) -> str:
    """One line for people from :meth:`BoxFit.summary`'s numbers."""
    if s["fits"] is None:
        return f"box fit not judged ({s['checked_frames']} tracked frames saw two or more markers)"
    counts = f"{s['rejecting_frames']} of {s['checked_frames']} tracked frames with two or more markers rejected some"
    if s["markers_rejected_share"] is not None:
        counts += f" ({100 * s['markers_rejected_share']:.0f}% of {s['markers_seen']} marker observations)"
    if s["residual_median_px"] is not None:
        counts += f", median residual {s['residual_median_px']:.2f} px"
    if s["fits"]:
        return f"box model fits the markers seen: {counts}"
    return (f"{MISFIT}: {counts}; check the face ids and marker turns of the box model against the cube "
            f"(cchp collect box --ids ... --marker-rotation ...)")
