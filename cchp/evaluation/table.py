"""Table I of the paper for the data set at hand (its figures: :mod:`cchp.evaluation.figures`).

Settings (columns), all on the split's test clips, never on train:

- ``matching``: in-sample users' test clips whose motion appears in their
  train clips; context = ``context_clips`` of the user's train clips, one of
  them with the target's motion.
- ``mis_motion``: in-sample test clips whose motion is not in train; context
  from the user's train clips (none can match).
- ``new_user``: out-sample users; context = ``context_clips`` random other
  clips of the same user (never the target).
- ``new_user_long`` (:data:`LONG`): ``new_user`` with ``long_context_clips``
  (default 32, the five-minute context of ``cchp context new-user``). A user
  with fewer other clips than a context size gets all of them (``context_fewer``
  of the result names them).
- ``noisy``: ``matching`` with Gaussian noise on the target's hand: per frame
  a translation (sigma_T = 0.005 m per axis) and a rotation about the wrist
  (axis-angle, sigma_R = 0.025 rad per axis).

Cells: translational RMSE ``sqrt(mean_t |v_pred - v|^2)`` in cm/s and mean
rotational error ``mean_t |w_pred - w|`` in deg/s over all target time
steps of the setting. Context-free models get ``None`` under mis_motion; a
setting without targets is ``None`` for every model (a split whose users
are all new, e.g. a lab's own users for a model trained elsewhere, has only
the two New-user columns). Contexts and noise are drawn from generators
seeded by ``seed`` and the clip id, so every model sees the same contexts
(and ``new_user_long`` at ``context_clips`` clips is ``new_user`` exactly).
Models bring their own normalisation (the checkpoint's), so no train clip
is needed.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import numpy as np

from cchp.model.contract import CONTEXT_CLIPS, FIVE_MINUTE_CLIPS, NOISY_SIGMA_R_RAD, NOISY_SIGMA_T_M
from cchp.core.errors import DataError
from cchp.data.split import draw_context
from cchp.features.clips import hand_noise
from cchp.model.registry import row_label
from cchp.model.settings import setting

#: Table I's settings, the keys of each row of ``rows``
SETTINGS = ("matching", "mis_motion", "new_user", "noisy")
#: the New-user setting at the second (five-minute) context size; its cells live under ``new_user_long``
LONG = "new_user_long"
#: every setting a case map holds, in the order of the table's columns
COLUMNS = ("matching", "mis_motion", "new_user", LONG, "noisy")


@dataclass(frozen=True)
class EvalConfig:
    """Context size (clips), noise of the ``noisy`` column (m, rad), seed, optional cap on targets per setting."""

    context_clips: int = setting(CONTEXT_CLIPS, "clips in each target's context (the paper's Table I protocol)",
                                 flag="--context-clips")
    sigma_t_m: float = setting(NOISY_SIGMA_T_M, "noisy setting: translation noise per axis and frame (m)")
    sigma_r_rad: float = setting(NOISY_SIGMA_R_RAD,
                                 "noisy setting: rotation noise about the wrist per axis and frame (rad)")
    long_context_clips: int | None = setting(FIVE_MINUTE_CLIPS, "clips in each New-user context of the second "
                                             "New-user column (the five-minute context; null: no second column)",
                                             flag="--long-context-clips")
    seed: int = setting(0, "seed of the contexts and the noise", flag="--seed")
    max_targets: int | None = setting(None, "cap target clips per setting (a quick look; null: all)",
                                      flag="--max-targets")

    def __post_init__(self) -> None:
        if self.context_clips < 1 or self.sigma_t_m < 0 or self.sigma_r_rad < 0:
            raise DataError("context_clips must be >= 1 and the noise sigmas >= 0")
        if self.max_targets is not None and self.max_targets < 1:
            raise DataError("max_targets must be >= 1")
        if self.long_context_clips is not None and self.long_context_clips < 1:
            raise DataError("long_context_clips must be >= 1 (or null: no second New-user column)")

    def to_dict(self) -> dict:
        """Every field (the ``config`` of ``table.json``)."""
        return asdict(self)


def _rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def noisy_hand(clip, config: EvalConfig) -> np.ndarray:
    """The hand (n, 21, 3) m that the Noisy column gives a target clip: :func:`hand_noise` at the config's
    sigmas, from the clip's own generator (the same draw in every run and for every model)."""
    return hand_noise(clip.x, config.sigma_t_m, config.sigma_r_rad, _rng(config.seed, "n" + clip.id))


def random_context(target, pool, k: int, rng: np.random.Generator) -> list:
    own = [c for c in pool if c.user == target.user and c.id != target.id]
    if not own:
        raise DataError(f"user {target.user} has no other clip to use as context for {target.id}")
    idx = rng.choice(len(own), size=min(k, len(own)), replace=False)
    return [own[i] for i in idx]


