"""A finished demo run without running it: stage summaries of every stage and real PNG figures, for report tests.

:func:`fixture_run` writes the figures under ``out`` and returns the :class:`RunContext` a demo would hold after
its stages; the released models' Table I has the paper's cells, this run's short trainings worse ones, and the
study's effort ratios come from :func:`cchp.sim.study.effort_ratios` on episodes where CCHP needs half MC's effort.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cchp.demo.runner import RunContext
from cchp.sim.study import effort_ratios

#: the paper's Table I, (trans cm/s, rot deg/s); mis_motion None where the model has no context
PAPER = {"mc": [(4.5, 8.814), None, (4.4, 8.499), (5.9, 12.626)],
         "lstm": [(3.9, 10.851), None, (4.5, 12.328), (5.1, 12.411)],
         "ranp": [(4.1, 6.190), (4.3, 6.851), (4.6, 7.307), (6.1, 13.603)],
         "cchp": [(3.7, 5.776), (4.0, 6.322), (4.1, 6.830), (4.4, 8.585)]}
SETTINGS = ("matching", "mis_motion", "new_user", "noisy")
#: natural width of the fixture's figures (px)
FIGURE_PX = (900, 480)


def table(cells: dict, context_clips: int = 6, long: dict | None = None) -> dict:
    """A ``table.json`` document from ``{model: [4 (trans, rot) or None]}``; ``long``: the 32-clip New user."""
    cell = lambda c: None if c is None else {"trans_rmse_cm_s": c[0], "rot_err_deg_s": c[1]}  # noqa: E731
    doc = {"dataset": "derive/data", "split": "paper", "config": {"context_clips": context_clips, "seed": 5},
           "rows": {m: {s: cell(c) for s, c in zip(SETTINGS, cs)} for m, cs in cells.items()}}
    if long:
        doc["new_user_long"] = {"context_clips": 32, "rows": {m: cell(c) for m, c in long.items()}}
    return doc


#: the fixture's in-sample users (Matching, Noisy, Mis-motion targets) and new users, with their families
IN_USERS, NEW_USERS = ("U01", "U02", "U04"), ("U03", "U06")
FAMILIES = {"U01": "mimic", "U02": "mirror", "U03": "wrist_only", "U04": "pointing", "U06": "mimic"}


def clip_sums(cell, users, per_user: int = 8, steps: int = 150, seed: int = 0) -> list[list[float]]:
    """Per-target error sums [[sq (m/s)^2, ang (rad/s), steps], ...] whose sum is the Table I ``cell``
    (cm/s, deg/s) exactly: per_user targets of each user, the errors spread around the cell."""
    rng = np.random.default_rng(seed)
    n = per_user * len(users)
    w = rng.uniform(0.5, 1.5, size=(n, 2))
    w /= w.mean(0)
    sq, ang = (cell[0] / 100) ** 2 * steps, np.deg2rad(cell[1]) * steps
    return [[float(sq * a), float(ang * b), float(steps)] for a, b in w]


def paired_summary(cells: dict, long: dict, ridge: tuple = ((3.0, 6.0), (3.2, 6.5)), seed: int = 0) -> dict:
    """A ``paired`` stage summary: per-target sums that add up to ``cells`` ({model: [4 cells]}, the table's
    order) at 6 clips, ``long`` ({model: (new user cell, matching cell, noisy cell)}) at 32, a lab ridge
    (Matching, Noisy) at 6 and cumulative rotation errors (CCHP lower than MC)."""
    def setting(users, by_model, k):
        doc = {"targets": [f"{u}-{i:03d}" for u in users for i in range(8)], "users": [u for u in users for _ in range(8)],
               "sums": {m: clip_sums(c, users, seed=seed + k + j) for j, (m, c) in enumerate(by_model.items())
                        if c is not None}}
        return doc

    at6 = {name: setting(IN_USERS if name != "new_user" else NEW_USERS, {m: cs[SETTINGS.index(name)]
                                                                         for m, cs in cells.items()}, i)
           for i, name in enumerate(("matching", "mis_motion", "new_user", "noisy"))}
    at6["matching"]["sums"]["ridge"] = clip_sums(ridge[0], IN_USERS, seed=seed + 50)
    at6["noisy"]["sums"]["ridge"] = clip_sums(ridge[1], IN_USERS, seed=seed + 51)
    at6["matching"]["cum_rot_deg"] = {m: list(np.linspace(2, 20 if m in ("cchp", "ranp") else 70, 24))
                                      for m in cells}
    at32 = {name: setting(IN_USERS if name != "new_user" else NEW_USERS, {m: c[j] for m, c in long.items()}, 10 + j)
            for j, name in enumerate(("new_user", "matching", "noisy"))}
    return {"models": "released", "sizes": {"6": at6, "32": at32}, "families": FAMILIES,
            "ridge": {"lambda_trans": 10.0, "lambda_rot": 30.0, "context_clips": 6}}


def figure(out: Path, rel: str, title: str) -> str:
    """A line plot of ``FIGURE_PX`` pixels at ``out / rel``; returns ``rel`` (a summary's figure path)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    path = out / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(FIGURE_PX[0] / 100, FIGURE_PX[1] / 100), dpi=100)
    t = np.linspace(0, 5, 200)
    ax.plot(t, np.sin(t), label="commanded")
    ax.plot(t, np.sin(t - 0.2), label="achieved")
    ax.set_title(title)
    ax.set_xlabel("time (s)")
    ax.legend()
    fig.savefig(path)
    plt.close(fig)
    return rel


def study_doc(n_users: int = 8, n_tasks: int = 3, ratio: float = 0.5, seed: int = 0) -> dict:
    """A ``study.json`` document: CCHP needs ``ratio`` of MC's effort (noisy), every pair succeeds."""
    rng = np.random.default_rng(seed)
    eps: dict[str, list] = {"cchp (context)": [], "mc": []}
    for u in range(n_users):
        for t in range(n_tasks):
            base = {"hand_translation_m": rng.uniform(1.2, 2.2), "hand_rotation_deg": rng.uniform(600, 1000),
                    "time_s": rng.uniform(50, 80)}
            eps["mc"].append({"user": f"U{u + 1:02d}", "task": t, "success": True, **base})
            eps["cchp (context)"].append({"user": f"U{u + 1:02d}", "task": t, "success": True,
                                          **{k: v * ratio * rng.uniform(0.85, 1.15) for k, v in base.items()}})
    ratios = effort_ratios(eps, list(eps), seed=seed, n_boot=500)
    mean = lambda name, m: {"mean": float(np.mean([e[m] for e in eps[name]])), "lo": None, "hi": None,  # noqa: E731
                            "n": n_users}
    policies = {name: {**{m: mean(name, m) for m in ("hand_translation_m", "hand_rotation_deg", "time_s")},
                       "success_rate": 1.0} for name in eps}
    return {"format": "cchp.study", "config": {"n_users": n_users, "n_tasks": n_tasks, "seed": seed},
            "checkpoints": {"test": "cchp-default", "baseline": "mc-default"},
            "summary": {"policies": policies, "paired_tests": {}, "effort_ratios": ratios,
                        "pairs": n_users * n_tasks, "pairs_both_succeeded": n_users * n_tasks}}


def fixture_run(out: Path, with_release: bool = True, study: dict | None = None,
                skipped: bool = False) -> RunContext:
    """The RunContext of a finished demo in ``out`` (figures written there); ``skipped``: every stage kept."""
    short = {m: [None if c is None else (c[0] * 1.3, c[1] * 1.4) for c in cs] for m, cs in PAPER.items()}
    short["cchp"][2] = (6.5, 12.0)  # the short-trained CCHP loses to MC for new users
    figs = {name: figure(out, f"{name}/{stem}.png", stem.replace("_", " "))
            for name, stem in (("eval", "cumulative_rotation_error"), ("eval_release", "attention"))}
    vfig = figure(out, "validate/cchp/worst_clip.png", "worst clip")
    summaries = {
        "synth": {"recordings": ["synth/recordings/U01.mcap"], "truth": {"U01": {"family": "mimic", "consistent": True}}},
        "vet": {"users": {"U01": {"status": "accepted", "p_value": 0.001, "redo_clips": []}},
                "accepted": ["U01"], "rejected": []},
        "split": {"in_sample_users": ["U01"], "out_sample_users": ["U02"], "n_train": 48,
                  "n_test_in_sample": 12, "n_test_out_sample": 24},
        "train": {"models": "train/models", "rows": list(PAPER), "wall_s": {m: 1.0 for m in PAPER},
                  "validation": {"cchp": [[10, 5.8], [20, 5.3], [30, 4.9]], "mc": []}},
        "eval": {"table": table(short), "figures": [figs["eval"]]},
        "validate": {"cchp": {"summary": {"n_clips": 8}, "figures": [vfig], "mcap": "validate/cchp/sim.mcap"}},
        "study": study if study is not None else study_doc(),
        "context": {"context": "context/context", "clips": 32, "wall_s": 1.2,
                    "users": {"NEW01": {"status": "accepted", "p_value": 0.01}}},
        "run": {"recording": "synth/recordings/U02.mcap", "user": "U02", "frames": 900,
                "step_ms": {"p50": 0.4, "p99": 0.9, "max": 1.5}},
        "export": {"rrd": "export/U02.rrd", "recording": "synth/recordings/U02.mcap"},
    }
    if with_release:
        long = {"cchp": (3.9, 6.5), "mc": (4.4, 8.499), "lstm": (4.5, 12.328), "ranp": (4.2, 6.9)}
        summaries["eval_release"] = {
            "table": table(PAPER, long=long),
            "figures": [figs["eval_release"]], "models": "released",
            "release": {"name": "v9, 1 January 2027", "models": {"cchp": {"steps": 20000}, "mc": {"steps": None}}}}
        summaries["paired"] = paired_summary(PAPER, {m: (c, PAPER[m][0], PAPER[m][3]) for m, c in long.items()})
    walls = {name: 10.0 * (i + 1) for i, name in enumerate(summaries)}
    ctx = RunContext(out=out, config={"seed": 5, "users": 6, "clips_per_user": 72, "train_steps": 200,
                                      "ablation_steps": 20})
    ctx.done = {n: {"key": "k", "summary": s, "wall_s": walls[n], "skipped": skipped} for n, s in summaries.items()}
    return ctx
