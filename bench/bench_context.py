"""What a new user's context buys, on any clip data set: trained models' New-user cells against a per-user
ridge, per context size and per style family.

For each context size k (``--sizes``, default 6, 12, 24, 32 and ``all``) and each group of the split's
out-sample users (``all``, and one group per style family where the generator's truth names one), both
Table I metrics (translational RMSE cm/s, mean rotational error deg/s):

- ``model``: each ``--checkpoint``'s New-user cell (ROW=PATH, PATH or a folder of <row>.pt files, as
  ``cchp eval``), exactly what ``cchp eval --context-clips k`` puts in that column, restricted to the
  group's users: k random clips of the target's own user as context, never the target (a user with fewer
  other clips gets all of them; ``all``: every other clip);
- ``ridge``: no training users at all. For each new user, a ridge regression of the twist (6 outputs)
  fitted on k of that user's own clips, predicting the user's other clips; features: the models' own
  causal features (``cchp.features``, 198 per frame) at the ridge read-out's taps (t, t - 3, ...,
  t - 24 frames), standardised on the fitted clips, plus an unpenalised intercept. ``--repeats`` random
  draws of the k fitted clips per user and size, each user's scored steps weighed once whatever the
  repeats; ``all`` fits on all clips but one fold of ``--folds``. A user with k or fewer clips is fitted
  on all but one (the notes name them). It is given an advantage no model has: for each size and metric,
  the best ridge strength of ``--lambdas`` chosen on these very clips, for each group (all users, each
  family) on its own users.

The generator's truth is used only where it exists: a data set written straight from the simulation
(``cchp datasets synth --clips-out``) carries each clip's own-or-improvised flag (``synthetic_own_style``)
and each user's ``family``; for a data set derived from ``cchp datasets synth`` recordings, ``--seed``
(and ``--users``) re-run the generator to find them. With the truth, the improvised clips (performed with a random mapping, see
``bench_floor.py``) are left out of the ridge's fit and scored at zero twist, their best answer (a second
advantage). Without it (a lab's own data, or no ``--seed``), every clip is fitted and scored alike and
there is one group, ``all``.

    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --checkpoint models/cchp.pt
    .venv/bin/python bench/bench_context.py data/lab --split all_new --checkpoint models --sizes 6,32
    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --sizes 6,12,32 --json   # the ridge alone
    .venv/bin/python bench/bench_context.py data/fam --split fam --checkpoint models --sizes 6,12,24,32 --in-sample

With ``--in-sample``, the context-reading models' Matching and Noisy cells too, per context size and family
(the in-sample users), with the ratio Noisy / Matching in translation.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from annotate.dataset import ClipDataset
from cchp.core.errors import DataError, UsageError
from cchp.data import load_split_data
from cchp.evaluate import EvalConfig, cases, errors, predict_cases
from cchp.features import clip_features
from cchp.model import CCHPConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_floor import fail, generator_truth  # noqa: E402 (a sibling script, not a package)

#: the ridge read-out's taps (frames back) of the default CCHP
TAPS = tuple(range(0, CCHPConfig().ridge_reach, CCHPConfig().ridge_stride))


def lagged_features(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """Keypoints (n, 21, 3) m -> (n, 198 * len(TAPS)) causal features at the taps (frames before the
    clip repeat its first frame)."""
    f = clip_features(np.asarray(x, np.float32), rate_hz).astype(np.float64)
    idx = np.arange(f.shape[0])
    return np.concatenate([f[np.clip(idx - k, 0, None)] for k in TAPS], axis=1)


@dataclass(frozen=True)
class Ridge:
    """A fitted ridge: features standardised by ``mu`` (D,) and ``d`` (D,) (1 / std), weights ``w`` (D, 6),
    intercept ``b`` (6,); twists in m/s, rad/s."""

    mu: np.ndarray
    d: np.ndarray
    w: np.ndarray
    b: np.ndarray

    def predict(self, f: np.ndarray) -> np.ndarray:
        """Features (n, D) -> twists (n, 6)."""
        return ((f - self.mu) * self.d) @ self.w + self.b


class ClipSums:
    """One user's clips as sufficient statistics, so that any subset is fitted without revisiting its rows:
    per clip, n, sum f, sum f f^T, sum f y^T, sum y (f the features, y the twist (6) in m/s, rad/s)."""

    def __init__(self, feats: list, ys: list) -> None:
        self.n = np.array([len(f) for f in feats], float)
        self.s = np.stack([f.sum(0) for f in feats])
        self.S = np.stack([f.T @ f for f in feats])
        self.C = np.stack([f.T @ y for f, y in zip(feats, ys)])
        self.sy = np.stack([y.sum(0) for y in ys])

    def __len__(self) -> int:
        return len(self.n)

    def fit(self, idx, lambdas: list, feats: list | None = None, ys: list | None = None) -> list[Ridge]:
        """The ridge of y on the features standardised on the clips ``idx`` (plus an unpenalised intercept)
        for each strength of ``lambdas``: argmin mean |y - b - z w|^2 + lam |w|^2. Given the clips' rows
        (``feats``, ``ys``, as at construction) and fewer fitted rows than features, it solves the same
        problem in its dual form (rows x rows instead of features x features)."""
        n, s, S, C, sy = self.n[idx].sum(), self.s[idx].sum(0), self.S[idx].sum(0), self.C[idx].sum(0), \
            self.sy[idx].sum(0)
        mu = s / n
        d = 1.0 / np.sqrt(np.clip(np.diag(S) / n - mu ** 2, 0, None) + 1e-12)
        b = sy / n
        if feats is not None and ys is not None and n < len(mu):
            z = np.concatenate([(feats[i] - mu) * d for i in idx])
            r = np.concatenate([ys[i] for i in idx]) - b
            k, eye = z @ z.T / n, np.eye(len(z))
            return [Ridge(mu, d, z.T @ np.linalg.solve(k + lam * eye, r / n), b) for lam in lambdas]
        G = d[:, None] * (S - n * np.outer(mu, mu)) * d[None, :] / n
        rhs = d[:, None] * (C - np.outer(mu, sy)) / n
        eye = np.eye(len(G))
        return [Ridge(mu, d, np.linalg.solve(G + lam * eye, rhs), b) for lam in lambdas]


@dataclass
class UserClips:
    """One new user's clips for the ridge: ``feats`` (n_i, D) and ``ys`` (n_i, 6) of the clips it fits and
    scores, and the summed zero-twist errors of the improvised clips (scored at zero): squared
    translation (m/s)^2, rotation norms (rad/s), steps."""

    feats: list
    ys: list
    zero: np.ndarray


def _score(ridges: list[Ridge], feats: list, ys: list) -> np.ndarray:
    """(len(ridges), 3): summed squared translation error, summed rotation error norm, steps, over clips."""
    out = np.zeros((len(ridges), 3))
    for f, y in zip(feats, ys):
        for j, r in enumerate(ridges):
            out[j] += errors(r.predict(f), y)
    return out


def user_ridge(user: UserClips, sizes: list, lambdas: list, repeats: int, folds: int, seed: int = 0
               ) -> tuple[dict, dict]:
    """({size: (len(lambdas), 3) error sums}, {size: clips fitted}) of one user: the summed errors (as
    :func:`_score`) with each scored step of the user weighed once whatever the repeats, the improvised clips
    added at zero twist; size None = all clips but one of ``folds``. A size of at least the user's clips is
    fitted on all but one."""
    sums = ClipSums(user.feats, user.ys)
    m = len(sums)
    steps = float(sums.n.sum())
    out, fitted = {}, {}
    for size in sizes:
        rng = np.random.default_rng([seed, m])
        if size is None:
            splits = [(np.setdiff1d(np.arange(m), f), f) for f in np.array_split(rng.permutation(m), min(folds, m))]
        else:
            k = min(size, m - 1)
            splits = [(p[:k], p[k:]) for p in (rng.permutation(m) for _ in range(repeats))]
        acc = np.zeros((len(lambdas), 3))
        for fit, test in splits:
            acc += _score(sums.fit(fit, lambdas, user.feats, user.ys), [user.feats[i] for i in test],
                          [user.ys[i] for i in test])
        acc[:, :2] *= steps / acc[:, 2:3]
        acc[:, 2] = steps
        out[size] = acc + user.zero
        fitted[size] = len(splits[0][0])
    return out, fitted


def cell(e: np.ndarray) -> dict:
    """Summed errors (squared translation, rotation norms, steps) -> a Table I cell (cm/s, deg/s)."""
    return {"trans_rmse_cm_s": float(100 * np.sqrt(e[0] / e[2])), "rot_err_deg_s": float(np.rad2deg(e[1] / e[2])),
            "n_steps": int(e[2])}


def model_sums(model, data, k: int, setting: str = "new_user", max_targets: int | None = None
               ) -> dict[str, np.ndarray]:
    """{user: summed errors (as :func:`_score`)} of the model's targets of one Table I ``setting`` with k
    context clips, as ``cchp eval --context-clips k`` (``max_targets``: its cap on targets per setting)."""
    items = cases(data, EvalConfig(context_clips=k, long_context_clips=None, max_targets=max_targets))[setting]
    out: dict[str, np.ndarray] = {}
    for (t, _, _), p in zip(items, predict_cases(model, items)):
        out[t.user] = out.get(t.user, np.zeros(3)) + errors(p, t.y)
    return out


def style_truth(ds: ClipDataset, clips: list, seed: int | None, n_users: int) -> tuple[dict | None, dict, str]:
    """The generator's truth where it exists: ({clip id: performed with the user's own mapping} or None,
    {user: family} (empty without), where it came from)."""
    entries = [ds.entries[c.id] for c in clips]
    users = sorted({c.user for c in clips})
    if all("synthetic_own_style" in e for e in entries):
        own = {c.id: bool(e["synthetic_own_style"]) for c, e in zip(clips, entries)}
        fams = {u: str(ds.users[u]["family"]) for u in users if "family" in ds.users.get(u, {})}
        return own, (fams if len(fams) == len(users) else {}), "the data set's own flags"
    if seed is None:
        hint = "; the users are synthetic: --seed re-runs the generator" if any(
            str(ds.users.get(u, {}).get("synthetic")).lower() == "true" for u in users) else ""
        return None, {}, f"none (every clip fitted and scored alike{hint})"
    from collect.synth.users import sample_users

    flags, cue = generator_truth(ds, clips, seed, n_users)
    fams = {s.id: s.family for s in sample_users(n_users, seed)}
    return {c.id: flags[c.user][cue[c.id]] for c in clips}, {u: fams[u] for u in users if u in fams}, \
        f"the generator re-run (seed {seed}, {n_users} users)"


def user_clips(clips: list, own: dict | None, rate_hz: float) -> UserClips:
    """One user's clips: the own-mapping ones (all without truth) as features and twists, the rest as the
    zero-twist sums."""
    mine = [c for c in clips if own is None or own[c.id]]
    zero = np.sum([errors(np.zeros_like(c.y), c.y) for c in clips if own is not None and not own[c.id]] or
                  [np.zeros(3)], axis=0)
    return UserClips([lagged_features(c.x, rate_hz) for c in mine], [np.asarray(c.y, np.float64) for c in mine],
                     np.asarray(zero, float))


def in_sample_rows(data, models: dict, sizes: list, family: dict, max_targets: int | None) -> dict:
    """{group: {size: {model: {"matching", "noisy": cells, "ratio": noisy / matching translation}}}} of the
    context-reading models on the in-sample users (Matching: a context of k of the user's train clips, one of
    them the target's motion; Noisy: the same with noise on the target's hand), groups as New user's."""
    users = sorted({c.user for c in data.test_in})
    groups = {"all": users, **{f: [u for u in users if family.get(u) == f]
                               for f in sorted({family[u] for u in users if u in family})}}
    out: dict = {}
    for name, m in models.items():
        if not m.uses_context:
            continue
        for s in (x for x in sizes if x is not None):
            per = {st: model_sums(m, data, s, st, max_targets) for st in ("matching", "noisy")}
            for g, us in groups.items():
                cells = {st: cell(np.sum([per[st].get(u, np.zeros(3)) for u in us], axis=0)) for st in per}
                cells["ratio"] = cells["noisy"]["trans_rmse_cm_s"] / max(cells["matching"]["trans_rmse_cm_s"], 1e-9)
                out.setdefault(g, {}).setdefault(str(s), {})[name] = cells
    return out


