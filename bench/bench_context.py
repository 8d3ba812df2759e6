"""What a new user's context buys: Table I's New-user translation against the number of context clips.

Two figures per context size k (the New-user setting of ``cchp eval``: k random clips of the target's
own user, never the target itself):

- ``model``: a trained model's New-user cell (translational RMSE cm/s, mean rotational error deg/s),
  exactly what ``cchp eval --context-clips k`` prints in that column (``--checkpoint``);
- ``user ridge``: no training users at all. For each new user, a ridge regression fitted on k of that
  user's own-mapping clips, predicting the user's other own-mapping clips; features: the models'
  own causal features (``cchp.features``, 198 per frame) at the ridge read-out's taps (t, t - 3, ...,
  t - 24 frames), standardised on the fitted clips. It is given two advantages no model has: the
  generator's truth leaves the improvised clips out of the fit and scores them at zero twist (their
  best answer, see ``bench_floor.py``), and each k reports the best ridge strength of ``--lambdas``
  chosen on these very clips. ``all`` fits on all own clips but one fold (``--folds``).

The ridge's curve says how many of a new user's own clips a linear read-out of these features needs
for a given New-user error (``--target``, default 2.11 cm/s: half of motion cloning's on the 15-user
set of seed 0, docs/model.md); the model's curve says what its transfer from the training users is
worth at each size. ``cchp context new-user`` records 32 clips in its five minutes.

    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --checkpoint models/cchp.pt
    .venv/bin/python bench/bench_context.py data/synth15 --seed 0 --sizes 6,12,32   # the ridge alone
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from annotate.dataset import ClipDataset
from cchp.data import load_split_data
from cchp.core.errors import DataError
from cchp.evaluate import EvalConfig, cases, predict_cases, setting_cells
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


class ClipSums:
    """One user's clips as sufficient statistics, so that any subset is fitted and scored without
    revisiting its rows: per clip, n, sum f, sum f f^T, sum f y^T, sum y, sum |y|^2 (f the features,
    y the translation twist in m/s)."""

    def __init__(self, feats: list, ys: list) -> None:
        self.n = np.array([len(f) for f in feats], float)
        self.s = np.stack([f.sum(0) for f in feats])
        self.S = np.stack([f.T @ f for f in feats])
        self.C = np.stack([f.T @ y for f, y in zip(feats, ys)])
        self.sy = np.stack([y.sum(0) for y in ys])
        self.yy = np.array([(y ** 2).sum() for y in ys])

    def __len__(self) -> int:
        return len(self.n)

    def _sum(self, idx) -> tuple:
        return self.n[idx].sum(), self.s[idx].sum(0), self.S[idx].sum(0), self.C[idx].sum(0), \
            self.sy[idx].sum(0), self.yy[idx].sum()

    def sq_error(self, fit, test, lam: float) -> tuple[float, float]:
        """Ridge of y on the features standardised on the ``fit`` clips (plus an unpenalised intercept),
        scored on the ``test`` clips: (summed squared error (m/s)^2, steps)."""
        n, s, S, C, sy, _ = self._sum(fit)
        mu = s / n
        d = 1.0 / np.sqrt(np.clip(np.diag(S) / n - mu ** 2, 0, None) + 1e-12)
        G = d[:, None] * (S - n * np.outer(mu, mu)) * d[None, :]
        b = sy / n
        w = np.linalg.solve(G / n + lam * np.eye(len(G)), d[:, None] * (C - np.outer(mu, sy)) / n)
        nt, st, St, Ct, syt, yyt = self._sum(test)
        # test sums in the fit's standardisation: z = d (f - mu); r = y - b
        zz = d[:, None] * (St - np.outer(mu, st) - np.outer(st, mu) + nt * np.outer(mu, mu)) * d[None, :]
        zr = d[:, None] * (Ct - np.outer(mu, syt) - np.outer(st - nt * mu, b))
        rr = yyt - 2 * b @ syt + nt * b @ b
        return float(rr - 2 * np.sum(w * zr) + np.sum(w * (zz @ w))), float(nt)


def user_ridge_curve(users: dict, sizes: list, lambdas: list, repeats: int, folds: int, seed: int = 0) -> dict:
    """{size: (total RMSE cm/s, best lambda, {user: own-clip RMSE cm/s})} for ``users`` = {user: (a
    function returning the ClipSums of the user's own-mapping clips, improvised sum of squares, improvised
    steps)}; size None = all clips but one of ``folds``. One user's sums are held at a time (about 25 MB
    a clip)."""
    acc: dict = {}  # (size, lam) -> [sum sq, steps, {user: rmse}]
    for u, (make_sums, imp_sq, imp_n) in users.items():
        sums = make_sums()
        m = len(sums)
        for size in sizes:
            rng = np.random.default_rng([seed, m])
            if size is None:
                splits = [(np.setdiff1d(np.arange(m), f), f) for f in np.array_split(rng.permutation(m), folds)]
            else:
                splits = [(p[:size], p[size:]) for p in (rng.permutation(m) for _ in range(repeats))]
            for lam in lambdas:
                sq, n = np.sum([sums.sq_error(fit, test, lam) for fit, test in splits], axis=0)
                a = acc.setdefault((size, lam), [0.0, 0.0, {}])
                a[0] += sq / n * sums.n.sum() + imp_sq  # each own step weighs once, whatever the repeats
                a[1] += sums.n.sum() + imp_n
                a[2][u] = 100 * np.sqrt(sq / n)
        del sums
    out = {}
    for size in sizes:
        best = min((100 * np.sqrt(acc[size, lam][0] / acc[size, lam][1]), lam) for lam in lambdas)
        out[size] = (best[0], best[1], acc[size, best[1]][2])
    return out


def model_cell(model, data, k: int) -> tuple[float, float]:
    """The model's New-user cell with k context clips (cm/s, deg/s), as ``cchp eval --context-clips k``."""
    items = cases(data, EvalConfig(context_clips=k))["new_user"]
    cell, _ = setting_cells(items, predict_cases(model, items))
    return cell["trans_rmse_cm_s"], cell["rot_err_deg_s"]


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="clip data set derived from `cchp datasets synth` recordings")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--seed", type=int, required=True, help="the generator seed the recordings were made with")
    ap.add_argument("--users", type=int, default=15, help="the generator's --users")
    ap.add_argument("--checkpoint", help="a CCHP / RANP checkpoint for the model's figures")
    ap.add_argument("--sizes", default="6,12,24,32,all", help="context clip counts ('all': all own clips but a fold)")
    ap.add_argument("--lambdas", default="0.3,1,3,10,30,100", help="ridge strengths to try (the best one is shown)")
    ap.add_argument("--repeats", type=int, default=6, help="random draws of the fitted clips per size and user")
    ap.add_argument("--folds", type=int, default=6)
    ap.add_argument("--target", type=float, default=2.11, help="New-user translational RMSE to reach (cm/s)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        sizes = _sizes(args.sizes)
        lambdas = _lambdas(args.lambdas)
        data = load_split_data(args.dataset, args.split)
        if not data.test_out:
            raise DataError(f"split {args.split!r} has no out-sample (New-user) clips")
        own, cue = generator_truth(ClipDataset(args.dataset), data.test_out, args.seed, args.users)
        model = None
        if args.checkpoint:
            import torch

            from cchp.checkpoint import load_model

            torch.set_num_threads(args.threads)
            model = load_model(args.checkpoint)
            if not model.uses_context:
                raise DataError(f"{args.checkpoint} reads no context (MC / LSTM): its cell does not depend on k")
    except DataError as e:
        return fail("bench_context", str(e))
    users, n_own = {}, {}
    for u in sorted({c.user for c in data.test_out}):
        clips = [c for c in data.test_out if c.user == u]
        mine = [c for c in clips if own[u][cue[c.id]]]
        imp = [np.asarray(c.y, np.float64)[:, :3] for c in clips if not own[u][cue[c.id]]]
        users[u] = (lambda mine=mine: ClipSums([lagged_features(c.x, data.rate_hz) for c in mine],
                                               [np.asarray(c.y, np.float64)[:, :3] for c in mine]),
                    float(sum((y ** 2).sum() for y in imp)), int(sum(len(y) for y in imp)))
        n_own[u] = len(mine)
    biggest = min(n_own.values()) - 1
    if any(s is not None and s > biggest for s in sizes):
        return fail("bench_context", f"--sizes up to {biggest} here (a user's own clips minus one to predict)")
    curve = user_ridge_curve(users, sizes, lambdas, args.repeats, args.folds)
    print(f"New user on {args.dataset} (split {args.split}), target {args.target:.2f} cm/s")
    print(f"{'context clips':>13}  {'model (cm/s, deg/s)':>20}  {'user ridge cm/s':>15}  {'lambda':>6}  per user (ridge)")
    for size in sizes:
        total, lam, per = curve[size]
        cell = "" if model is None or size is None else "({:.2f}, {:.3f})".format(*model_cell(model, data, size))
        label = f"all - 1/{args.folds}" if size is None else str(size)
        print(f"{label:>13}  {cell:>20}  {total:>15.2f}  {lam:>6g}  " + " ".join(f"{u} {e:.2f}" for u, e in per.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