def cases(data, config: EvalConfig) -> dict[str, list[tuple]]:
    """For each setting of :data:`COLUMNS`, the list of (target ClipArrays, target x (n, 21, 3) m, context
    ClipArrays list); ``new_user_long`` only when ``config.long_context_clips`` is set."""
    k = config.context_clips
    orphans = sorted({c.user for c in data.test_in} - {c.user for c in data.train})
    if orphans:
        raise DataError(f"in-sample users {orphans} have test clips but no train clips, so Matching and Mis-motion "
                        "have no context for them: list them as out-sample users in the split")
    match = [c for c in data.test_in if c.id in data.matching]
    mis = [c for c in data.test_in if c.id not in data.matching]
    cap = (lambda a: a[: config.max_targets]) if config.max_targets else (lambda a: a)
    out: dict[str, list[tuple]] = {s: [] for s in COLUMNS if s != LONG or config.long_context_clips}
    for c in cap(match):
        ctx = draw_context(c, data.train, k, True, _rng(config.seed, "m" + c.id))
        out["matching"].append((c, c.x, ctx))
        out["noisy"].append((c, noisy_hand(c, config), ctx))
    for c in cap(mis):
        out["mis_motion"].append((c, c.x, draw_context(c, data.train, k, False, _rng(config.seed, "x" + c.id))))
    for c in cap(data.test_out):
        out["new_user"].append((c, c.x, random_context(c, data.test_out, k, _rng(config.seed, "u" + c.id))))
        if LONG in out:  # the same generator: at k clips the long context is the short one
            assert config.long_context_clips is not None  # LONG is a column only with a long context
            ctx = random_context(c, data.test_out, config.long_context_clips, _rng(config.seed, "u" + c.id))
            out[LONG].append((c, c.x, ctx))
    return out


def context_fewer(items: list[tuple], k: int) -> dict[str, int]:
    """{user: clips} of the users whose contexts among ``items`` hold fewer than ``k`` clips (all the user's
    other clips), sorted by user."""
    short: dict[str, int] = {}
    for target, _, ctx in items:
        if len(ctx) < k:
            short[target.user] = max(short.get(target.user, 0), len(ctx))
    return dict(sorted(short.items()))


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
    total = np.zeros(3)
    users: dict[str, np.ndarray] = {}
    for (target, _, _), pred in zip(items, preds):
        e = np.asarray(errors(pred, target.y))
        total += e
        users[target.user] = users.get(target.user, np.zeros(3)) + e
    return _metrics(*total), {u: _metrics(*users[u]) for u in sorted(users)}


def evaluate_model(model, case_map: dict[str, list[tuple]]) -> tuple[dict, dict]:
    """One model's cells {setting: {"trans_rmse_cm_s", "rot_err_deg_s", "n_clips", "n_steps", "per_user"} |
    None} for every setting of ``case_map``, and the predictions {setting: [(n_i, 6)]}. A context-free
    model's ``new_user_long`` is its ``new_user`` (the same targets, the context unread)."""
    from cchp.core.console import progress

    row: dict = {}
    preds: dict = {}
    settings = list(case_map)
    for setting in progress(settings, f"eval {model.name}", total=len(settings), unit="setting"):
        items = case_map[setting]
        if not items or (setting == "mis_motion" and not model.uses_context):
            row[setting] = None
            continue
        reuse = setting == LONG and not model.uses_context and "new_user" in preds
        preds[setting] = preds["new_user"] if reuse else predict_cases(model, items)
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


def check_models(models: dict, rate_hz: float) -> None:
    """DataError, one line, for a model whose frame rate is not the data set's (its features would differ)."""
    for name, m in models.items():
        rate = getattr(m, "rate_hz", None)
        if rate is not None and abs(float(rate) - float(rate_hz)) > 1e-6:
            raise DataError(f"model {name} was trained on {float(rate):g} Hz frames but the data set's clips "
                            f"are at {float(rate_hz):g} Hz")


def run_table(models: dict, data, config: EvalConfig, dataset: str, split: str) -> tuple[dict, dict, dict]:
    """Table I: ``models`` maps a row name (:data:`ROWS` or any) to a loaded model (a registry model: it has
    ``predict_many``); ``data`` a :class:`cchp.data.SplitData` (train clips may be none: every user new).

    Returns (result in the layout of docs/dataset-format.md, the cases, predictions {row: {setting: [...]}}).
    """
    if not models:
        raise DataError("no models to evaluate")
    if not data.test_in and not data.test_out:
        raise DataError(f"split {split!r} has no test clips (test_in_sample and test_out_sample are empty): "
                        "nothing to evaluate")
    check_models(models, data.rate_hz)
    case_map = cases(data, config)
    rows, preds = {}, {}
    for name, m in models.items():
        rows[name], preds[name] = evaluate_model(m, case_map)
    keep = ("trans_rmse_cm_s", "rot_err_deg_s")
    plain = lambda cell: None if cell is None else {k: cell[k] for k in keep}  # noqa: E731
    result = {"dataset": dataset, "split": split, "config": config.to_dict(),
              "rows": {name: {s: plain(row[s]) for s in SETTINGS} for name, row in rows.items()},
              "counts": {s: len(case_map[s]) for s in SETTINGS},
              # additions to the documented layout: the second New-user column (its targets are New user's,
              # so its zero twist is New user's), the users whose New-user contexts are short, per-user
              # cells, and the zero-twist reference
              "new_user_long": None if LONG not in case_map else {
                  "context_clips": config.long_context_clips,
                  "rows": {name: plain(row[LONG]) for name, row in rows.items()},
                  "per_user": {name: row[LONG]["per_user"] for name, row in rows.items() if row[LONG]}},
              "context_fewer": {s: context_fewer(case_map[s], k) for s, k in
                                (("new_user", config.context_clips), (LONG, config.long_context_clips or 0))
                                if s in case_map},
              "per_user": {name: {s: row[s]["per_user"] for s in SETTINGS if row[s] is not None}
                           for name, row in rows.items()},
              "zero_twist": zero_twist_row({s: case_map[s] for s in SETTINGS})}
    return result, case_map, preds