def measure(data, ds: ClipDataset, models: dict, sizes: list, lambdas: list, repeats: int, folds: int,
            seed: int | None, n_users: int, in_sample: bool = False, max_targets: int | None = None) -> dict:
    """The comparison as a JSON-able dict (see :func:`report`); with ``in_sample``, also the models'
    Matching and Noisy cells per context size (:func:`in_sample_rows`)."""
    if not data.test_out:
        raise DataError(f"split {data.split.name!r} has no out-sample (New-user) clips")
    own, family, source = style_truth(ds, data.test_out, seed, n_users)
    by_user = {u: [c for c in data.test_out if c.user == u] for u in sorted({c.user for c in data.test_out})}
    ridge, fitted = {}, {}
    for u, clips in by_user.items():  # one user's sums at a time (about 25 MB a clip)
        uc = user_clips(clips, own, data.rate_hz)
        if len(uc.feats) < 2:
            raise DataError(f"user {u} has {len(uc.feats)} clips to fit and score (needs 2 or more)")
        ridge[u], fitted[u] = user_ridge(uc, sizes, lambdas, repeats, folds)
    biggest = max(len(c) for c in by_user.values())
    msums = {name: {s: model_sums(m, data, biggest if s is None else s) for s in
                    (sizes if m.uses_context else sizes[:1])} for name, m in models.items()}
    groups = {"all": list(by_user), **{f: [u for u in by_user if family[u] == f] for f in sorted(set(family.values()))}}
    label = {s: f"all - 1/{folds}" if s is None else str(s) for s in sizes}
    out = {"truth": source, "families": family, "lambdas": {}, "groups": {}, "fewer_fitted": {},
           "per_user_ridge": {u: {} for u in by_user}}
    for s in sizes:
        if s is not None:
            out["fewer_fitted"][label[s]] = {u: fitted[u][s] for u in by_user if fitted[u][s] < s}
        for g, users in groups.items():
            total = np.sum([ridge[u][s] for u in users], axis=0)
            bt, br = int(np.argmin(total[:, 0] / total[:, 2])), int(np.argmin(total[:, 1] / total[:, 2]))
            best = lambda e: cell(np.array([e[bt, 0], e[br, 1], e[0, 2]]))  # noqa: E731 (each metric at its best)
            out["lambdas"].setdefault(g, {})[label[s]] = {"trans": lambdas[bt], "rot": lambdas[br]}
            if g == "all":
                for u in by_user:
                    out["per_user_ridge"][u][label[s]] = best(ridge[u][s])
            row = {"users": users, "ridge": best(total),
                   "models": {name: cell(np.sum([per[s if s in per else sizes[0]][u] for u in users], axis=0))
                              for name, per in msums.items()}}
            out["groups"].setdefault(g, {})[label[s]] = row
    if in_sample and data.test_in:
        _, fam_in, _ = style_truth(ds, data.test_in, seed, n_users)
        out["in_sample"] = in_sample_rows(data, models, sizes, fam_in, max_targets)
    return out


