"""Table I of the paper for the data set at hand, and its two figures.

Settings (columns), all on the split's test clips, never on train:

- ``matching``: in-sample users' test clips whose motion appears in their
  train clips; context = ``context_clips`` of the user's train clips, one of
  them with the target's motion.
- ``mis_motion``: in-sample test clips whose motion is not in train; context
  from the user's train clips (none can match).
- ``new_user``: out-sample users; context = ``context_clips`` random other
  clips of the same user (never the target).
- ``noisy``: ``matching`` with Gaussian noise on the target's hand: per frame
  a translation (sigma_T = 0.005 m per axis) and a rotation about the wrist
  (axis-angle, sigma_R = 0.025 rad per axis).

Cells: translational RMSE ``sqrt(mean_t |v_pred - v|^2)`` in cm/s and mean
rotational error ``mean_t |w_pred - w|`` in deg/s over all target time
steps of the setting. Context-free models get ``None`` under mis_motion.
Contexts and noise are drawn from generators seeded by ``seed`` and the
clip id, so every model sees the same contexts.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import numpy as np

from cchp.contract import CONTEXT_CLIPS
from cchp.core.errors import DataError
from cchp.core.so3 import exp_map, integrate_matrix
from cchp.data import draw_context
from cchp.model.registry import MAIN_MODEL, REGISTRY, ROWS, row_label
from cchp.model.settings import setting

SETTINGS = ("matching", "mis_motion", "new_user", "noisy")


@dataclass(frozen=True)
class EvalConfig:
    """Context size (clips), noise of the ``noisy`` column (m, rad), seed, optional cap on targets per setting."""

    context_clips: int = setting(CONTEXT_CLIPS, "clips in each target's context (the paper's Table I protocol)",
                                 flag="--context-clips")
    sigma_t_m: float = setting(0.005, "noisy setting: translation noise per axis and frame (m)")
    sigma_r_rad: float = setting(0.025, "noisy setting: rotation noise about the wrist per axis and frame (rad)")
    seed: int = setting(0, "seed of the contexts and the noise", flag="--seed")
    max_targets: int | None = setting(None, "cap target clips per setting (a quick look; null: all)",
                                      flag="--max-targets")

    def __post_init__(self) -> None:
        if self.context_clips < 1 or self.sigma_t_m < 0 or self.sigma_r_rad < 0:
            raise DataError("context_clips must be >= 1 and the noise sigmas >= 0")
        if self.max_targets is not None and self.max_targets < 1:
            raise DataError("max_targets must be >= 1")

    def to_dict(self) -> dict:
        """Every field (the ``config`` of ``table.json``)."""
        return asdict(self)


def _rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def hand_noise(x: np.ndarray, sigma_t: float, sigma_r: float, rng: np.random.Generator) -> np.ndarray:
    """Perturb each frame of x (n, 21, 3) m by a random rotation about the wrist and a translation."""
    x = np.asarray(x, np.float64)
    n = x.shape[0]
    R = exp_map(rng.normal(0.0, sigma_r, (n, 3)))
    wrist = x[:, :1]
    out = np.einsum("nij,nkj->nki", R, x - wrist) + wrist + rng.normal(0.0, sigma_t, (n, 1, 3))
    return out.astype(np.float32)


def random_context(target, pool, k: int, rng: np.random.Generator) -> list:
    own = [c for c in pool if c.user == target.user and c.id != target.id]
    if not own:
        raise DataError(f"user {target.user} has no other clip to use as context for {target.id}")
    idx = rng.choice(len(own), size=min(k, len(own)), replace=False)
    return [own[i] for i in idx]


def cases(data, config: EvalConfig) -> dict[str, list[tuple]]:
    """For each setting, the list of (target ClipArrays, target x (n, 21, 3) m, context ClipArrays list)."""
    k = config.context_clips
    match = [c for c in data.test_in if c.id in data.matching]
    mis = [c for c in data.test_in if c.id not in data.matching]
    cap = (lambda a: a[: config.max_targets]) if config.max_targets else (lambda a: a)
    out: dict[str, list[tuple]] = {s: [] for s in SETTINGS}
    for c in cap(match):
        ctx = draw_context(c, data.train, k, True, _rng(config.seed, "m" + c.id))
        out["matching"].append((c, c.x, ctx))
        noisy = hand_noise(c.x, config.sigma_t_m, config.sigma_r_rad, _rng(config.seed, "n" + c.id))
        out["noisy"].append((c, noisy, ctx))
    for c in cap(mis):
        out["mis_motion"].append((c, c.x, draw_context(c, data.train, k, False, _rng(config.seed, "x" + c.id))))
    for c in cap(data.test_out):
        out["new_user"].append((c, c.x, random_context(c, data.test_out, k, _rng(config.seed, "u" + c.id))))
    return out


def errors(pred: np.ndarray, y: np.ndarray) -> tuple[float, float, int]:
    """Sum of squared linear errors (m/s)^2, sum of angular error norms (rad/s), and n steps."""
    d = np.asarray(pred, np.float64) - np.asarray(y, np.float64)
    return float((d[:, :3] ** 2).sum()), float(np.linalg.norm(d[:, 3:], axis=1).sum()), d.shape[0]


def predict_cases(model, items: list[tuple]) -> list[np.ndarray]:
    """Mean predictions (n_i, 6) m/s rad/s for (target, x, context) items (``model.predict_many``: batched for
    CCHP / RANP, clip by clip for the context-free models)."""
    if not items:
        return []
    return model.predict_many([x for _, x, _ in items], [ctx for _, _, ctx in items])


def _metrics(sq: float, ang: float, n: float) -> dict:
    """Table I cell from summed errors (see :func:`errors`)."""
    return {"trans_rmse_cm_s": 100.0 * float(np.sqrt(sq / n)), "rot_err_deg_s": float(np.rad2deg(ang / n)),
            "n_steps": int(n)}


def setting_cells(items: list[tuple], preds: list[np.ndarray]) -> tuple[dict, dict[str, dict]]:
    """The cell of one setting over all its target steps, and one cell per user (sorted by user)."""
    total, users = np.zeros(3), {}
    for (target, _, _), pred in zip(items, preds):
        e = np.asarray(errors(pred, target.y))
        total += e
        users[target.user] = users.get(target.user, np.zeros(3)) + e
    return _metrics(*total), {u: _metrics(*users[u]) for u in sorted(users)}


def evaluate_model(model, case_map: dict[str, list[tuple]]) -> tuple[dict, dict]:
    """One Table I row {setting: {"trans_rmse_cm_s", "rot_err_deg_s", "n_clips", "n_steps", "per_user"} | None}
    and the predictions {setting: [(n_i, 6)]}."""
    from cchp.core.console import progress

    row: dict = {}
    preds: dict = {}
    for setting in progress(SETTINGS, f"eval {model.name}", total=len(SETTINGS), unit="setting"):
        items = case_map.get(setting, [])
        if not items or (setting == "mis_motion" and not model.uses_context):
            row[setting] = None
            continue
        preds[setting] = predict_cases(model, items)
        cell, per_user = setting_cells(items, preds[setting])
        row[setting] = {**cell, "n_clips": len(items), "per_user": per_user}
    return row, preds


def zero_twist_row(case_map: dict[str, list[tuple]]) -> dict:
    """The cells of predicting zero twist (the reference a useful model beats), with ``per_user``."""
    row = {}
    for setting, items in case_map.items():
        if items:
            cell, per_user = setting_cells(items, [np.zeros_like(t.y) for t, _, _ in items])
            row[setting] = {**cell, "per_user": per_user}
    return row


def run_table(models: dict, data, config: EvalConfig, dataset: str, split: str) -> tuple[dict, dict, dict]:
    """Table I: ``models`` maps a row name (:data:`ROWS` or any) to a loaded model (a registry model: it has
    ``predict_many``); ``data`` a :class:`cchp.data.SplitData`.

    Returns (result in the layout of docs/dataset-format.md, the cases, predictions {row: {setting: [...]}}).
    """
    if not models:
        raise DataError("no models to evaluate")
    case_map = cases(data, config)
    rows, preds = {}, {}
    for name, m in models.items():
        rows[name], preds[name] = evaluate_model(m, case_map)
    keep = ("trans_rmse_cm_s", "rot_err_deg_s")
    result = {"dataset": dataset, "split": split, "config": config.to_dict(),
              "rows": {name: {s: (None if cell is None else {k: cell[k] for k in keep})
                              for s, cell in row.items()} for name, row in rows.items()},
              "counts": {s: len(v) for s, v in case_map.items()},
              # additions to the documented layout: per-user cells, and the zero-twist reference
              "per_user": {name: {s: cell["per_user"] for s, cell in row.items() if cell is not None}
                           for name, row in rows.items()},
              "zero_twist": zero_twist_row(case_map)}
    return result, case_map, preds


def _cell(cell) -> str:
    return "NA" if cell is None else f"({cell['trans_rmse_cm_s']:.1f}, {cell['rot_err_deg_s']:.3f})"


def table_text(result: dict) -> str:
    """Plain-text Table I (cells: translational RMSE cm/s, mean rotational error deg/s)."""
    head = ["Model", "Matching", "Mis-motion", "New user", "Noisy"]
    lines = [[row_label(r)] + [_cell(row[s]) for s in SETTINGS] for r, row in result["rows"].items()]
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(5)]
    fmt = lambda cols: "  ".join(c.ljust(w) for c, w in zip(cols, widths))  # noqa: E731
    out = [f"Table I on {result['dataset']} (split {result['split']}): (trans RMSE cm/s, rot error deg/s)",
           fmt(head), fmt(["-" * w for w in widths])]
    return "\n".join(out + [fmt(x) for x in lines])


def table_markdown(result: dict) -> str:
    """Markdown Table I."""
    out = [f"Table I on `{result['dataset']}` (split `{result['split']}`); cells are (translational RMSE cm/s, "
           "mean rotational error deg/s), lower is better.", "",
           "| Model | Matching | Mis-motion | New user | Noisy |", "|---|---|---|---|---|"]
    for r, row in result["rows"].items():
        out.append("| " + " | ".join([row_label(r)] + [_cell(row[s]) for s in SETTINGS]) + " |")
    zero = result.get("zero_twist") or {}
    if zero:
        out.append("| Zero twist (reference) | " + " | ".join(_cell(zero.get(s)) for s in SETTINGS) + " |")
    return "\n".join(out + _per_user_markdown(result)) + "\n"


def _per_user_markdown(result: dict, setting: str = "new_user") -> list[str]:
    """Lines of a per-user table of one setting (rows: models, then zero twist)."""
    per = {r: v[setting] for r, v in (result.get("per_user") or {}).items() if setting in v}
    zero = ((result.get("zero_twist") or {}).get(setting) or {}).get("per_user")
    if not per:
        return []
    users = sorted({u for cells in per.values() for u in cells})
    lines = ["", f"Per user, {setting.replace('_', ' ')}:", "", "| Model | " + " | ".join(users) + " |",
             "|---" * (len(users) + 1) + "|"]
    for r, cells in [*per.items(), *([("Zero twist", zero)] if zero else [])]:
        lines.append("| " + " | ".join([row_label(r)] + [_cell(cells.get(u)) for u in users]) + " |")
    return lines


# figures ---------------------------------------------------------------------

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
        ax.hist(v, bins=bins, alpha=0.5, label=row_label(name))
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