def _cell(cell) -> str:
    return "NA" if cell is None else f"({cell['trans_rmse_cm_s']:.1f}, {cell['rot_err_deg_s']:.3f})"


def table_columns(result: dict) -> list[tuple[str, str]]:
    """(setting, header) of Table I's columns: New user at the result's one or two context sizes."""
    k = (result.get("config") or {}).get("context_clips", CONTEXT_CLIPS)
    long = result.get("new_user_long")
    heads = {"matching": "Matching", "mis_motion": "Mis-motion", "new_user": f"New user ({k})", "noisy": "Noisy"}
    if long:
        heads[LONG] = f"New user ({long['context_clips']})"
    return [(s, heads[s]) for s in COLUMNS if s in heads]


def table_cells(result: dict, name: str) -> dict:
    """Row ``name``'s cells by setting of :func:`table_columns` (the long New-user cell merged in)."""
    long = result.get("new_user_long") or {}
    return {**result["rows"][name], **({LONG: long["rows"].get(name)} if long else {})}


def table_notes(result: dict) -> list[str]:
    """One line per New-user column whose users got fewer context clips than asked (all their other clips)."""
    heads = dict(table_columns(result))
    return [f"{heads[s]}: users with fewer other clips have all of them as context: "
            + ", ".join(f"{u} {n}" for u, n in fewer.items())
            for s, fewer in (result.get("context_fewer") or {}).items() if fewer and s in heads]


def table_text(result: dict) -> str:
    """Plain-text Table I (cells: translational RMSE cm/s, mean rotational error deg/s)."""
    cols = table_columns(result)
    head = ["Model"] + [h for _, h in cols]
    lines = [[row_label(r)] + [_cell(table_cells(result, r)[s]) for s, _ in cols] for r in result["rows"]]
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head))]
    fmt = lambda cols: "  ".join(c.ljust(w) for c, w in zip(cols, widths))  # noqa: E731
    out = [f"Table I on {result['dataset']} (split {result['split']}): (trans RMSE cm/s, rot error deg/s)",
           fmt(head), fmt(["-" * w for w in widths])]
    return "\n".join(out + [fmt(x) for x in lines] + table_notes(result))


def table_markdown(result: dict) -> str:
    """Markdown Table I, a note on short contexts, and per-user New-user tables."""
    cols = table_columns(result)
    out = [f"Table I on `{result['dataset']}` (split `{result['split']}`); cells are (translational RMSE cm/s, "
           "mean rotational error deg/s), lower is better; New user (k): k random other clips of the user as "
           "context.", "",
           "| Model | " + " | ".join(h for _, h in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for r in result["rows"]:
        cells = table_cells(result, r)
        out.append("| " + " | ".join([row_label(r)] + [_cell(cells[s]) for s, _ in cols]) + " |")
    zero = result.get("zero_twist") or {}
    if zero:  # the long column's targets are New user's
        out.append("| Zero twist (reference) | " + " | ".join(_cell(zero.get("new_user" if s == LONG else s))
                                                             for s, _ in cols) + " |")
    notes = table_notes(result)
    sizes = {"new_user": (result.get("config") or {}).get("context_clips"),
             LONG: (result.get("new_user_long") or {}).get("context_clips")}
    per_user = [ln for s, _ in cols if s in sizes
                for ln in _per_user_markdown(result, s, f"new user: {sizes[s]} context clips")]
    return "\n".join(out + (["", *notes] if notes else []) + per_user) + "\n"


def _per_user_markdown(result: dict, setting: str, head: str) -> list[str]:
    """Lines of a per-user table of one setting (rows: models, then zero twist)."""
    if setting == LONG:
        per = dict((result.get("new_user_long") or {}).get("per_user") or {})
    else:
        per = {r: v[setting] for r, v in (result.get("per_user") or {}).items() if setting in v}
    zero = ((result.get("zero_twist") or {}).get("new_user" if setting == LONG else setting) or {}).get("per_user")
    if not per:
        return []
    users = sorted({u for cells in per.values() for u in cells})
    lines = ["", f"Per user, {head}:", "", "| Model | " + " | ".join(users) + " |",
             "|---" * (len(users) + 1) + "|"]
    for r, cells in [*per.items(), *([("Zero twist", zero)] if zero else [])]:
        lines.append("| " + " | ".join([row_label(r)] + [_cell(cells.get(u)) for u in users]) + " |")
    return lines
