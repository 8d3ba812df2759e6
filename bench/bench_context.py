"""What a new user's context buys, on any clip data set: trained models' New-user cells against a per-user
ridge, per context size and per style family.

For each context size k (``--sizes``, default 6, 12, 24, 32 and ``all``) and each group of the split's
out-sample users (``all``, and one group per style family where the generator's truth names one), both
Table I metrics (translational RMSE cm/s, mean rotational error deg/s):

- ``model``: each ``--checkpoint``'s New-user cell (ROW=PATH, PATH or a folder of <row>.pt files, as
  ``cchp eval``), exactly what ``cchp eval --context-clips k`` puts in that column, restricted to the
  group's users: k random clips of the target's own user as context, never the target (a user with fewer
  other clips gets all of them; ``all``: every other clip);
- ``lab ridge``: no model, the user's own clips and the training users' choice of strength. For each new
  user, a ridge regression of the twist (6 outputs) fitted on k of that user's own clips, predicting the
  user's other clips (features and fit: ``bench/user_ridge.py``), every clip fitted and scored alike, with
  the strength of ``--lambdas`` that did best, per size and metric, on ``--lab-users`` in-sample users'
  own ridges fitted and scored the same way: what a lab gets from the same context clips and the data the
  model trained on. ``--repeats`` random draws of the k fitted clips per user and size, each user's
  scored steps weighed once whatever the repeats; ``all`` fits on all clips but one fold of ``--folds``.
  A user with k or fewer clips is fitted on all but one (the notes name them). The same in-sample ridges
  are scored under the Noisy column's hand noise too (Noisy / clean per family).
- ``hindsight ridge`` (round 11's reference): the same fits with advantages no model has: the best
  strength chosen on these very clips, for each group (all users, each family) on its own users, and,
  with the truth, the improvised clips left out of the fit and scored at zero twist.

The generator's truth is used only where it exists: a data set written straight from the simulation
(``cchp datasets synth --clips-out``) carries each clip's own-or-improvised flag (``synthetic_own_style``)
and each user's ``family``; for a data set derived from ``cchp datasets synth`` recordings, ``--seed``
(and ``--users``) re-run the generator to find them. With the truth, the hindsight ridge leaves the
improvised clips (performed with a random mapping, see ``bench_floor.py``) out of its fit and scores them
at zero twist, their best answer. Without it (a lab's own data, or no ``--seed``), every clip is fitted
and scored alike and there is one group, ``all``. A split whose users are all new has no lab ridge (no
in-sample users to choose its strength on).

    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --checkpoint models/cchp.pt
    .venv/bin/python bench/bench_context.py data/lab --split all_new --checkpoint models --sizes 6,32
    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --sizes 6,12,32 --json   # the ridge alone
    .venv/bin/python bench/bench_context.py data/fam --split fam --checkpoint models --sizes 6,12,24,32 --in-sample

With ``--in-sample``, every model's Matching and Noisy cells too, per context size and family (the in-sample
users), with the ratio Noisy / Matching in translation and the error the noise adds, sqrt(Noisy^2 -
Matching^2) per metric (issue 32's robustness figure; the lab ridge's beside them).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from annotate.dataset import ClipDataset
from cchp.core.errors import DataError, UsageError
from cchp.data.split import load_split_data
from cchp.evaluation.table import EvalConfig, cases, errors, predict_cases

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_floor import (Generator, add_generator_args, fail, generator_of,  # noqa: E402 (sibling scripts,
                         generator_truth)  # not a package)
from paired import paired_difference  # noqa: E402
from user_ridge import at_strengths, best_strengths, cell, lab_users, user_clips, user_ridge  # noqa: E402


def model_clip_sums(model, data, k: int, setting: str = "new_user", max_targets: int | None = None
                    ) -> dict[str, tuple[str, np.ndarray]]:
    """{target clip id: (user, summed errors (3,), as :func:`user_ridge.score`)} of the model's targets of
    one Table I ``setting`` with k context clips, as ``cchp eval --context-clips k`` (``max_targets``: its
    cap on targets per setting)."""
    items = cases(data, EvalConfig(context_clips=k, long_context_clips=None, max_targets=max_targets))[setting]
    return {t.id: (t.user, np.array(errors(p, t.y), float)) for (t, _, _), p in zip(items, predict_cases(model, items))}


def per_user(clip_sums: dict) -> dict[str, np.ndarray]:
    """{clip: (user, sums)} -> {user: the user's summed errors}."""
    out: dict[str, np.ndarray] = {}
    for user, e in clip_sums.values():
        out[user] = out.get(user, np.zeros(3)) + e
    return out


def model_sums(model, data, k: int, setting: str = "new_user", max_targets: int | None = None
               ) -> dict[str, np.ndarray]:
    """{user: summed errors} of :func:`model_clip_sums`."""
    return per_user(model_clip_sums(model, data, k, setting, max_targets))


def paired_rows(clip_sums: dict, pairs: list, groups: dict, sizes: list, folds: int) -> dict:
    """{"A - B": {group: {size: paired.paired_difference}}} of New user for each (A, B) of ``pairs``
    ({model: {size: {clip: (user, sums)}}}; a context-free model's one size stands for every size)."""
    out: dict = {}
    for a, b in pairs:
        for g, users in groups.items():
            for s in sizes:
                ca, cb = (clip_sums[m][s if s in clip_sums[m] else sizes[0]] for m in (a, b))
                ids = sorted(c for c, (u, _) in ca.items() if u in users)
                res = paired_difference(np.stack([ca[c][1] for c in ids]), np.stack([cb[c][1] for c in ids]),
                                        [ca[c][0] for c in ids])
                out.setdefault(f"{a} - {b}", {}).setdefault(g, {})[size_label(s, folds)] = res
    return out


def style_truth(ds: ClipDataset, clips: list, gen: Generator | None) -> tuple[dict | None, dict, str]:
    """The generator's truth where it exists: ({clip id: performed with the user's own mapping} or None,
    {user: family} (empty without), where it came from)."""
    entries = [ds.entries[c.id] for c in clips]
    users = sorted({c.user for c in clips})
    if all("synthetic_own_style" in e for e in entries):
        own = {c.id: bool(e["synthetic_own_style"]) for c, e in zip(clips, entries)}
        fams = {u: str(ds.users[u]["family"]) for u in users if "family" in ds.users.get(u, {})}
        return own, (fams if len(fams) == len(users) else {}), "the data set's own flags"
    if gen is None:
        hint = "; the users are synthetic: --seed re-runs the generator" if any(
            str(ds.users.get(u, {}).get("synthetic")).lower() == "true" for u in users) else ""
        return None, {}, f"none (every clip fitted and scored alike{hint})"
    flags, cue = generator_truth(ds, clips, gen)
    fams = {s.id: s.family for s in gen.users()}
    return {c.id: flags[c.user][cue[c.id]] for c in clips}, {u: fams[u] for u in users if u in fams}, \
        f"the generator re-run (seed {gen.seed}, {gen.n_users} users)"


def in_sample_rows(data, models: dict, sizes: list, family: dict, max_targets: int | None,
                   max_users: int | None = None) -> dict:
    """{group: {size: {model: {"matching", "noisy": cells, "ratio": noisy / matching translation, "added":
    sqrt(Noisy^2 - Matching^2) per metric}}}} of the models on the in-sample users (Matching: a context of k
    of the user's train clips, one of them the target's motion; Noisy: the same with noise on the target's
    hand; a context-free model is scored once and stands for every size), groups as New user's.
    ``max_users``: only that many in-sample users, taken in turn from each family (:func:`lab_users`), so that
    a smaller run still has every family (``max_targets`` caps targets in clip order, the first users')."""
    users = sorted({c.user for c in data.test_in})
    if max_users is not None:
        users = lab_users(users, family, max_users)
        data = replace(data, test_in=[c for c in data.test_in if c.user in users])
    groups = groups_of(users, family)
    out: dict = {}
    for name, m in models.items():
        per = None
        for s in (x for x in sizes if x is not None):
            if per is None or m.uses_context:
                per = {st: model_sums(m, data, s, st, max_targets) for st in ("matching", "noisy")}
            for g, us in groups.items():
                cells = {st: cell(np.sum([per[st].get(u, np.zeros(3)) for u in us], axis=0)) for st in per}
                cells["ratio"] = cells["noisy"]["trans_rmse_cm_s"] / max(cells["matching"]["trans_rmse_cm_s"], 1e-9)
                cells["added"] = added_error(cells["matching"], cells["noisy"])
                out.setdefault(g, {}).setdefault(str(s), {})[name] = cells
    return out


def added_error(clean: dict, noisy: dict) -> dict:
    """The error a perturbation adds to a cell of the same targets, sign(N^2 - C^2) sqrt(|N^2 - C^2|) per metric
    (cm/s, deg/s): issue 32's robustness figure."""
    from cchp.demo.paired import noise_added

    keys = ("trans_rmse_cm_s", "rot_err_deg_s")
    t, r = noise_added(np.array([clean[k] for k in keys]), np.array([noisy[k] for k in keys]))
    return {"trans_rmse_cm_s": float(t), "rot_err_deg_s": float(r)}


def ridge_sums(by_user: dict, own: dict | None, rate_hz: float, sizes: list, lambdas: list, repeats: int,
               folds: int, noise: EvalConfig | None = None) -> tuple[dict, dict, dict]:
    """Per user of ``by_user`` ({user: clips}), :func:`user_ridge.user_ridge`'s three dicts, one user's sums
    at a time (about 25 MB a clip)."""
    sums, fitted, noisy = {}, {}, {}
    for u, clips in by_user.items():
        uc = user_clips(clips, own, rate_hz, noise)
        if len(uc.feats) < 2:
            raise DataError(f"user {u} has {len(uc.feats)} clips to fit and score (needs 2 or more)")
        sums[u], fitted[u], noisy[u] = user_ridge(uc, sizes, lambdas, repeats, folds)
    return sums, fitted, noisy


def groups_of(users: list, family: dict) -> dict:
    """{"all": users, family: its users, ...} (families where the truth names them)."""
    return {"all": list(users), **{f: [u for u in users if family.get(u) == f]
                                   for f in sorted({family[u] for u in users if u in family})}}


def lab_reference(data, ds: ClipDataset, sizes: list, lambdas: list, repeats: int, folds: int,
                  gen: Generator | None, n_lab: int) -> dict | None:
    """The lab ridge's strengths, chosen without the new users: per size and metric the best over up to
    ``n_lab`` in-sample users' own ridges (every clip of theirs fitted and scored alike), and the same ridges'
    Noisy / clean cells per family (the Noisy column's hand noise on the scored clips). None without
    in-sample users."""
    pool = [*data.train, *data.test_in]
    if not pool or n_lab < 1:
        return None
    _, family, _ = style_truth(ds, pool, gen)
    users = lab_users(sorted({c.user for c in pool}), family, n_lab)
    sums, _, noisy = ridge_sums({u: [c for c in pool if c.user == u] for u in users}, None, data.rate_hz, sizes,
                                lambdas, repeats, folds, EvalConfig())
    best = {s: best_strengths(np.sum([sums[u][s] for u in users], axis=0)) for s in sizes}
    noise: dict = {}
    for g, us in groups_of(users, family).items():
        for s in sizes:
            clean, nz = (at_strengths(np.sum([d[u][s] for u in us], axis=0), best[s]) for d in (sums, noisy))
            noise.setdefault(g, {})[size_label(s, folds)] = {
                "clean": clean, "noisy": nz, "ratio": nz["trans_rmse_cm_s"] / max(clean["trans_rmse_cm_s"], 1e-9),
                "added": added_error(clean, nz)}
    return {"users": users, "best": best, "noise": noise}


def size_label(s: int | None, folds: int) -> str:
    """A context size's label in the tables and the JSON."""
    return f"all - 1/{folds}" if s is None else str(s)


def measure(data, ds: ClipDataset, models: dict, sizes: list, lambdas: list, repeats: int, folds: int,
            gen: Generator | None, in_sample: bool = False, max_targets: int | None = None,
            n_lab: int = 9, in_sample_users: int | None = None, pairs: list | None = None) -> dict:
    """The comparison as a JSON-able dict (see :func:`report`): per group and size the models, the hindsight
    ridge (``ridge``) and, where the split has in-sample users, the lab ridge (``lab_ridge``, strengths from
    :func:`lab_reference`); with ``in_sample``, also the models' Matching and Noisy cells per context size
    (:func:`in_sample_rows`)."""
    if not data.test_out:
        raise DataError(f"split {data.split.name!r} has no out-sample (New-user) clips")
    own, family, source = style_truth(ds, data.test_out, gen)
    by_user = {u: [c for c in data.test_out if c.user == u] for u in sorted({c.user for c in data.test_out})}
    ridge, fitted, _ = ridge_sums(by_user, own, data.rate_hz, sizes, lambdas, repeats, folds)
    lab = lab_reference(data, ds, sizes, lambdas, repeats, folds, gen, n_lab)
    alike = ridge if own is None or lab is None else ridge_sums(by_user, None, data.rate_hz, sizes, lambdas,
                                                                repeats, folds)[0]
    biggest = max(len(c) for c in by_user.values())
    clip_sums = {name: {s: model_clip_sums(m, data, biggest if s is None else s) for s in
                        (sizes if m.uses_context else sizes[:1])} for name, m in models.items()}
    msums = {name: {s: per_user(c) for s, c in per.items()} for name, per in clip_sums.items()}
    out = {"truth": source, "families": family, "lambdas": {}, "groups": {}, "fewer_fitted": {},
           "per_user_ridge": {u: {} for u in by_user}, "lab": None}
    if lab is not None:
        out["lab"] = {"users": lab["users"], "noise": lab["noise"], "lambdas": {
            size_label(s, folds): {"trans": lambdas[bt], "rot": lambdas[br]} for s, (bt, br) in lab["best"].items()}}
    for s in sizes:
        lab_s = size_label(s, folds)
        if s is not None:
            out["fewer_fitted"][lab_s] = {u: fitted[u][s] for u in by_user if fitted[u][s] < s}
        for g, users in groups_of(list(by_user), family).items():
            total = np.sum([ridge[u][s] for u in users], axis=0)
            best = best_strengths(total)
            out["lambdas"].setdefault(g, {})[lab_s] = {"trans": lambdas[best[0]], "rot": lambdas[best[1]]}
            if g == "all":
                for u in by_user:
                    out["per_user_ridge"][u][lab_s] = at_strengths(ridge[u][s], best)
            row = {"users": users, "ridge": at_strengths(total, best),
                   "models": {name: cell(np.sum([per[s if s in per else sizes[0]][u] for u in users], axis=0))
                              for name, per in msums.items()}}
            if lab is not None:
                row["lab_ridge"] = at_strengths(np.sum([alike[u][s] for u in users], axis=0), lab["best"][s])
            out["groups"].setdefault(g, {})[lab_s] = row
    if pairs:
        out["paired"] = paired_rows(clip_sums, pairs, groups_of(list(by_user), family), sizes, folds)
    if in_sample and data.test_in:
        _, fam_in, _ = style_truth(ds, data.test_in, gen)
        out["in_sample"] = in_sample_rows(data, models, sizes, fam_in, max_targets, in_sample_users)
    return out


def _cell_text(x: dict) -> str:
    return f"({x['trans_rmse_cm_s']:.2f}, {x['rot_err_deg_s']:.3f})"


def _table(rows: list) -> list:
    """Rows of strings (the first the header) -> right-aligned lines."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows]


def report(res: dict, dataset: str, split: str) -> str:
    """The comparison as a plain-text table: one line per (group, context size)."""
    names = list(next(iter(next(iter(res["groups"].values())).values()))["models"])
    has_lab = res.get("lab") is not None
    head = ["group", "users", "context clips", *names, *(["lab ridge"] if has_lab else []), "hindsight ridge",
            *(["lambda lab (T, R)"] if has_lab else []), "lambda hindsight (T, R)"]
    lines = [head]
    for g, by_size in res["groups"].items():
        for lab, row in by_size.items():
            lam = (lambda d: f"({d['trans']:g}, {d['rot']:g})")  # noqa: E731
            lines.append([g, str(len(row["users"])), lab, *(_cell_text(row["models"][n]) for n in names),
                          *([_cell_text(row["lab_ridge"])] if has_lab else []), _cell_text(row["ridge"]),
                          *([lam(res["lab"]["lambdas"][lab])] if has_lab else []), lam(res["lambdas"][g][lab])])
    notes = [f"generator truth: {res['truth']}; cells (translational RMSE cm/s, mean rotational error deg/s)",
             "lab ridge: every clip fitted and scored alike, strength chosen on in-sample users "
             + (f"({', '.join(res['lab']['users'])})" if has_lab else "(none in this split: not shown)"),
             "hindsight ridge: strength chosen on these users' own scores; improvised clips (where the truth "
             "names them) outside the fit, scored at zero"]
    notes += [f"ridge at {lab}: fitted on all but one of its clips for "
              + ", ".join(f"{u} ({n + 1})" for u, n in few.items()) for lab, few in res["fewer_fitted"].items() if few]
    text = [f"New user on {dataset} (split {split}): models against the user's own ridge", *_table(lines), *notes]
    if has_lab:
        rows = [["group", "context clips", "clean", "Noisy", "ratio", "added"]]
        rows += [[g, lab, _cell_text(v["clean"]), _cell_text(v["noisy"]), f"{v['ratio']:.2f}", _cell_text(v["added"])]
                 for g, by_size in res["lab"]["noise"].items() for lab, v in by_size.items()]
        text += ["", "The lab ridge on in-sample users: the Noisy column's hand noise on the scored clips "
                 "(Noisy / clean translation)", *_table(rows)]
    for name, by_group in (res.get("paired") or {}).items():
        rows = [["group", "context clips", "translation cm/s [95 %]", "rotation deg/s [95 %]"]]
        iv = lambda d: f"{d['diff']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}]"  # noqa: E731
        rows += [[g, lab, iv(v["trans"]), iv(v["rot"])] for g, by_size in by_group.items() for lab, v in by_size.items()]
        text += ["", f"New user, paired: {name} (negative: the first is better; bootstrap over target clips)",
                 *_table(rows)]
    if res.get("in_sample"):
        text += ["", "In-sample users: Matching and Noisy per context size (ratio: Noisy / Matching translation; "
                 "added: sqrt(Noisy^2 - Matching^2) per metric)"]
        rows = [["group", "context clips", "model", "Matching", "Noisy", "ratio", "added"]]
        rows += [[g, size, name, _cell_text(v["matching"]), _cell_text(v["noisy"]), f"{v['ratio']:.2f}",
                  _cell_text(v["added"])]
                 for g, by_size in res["in_sample"].items() for size, per in by_size.items() for name, v in per.items()]
        text += _table(rows)
    return "\n".join(text)


def _sizes(text: str) -> list:
    try:
        out = [None if s == "all" else int(s) for s in text.split(",")]
    except ValueError:
        raise DataError(f"--sizes takes clip counts and 'all', comma-separated, got {text!r}") from None
    if any(s is not None and s < 1 for s in out):
        raise DataError("--sizes must be >= 1")
    return out


def _lambdas(text: str) -> list:
    try:
        out = [float(v) for v in text.split(",")]
    except ValueError:
        raise DataError(f"--lambdas takes ridge strengths > 0, comma-separated, got {text!r}") from None
    if not all(v > 0 for v in out):
        raise DataError("--lambdas must be > 0")
    return out


def _pair(text: str, models: dict) -> tuple[str, str]:
    names = text.split(",")
    if len(names) != 2 or any(n not in models for n in names) or names[0] == names[1]:
        raise UsageError(f"--paired takes two different --checkpoint rows A,B (rows: {', '.join(models) or 'none'}), "
                         f"got {text!r}")
    return names[0], names[1]


def _models(entries: list[str], threads: int) -> dict:
    if not entries:
        return {}
    import torch

    from cchp.checkpoint import load_model
    from cchp.evaluation.cli import eval_checkpoints

    torch.set_num_threads(threads)
    return {row: load_model(p) for row, p in eval_checkpoints(entries).items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="any clip data set")
    ap.add_argument("--split", default="paper", help="its split (the out-sample users are the new users)")
    ap.add_argument("--checkpoint", action="append", default=[],
                    help="a model (repeatable): ROW=PATH, PATH or a folder of <row>.pt files, as cchp eval")
    add_generator_args(ap, seed_required=False)  # --seed re-runs the generator's truth (not needed for a data set
    # that carries it, nor possible for recorded data); --users, --inconsistent and --families as it was run
    ap.add_argument("--sizes", default="6,12,24,32,all", help="context clip counts ('all': all clips but a fold)")
    ap.add_argument("--lambdas", default="0.3,1,3,10,30,100", help="ridge strengths to try (the best one is shown)")
    ap.add_argument("--repeats", type=int, default=6, help="random draws of the fitted clips per size and user")
    ap.add_argument("--folds", type=int, default=6)
    ap.add_argument("--in-sample", action="store_true",
                    help="also the models' Matching and Noisy cells and the error the noise adds, per context size "
                         "(in-sample users)")
    ap.add_argument("--max-targets", type=int, default=None,
                    help="with --in-sample: cap the Matching / Noisy targets per size, as cchp eval --max-targets")
    ap.add_argument("--in-sample-users", type=int, default=None,
                    help="with --in-sample: only this many in-sample users, taken in turn from each family")
    ap.add_argument("--paired", action="append", default=[], metavar="A,B",
                    help="two --checkpoint rows: their New-user difference with a paired bootstrap (repeatable)")
    ap.add_argument("--lab-users", type=int, default=9,
                    help="in-sample users the lab ridge's strength is chosen on (0: no lab ridge)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args(argv)
    try:
        if args.repeats < 1 or args.folds < 2 or args.lab_users < 0 or (args.in_sample_users is not None
                                                                        and args.in_sample_users < 1):
            raise DataError("--repeats must be >= 1, --folds >= 2, --lab-users >= 0 and --in-sample-users >= 1")
        sizes, lambdas = _sizes(args.sizes), _lambdas(args.lambdas)
        data = load_split_data(args.dataset, args.split, need_train=False)
        models = _models(args.checkpoint, args.threads)
        pairs = [_pair(p, models) for p in args.paired]
        res = measure(data, ClipDataset(args.dataset), models, sizes, lambdas, args.repeats, args.folds,
                      generator_of(args), args.in_sample, args.max_targets, args.lab_users,
                      args.in_sample_users, pairs)
    except (DataError, UsageError) as e:
        return fail("bench_context", str(e))
    if args.json:
        from cchp.core.console import to_json

        print(to_json({"dataset": args.dataset, "split": args.split, **res}))
    else:
        print(report(res, args.dataset, args.split))
    return 0


if __name__ == "__main__":
    sys.exit(main())