def report(res: dict, dataset: str, split: str) -> str:
    """The comparison as a plain-text table: one line per (group, context size)."""
    names = list(next(iter(next(iter(res["groups"].values())).values()))["models"])
    head = ["group", "users", "context clips", *names, "user ridge", "lambda (T, R)"]
    lines = []
    for g, by_size in res["groups"].items():
        for lab, row in by_size.items():
            c = lambda x: f"({x['trans_rmse_cm_s']:.2f}, {x['rot_err_deg_s']:.3f})"  # noqa: E731
            lam = res["lambdas"][g][lab]
            lines.append([g, str(len(row["users"])), lab, *(c(row["models"][n]) for n in names), c(row["ridge"]),
                          f"({lam['trans']:g}, {lam['rot']:g})"])
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head))]
    fmt = lambda cols: "  ".join(v.rjust(w) for v, w in zip(cols, widths))  # noqa: E731
    notes = [f"generator truth: {res['truth']}; cells (translational RMSE cm/s, mean rotational error deg/s)"]
    notes += [f"ridge at {lab}: fitted on all but one of its clips for "
              + ", ".join(f"{u} ({n + 1})" for u, n in few.items()) for lab, few in res["fewer_fitted"].items() if few]
    text = [f"New user on {dataset} (split {split}): models against the user's own ridge", fmt(head),
            *(fmt(x) for x in lines), *notes]
    if res.get("in_sample"):
        text += ["", "In-sample users: Matching and Noisy per context size (Noisy / Matching translation)"]
        c = lambda x: f"({x['trans_rmse_cm_s']:.2f}, {x['rot_err_deg_s']:.3f})"  # noqa: E731
        rows = [["group", "context clips", "model", "Matching", "Noisy", "ratio"]]
        rows += [[g, size, name, c(v["matching"]), c(v["noisy"]), f"{v['ratio']:.2f}"]
                 for g, by_size in res["in_sample"].items() for size, per in by_size.items() for name, v in per.items()]
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        text += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows]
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


