"""The vetting report: a terminal table and a self-contained HTML page with embedded PNG figures.

Figures (matplotlib, Agg backend): the per-user one-sided p-values against
alpha; per-user distributions of same-label and different-label DTW
distances; for each user not accepted, the per-motion ratio of same-label to
different-label distance with the motions that hold clips to redo marked.
Every user's clips to redo are listed in a table with their nearest clip.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

import numpy as np

from cchp.core.files import atomic_write_bytes
from quality.vet import UserVerdict
from quality.vetting import VettingReport

_COLOURS = {"accepted": "#2b8a3e", "rejected": "#c92a2a", "error": "#868e96"}


def _p_text(v: UserVerdict) -> str:
    if math.isnan(v.p_value):
        return "-"
    if v.p_value == 0.0 and math.isfinite(v.log10_p):
        return f"1e{v.log10_p:.0f}"
    return f"{v.p_value:.2e}"


def format_table(report: VettingReport) -> str:
    """A fixed-width terminal table, one row per user, then the users' messages."""
    head = ("user", "verdict", "p (same<diff)", "same mean", "diff mean", "pairs s/d", "redo")
    rows = [head]
    for u, v in report.verdicts.items():
        mean = (lambda x: "-" if math.isnan(x) else f"{x:.3f}")
        rows.append((u, v.status, _p_text(v), mean(v.same_mean), mean(v.diff_mean), f"{v.n_same}/{v.n_diff}",
                     str(len(v.redo))))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    acc, rej, err = (len(report.users_with(s)) for s in ("accepted", "rejected", "error"))
    lines.append(f"\n{acc} accepted, {rej} rejected, {err} with errors at alpha = {report.config.alpha:g} "
                 f"({report.elapsed_s:.1f} s)")
    for u, v in report.verdicts.items():
        for m in v.messages:
            lines.append(f"  {u}: {m}")
        per_motion = [f"{m.label}: {', '.join(m.redo)}" for m in v.motions if m.redo]
        if per_motion and v.status != "accepted":
            lines.append(f"  {u}: redo  " + "; ".join(per_motion))
    return "\n".join(lines)


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _pvalue_figure(report: VettingReport) -> str:
    import matplotlib.pyplot as plt

    users = list(report.verdicts)
    vals = [-v.log10_p if math.isfinite(v.log10_p) else 0.0 for v in report.verdicts.values()]
    fig, ax = plt.subplots(figsize=(max(4, 0.45 * len(users)), 3))
    ax.bar(users, vals, color=[_COLOURS[v.status] for v in report.verdicts.values()])
    ax.axhline(-math.log10(report.config.alpha), color="k", ls="--", lw=1, label=f"alpha = {report.config.alpha:g}")
    ax.set_yscale("symlog", linthresh=10)
    ax.set_ylabel("-log10 p (same < different)")
    ax.tick_params(axis="x", rotation=90)
    ax.legend(loc="upper right")
    return _png(fig)


def _distance_figure(report: VettingReport) -> str | None:
    import matplotlib.pyplot as plt

    vetted = [v for v in report.verdicts.values() if v.distances is not None]
    if not vetted:
        return None
    cols = min(5, len(vetted))
    rows = math.ceil(len(vetted) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.4 * rows), squeeze=False, layout="constrained")
    for ax in axes.ravel()[len(vetted):]:
        ax.axis("off")
    for ax, v in zip(axes.ravel(), vetted):
        lab = np.asarray(v.labels)
        iu = np.triu_indices(len(lab), 1)
        assert v.distances is not None  # a vetted user's
        d, same = v.distances[iu], (lab[:, None] == lab[None, :])[iu]
        bins = np.linspace(0, float(d.max()) or 1.0, 30)
        ax.hist(d[~same], bins=bins, density=True, alpha=0.6, color="#868e96", label="different")
        ax.hist(d[same], bins=bins, density=True, alpha=0.7, color=_COLOURS[v.status], label="same")
        ax.set_title(f"{v.user} ({v.status})", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.supxlabel("DTW distance")
    return _png(fig)


def _motion_figure(v: UserVerdict, redo_ratio: float) -> str:
    import matplotlib.pyplot as plt

    ms = [m for m in v.motions if math.isfinite(m.ratio)]
    fig, ax = plt.subplots(figsize=(max(4, 0.22 * len(ms)), 2.4))
    ax.bar([m.label for m in ms], [m.ratio for m in ms],
           color=["#c92a2a" if m.redo else "#4dabf7" for m in ms])
    ax.axhline(redo_ratio, color="k", ls=":", lw=1)
    ax.set_ylabel("same / median different", fontsize=8)
    ax.set_title(f"{v.user}: per-motion distance ratio (red: has clips to redo)", fontsize=9)
    ax.tick_params(axis="x", rotation=90, labelsize=6)
    return _png(fig)


def _user_section(v: UserVerdict, redo_ratio: float) -> str:
    e = html.escape
    parts = [f"<h3 id='{e(v.user)}'>{e(v.user)}: <span style='color:{_COLOURS[v.status]}'>{v.status}</span>, "
             f"p = {_p_text(v)}</h3>"]
    if v.messages:
        parts.append("<ul>" + "".join(f"<li>{e(m)}</li>" for m in v.messages) + "</ul>")
    if v.motions and v.status != "accepted":
        parts.append(f"<img src='data:image/png;base64,{_motion_figure(v, redo_ratio)}'>")
    redo = [c for c in v.clips if c.redo]
    if redo:
        parts.append("<table><tr><th>clip</th><th>motion</th><th>nearest same-motion distance</th>"
                     "<th>ratio</th><th>nearest clip</th></tr>" + "".join(
                         f"<tr><td>{e(c.id)}</td><td>{e(c.label)}</td><td>{c.same_nearest:.3f}</td>"
                         f"<td>{c.ratio:.2f}</td><td>{e(c.nearest_id)} ({e(c.nearest_label)})</td></tr>"
                         for c in redo) + "</table>")
    return "\n".join(parts)


def write_html(report: VettingReport, path: str | Path) -> Path:
    """Write the self-contained report page to ``path`` (atomic); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    path = Path(path)
    cfg = report.config
    figs = [f for f in (_pvalue_figure(report), _distance_figure(report)) if f]
    table = html.escape(format_table(report))
    body = [f"<h1>Consistency vetting: {html.escape(report.dataset)}</h1>",
            f"<p>One-sided Welch t-test per user: are same-motion DTW distances smaller than different-motion "
            f"ones? Accept at p &lt; {cfg.alpha:g}. Features: keypoints {list(cfg.features.keypoints)}, origin "
            f"{cfg.features.origin}, velocity {cfg.features.velocity}; window {cfg.window}; NaN frames: "
            f"{cfg.nan_policy}.</p>", f"<pre>{table}</pre>",
            *(f"<img src='data:image/png;base64,{f}'>" for f in figs), "<h2>Per user</h2>",
            *(_user_section(v, cfg.redo_ratio) for v in report.verdicts.values())]
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>cchp vetting</title><style>"
            "body{font-family:sans-serif;max-width:1200px;margin:auto}td,th{padding:2px 8px;text-align:left}"
            "img{max-width:100%}</style></head><body>" + "\n".join(body) + "</body></html>")
    atomic_write_bytes(path, page.encode())
    return path
