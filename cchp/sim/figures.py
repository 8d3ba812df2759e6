"""Validation figures (matplotlib, Agg backend): error distribution and the worst clip's replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cchp.sim.validate import ValidationResult


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def error_distribution(res: ValidationResult, path: Path) -> Path:
    """Histogram of per-clip cumulative rotation errors (deg) after the window, arm and model alone,
    with the top-fraction threshold marked."""
    plt = _plt()
    arm = np.array([r["cum_rot_err_deg"] for r in res.clips])
    model = np.array([r["model_cum_rot_err_deg"] for r in res.clips])
    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=120)  # 900 px wide: readable at its natural size
    bins = np.linspace(0, max(1.0, float(max(arm.max(), model.max()))) * 1.05, 30)
    ax.hist(model, bins=bins, alpha=0.6, label="model twists integrated")
    ax.hist(arm, bins=bins, alpha=0.6, label="achieved by the simulated Gen3")
    thr = res.summary["top_cum_rot_err_deg"]["threshold"]
    if thr is not None:
        top = 100 * res.summary["top_fraction"]
        ax.axvline(thr, color="k", ls="--", lw=1, label=f"top {top:.0f}% from {thr:.1f} deg")
    ax.set_xlabel(f"cumulative rotation error after {res.summary['window_s']:.0f} s (deg)")
    ax.set_ylabel("clips")
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def worst_clip(res: ValidationResult, path: Path) -> Path | None:
    """Commanded vs achieved twist and manipulability over time for the clip with the largest rotation error."""
    if not res.replays:
        return None
    plt = _plt()
    i = int(np.argmax([r["cum_rot_err_deg"] for r in res.clips]))
    rep, rpt = res.replays[i], res.clips[i]
    t = np.arange(rep.n) * rep.dt
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.2), dpi=120, sharex=True)  # 960 px wide
    names = ("x", "y", "z")
    for j in range(3):
        axes[0].plot(t, rep.commanded[:, j] * 100, lw=1, label=f"cmd v{names[j]}")
        axes[0].plot(t, rep.achieved[:, j] * 100, lw=1, ls="--", label=f"ach v{names[j]}")
        axes[1].plot(t, np.rad2deg(rep.commanded[:, 3 + j]), lw=1, label=f"cmd w{names[j]}")
        axes[1].plot(t, np.rad2deg(rep.achieved[:, 3 + j]), lw=1, ls="--", label=f"ach w{names[j]}")
    axes[0].set_ylabel("v (cm/s)")
    axes[1].set_ylabel("w (deg/s)")
    axes[2].semilogy(t, np.maximum(rep.manipulability, 1e-8), lw=1)
    axes[2].set_ylabel("manipulability")
    axes[2].set_xlabel("time (s)")
    for ax in axes[:2]:
        ax.legend(fontsize=8, ncol=6, loc="upper right")
    fig.suptitle(f"{rpt['id']} ({rpt['label']}): cumulative rotation error {rpt['cum_rot_err_deg']:.1f} deg",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