def _models(entries: list[str], threads: int) -> dict:
    if not entries:
        return {}
    import torch

    from cchp.checkpoint import load_model
    from cchp.cli_model import eval_checkpoints

    torch.set_num_threads(threads)
    return {row: load_model(p) for row, p in eval_checkpoints(entries).items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="any clip data set")
    ap.add_argument("--split", default="paper", help="its split (the out-sample users are the new users)")
    ap.add_argument("--checkpoint", action="append", default=[],
                    help="a model (repeatable): ROW=PATH, PATH or a folder of <row>.pt files, as cchp eval")
    ap.add_argument("--seed", type=int, default=None,
                    help="the generator seed of `cchp datasets synth` recordings, to re-run the generator's truth "
                         "(not needed for a data set that carries it, nor possible for recorded data)")
    ap.add_argument("--users", type=int, default=15, help="the generator's --users (with --seed)")
    ap.add_argument("--sizes", default="6,12,24,32,all", help="context clip counts ('all': all clips but a fold)")
    ap.add_argument("--lambdas", default="0.3,1,3,10,30,100", help="ridge strengths to try (the best one is shown)")
    ap.add_argument("--repeats", type=int, default=6, help="random draws of the fitted clips per size and user")
    ap.add_argument("--folds", type=int, default=6)
    ap.add_argument("--in-sample", action="store_true",
                    help="also the models' Matching and Noisy cells per context size (in-sample users)")
    ap.add_argument("--max-targets", type=int, default=None,
                    help="with --in-sample: cap the Matching / Noisy targets per size, as cchp eval --max-targets")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args(argv)
    try:
        if args.repeats < 1 or args.folds < 2:
            raise DataError("--repeats must be >= 1 and --folds >= 2")
        sizes, lambdas = _sizes(args.sizes), _lambdas(args.lambdas)
        data = load_split_data(args.dataset, args.split, need_train=False)
        models = _models(args.checkpoint, args.threads)
        res = measure(data, ClipDataset(args.dataset), models, sizes, lambdas, args.repeats, args.folds,
                      args.seed, args.users, args.in_sample, args.max_targets)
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
