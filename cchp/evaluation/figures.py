"""Table I's figures: the cumulative rotation errors, an attention map, the New-user context curve.

The plots import matplotlib when called (Agg backend, files only).
"""

from __future__ import annotations

import numpy as np

from cchp.core.so3 import integrate_matrix
from cchp.evaluation.table import LONG, table_cells, table_columns
from cchp.model.registry import MAIN_MODEL, REGISTRY, row_label

def cumulative_rotation_error(pred: np.ndarray, y: np.ndarray, rate_hz: float, horizon_s: float = 5.0) -> float:
    """Angle (deg) between the orientations reached by integrating predicted and true w over ``horizon_s``."""
    n = min(pred.shape[0], int(round(horizon_s * rate_hz)))
    ra = integrate_matrix(np.eye(3), pred[:n, 3:], 1.0 / rate_hz)[-1]
    rb = integrate_matrix(np.eye(3), y[:n, 3:], 1.0 / rate_hz)[-1]
    c = np.clip((np.trace(ra.T @ rb) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.rad2deg(np.arccos(c)))


def top_cumulative_errors(preds: list[np.ndarray], items: list[tuple], rate_hz: float, top: float = 0.1) -> np.ndarray:
    """The top ``top`` fraction (at least one) of per-clip cumulative rotation errors (deg), largest first."""
    errs = np.sort([cumulative_rotation_error(p, t.y, rate_hz) for p, (t, _, _) in zip(preds, items)])[::-1]
    return errs[: max(1, int(np.ceil(top * len(errs))))]


def plot_cumulative_errors(tops: dict[str, np.ndarray], path) -> None:
    """Distribution (histogram) of the top-10 % cumulative rotation errors per model, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    hi = max(float(v.max()) for v in tops.values()) if tops else 1.0
    bins = np.linspace(0.0, max(hi, 1e-3) * 1.05, 20)
    for name, v in tops.items():
        ax.hist(v, bins=bins, alpha=0.5, label=row_label(name))  # type: ignore[arg-type]  # stub: no array
    ax.set_xlabel("cumulative rotation error over a 5 s interaction (deg)")
    ax.set_ylabel("clips (top 10 %)")
    ax.set_title("Top-10 % cumulative rotation errors, Matching setting")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_attention(model, case: tuple, path, axis: int = 4) -> None:
    """Attention weights of a CCHP target over its context, with the context and target twists (PNG).

    ``axis``: twist component to show (4 = wy, the paper's Y rotation).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target, x, ctx = case
    out = model.predict_full(x, [(c.x, c.y) for c in ctx])
    tc = out["attention"].shape[1] // len(ctx)
    cols = np.concatenate([k * tc + np.arange(c.y.shape[0]) for k, c in enumerate(ctx)])
    att = out["attention"][:, cols]
    yc = np.concatenate([c.y[:, axis] for c in ctx])
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), gridspec_kw={"width_ratios": [1, 4], "height_ratios": [4, 1]})
    axes[0, 1].imshow(att, aspect="auto", origin="lower", cmap="viridis")
    axes[0, 1].set_title(f"attention of target {target.id} over its context")
    axes[0, 0].plot(target.y[:, axis], np.arange(len(target.y)), "r", label="true")
    axes[0, 0].plot(out["mean"][:, axis], np.arange(len(target.y)), "k", label="CCHP")
    axes[0, 0].set_ylabel("target step")
    axes[0, 0].legend(fontsize=7)
    axes[1, 1].plot(yc, "b")
    axes[1, 1].set_xlabel("context step")
    axes[1, 1].set_xlim(0, len(yc) - 1)
    axes[1, 0].axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_figures(models: dict, case_map: dict, preds: dict, rate_hz: float, out) -> list:
    """Write the cumulative-error figure (all models, Matching) and the attention figure (CCHP) into ``out``."""
    from pathlib import Path

    out = Path(out)
    written = []
    items = case_map["matching"]
    if items:
        tops = {name: top_cumulative_errors(p["matching"], items, rate_hz) for name, p in preds.items()
                if "matching" in p}
        plot_cumulative_errors(tops, out / "cumulative_rotation_error.png")
        written.append(out / "cumulative_rotation_error.png")
        # the attention figure: the main model's row if evaluated, else the first registry context model's
        attending = [name for name, m in models.items() if getattr(REGISTRY.get(m.name), "uses_context", False)]
        pick_row = MAIN_MODEL if MAIN_MODEL in attending else next(iter(attending), None)
        net_model = models[pick_row] if pick_row else None
        if net_model is not None:
            pick = max(items, key=lambda c: float(np.abs(c[0].y[:, 4]).max()))
            plot_attention(net_model, pick, out / "attention.png")
            written.append(out / "attention.png")
    return written


def plot_new_user_contexts(result: dict, path) -> bool:
    """Both New-user columns of ``result`` (``run_table``'s) as grouped bars per model, translation and rotation
    side by side, zero twist dashed (PNG); False (nothing written) without a second column or New-user cells."""
    long = result.get("new_user_long")
    if not long:
        return False
    cols = [(s, h) for s, h in table_columns(result) if s in ("new_user", LONG)]
    names = [r for r in result["rows"] if any(table_cells(result, r)[s] for s, _ in cols)]
    if not names:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    at = np.arange(len(names))
    for ax, key, unit in zip(axes, ("trans_rmse_cm_s", "rot_err_deg_s"), ("translational RMSE (cm/s)",
                                                                           "mean rotational error (deg/s)")):
        for j, (s, head) in enumerate(cols):
            vals = [(table_cells(result, r)[s] or {}).get(key, np.nan) for r in names]
            ax.bar(at + (j - 0.5) * 0.4, vals, width=0.4, label=head)
        zero = (result.get("zero_twist") or {}).get("new_user")
        if zero:
            ax.axhline(zero[key], color="k", ls="--", lw=1, label="zero twist")
        ax.set_xticks(at, [row_label(r) for r in names], rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(unit)
    axes[0].legend(fontsize=8)
    sizes = [result["config"]["context_clips"], long["context_clips"]]
    fig.suptitle(f"New user with {sizes[0]} and with {sizes[1]} context clips")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True
