"""How far a fixed principal basis of the lagged features takes a per-user ridge, against all of them.

For each new user of a split (the out-sample users), per-user ridges of the twist on (a) all the causal
features at the ridge taps (``user_ridge.lagged_features``: 198 x 9 = 1782) and (b) their top-k
principal directions, taken from up to 400 train clips (every 3rd frame, standardised by the train
statistics): fitted on 6, 12 and 32 of the user's own-style clips (3 seeded draws each), scored on the
rest, at the best strength of 0.1 ... 100 per family, size and metric. This is the check behind
``CCHPConfig.ridge_fixed`` (docs/model.md); the data set must carry the generator's truth
(``cchp datasets synth --clips-out``, for the own-style flags and the families).

    .venv/bin/python bench/bench_ridge_basis.py data/fam fam 64,128,256
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from user_ridge import ClipSums, lagged_features  # noqa: E402 (a sibling script, not a package)

from annotate.dataset import ClipDataset  # noqa: E402
from cchp.data.split import load_split_data  # noqa: E402
from cchp.evaluation.table import errors  # noqa: E402

LAMBDAS = [0.1, 0.3, 1, 3, 10, 30, 100]
SIZES = (6, 12, 32)


def basis(data, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, std, eigenvectors largest first) of the train clips' lagged features."""
    train = list(data.train)
    rng.shuffle(train)
    S, s, n = None, None, 0
    for c in train[:400]:
        f = lagged_features(c.x, data.rate_hz)[::3]
        S = f.T @ f if S is None else S + f.T @ f
        s = f.sum(0) if s is None else s + f.sum(0)
        n += len(f)
    mu = s / n
    cov = S / n - np.outer(mu, mu)
    sd = np.sqrt(np.clip(np.diag(cov), 1e-12, None))
    w, v = np.linalg.eigh(cov / np.outer(sd, sd))
    print("variance share at k:", {k: round(float(w[::-1][:k].sum() / w.sum()), 3) for k in (64, 128, 256)})
    return mu, sd, v[:, ::-1]


def main(argv: list[str]) -> int:
    ds_path, split, ks = argv[0], argv[1], [int(k) for k in argv[2].split(",")]
    data, ds = load_split_data(ds_path, split, need_train=True), ClipDataset(ds_path)
    t0 = time.time()
    mu, sd, v = basis(data, np.random.default_rng(0))
    fam = {u: ds.users[u]["family"] for u in ds.users}
    own = {c.id: bool(ds.entries[c.id]["synthetic_own_style"]) for c in data.test_out}
    res: dict = {}
    for u in sorted({c.user for c in data.test_out}):
        clips = [c for c in data.test_out if c.user == u and own[c.id]]
        feats = [lagged_features(c.x, data.rate_hz) for c in clips]
        ys = [np.asarray(c.y, float) for c in clips]
        for k in [*ks, 0]:  # 0: all features
            fk = feats if k == 0 else [((f - mu) / sd) @ v[:, :k] for f in feats]
            sums = ClipSums(fk, ys)
            for size in SIZES:
                acc = np.zeros((len(LAMBDAS), 3))
                r = np.random.default_rng([0, len(clips)])
                for _ in range(3):
                    p = r.permutation(len(clips))
                    ridges = sums.fit(p[:size], LAMBDAS, fk, ys)
                    for i in p[size:]:
                        for j, m in enumerate(ridges):
                            acc[j] += errors(m.predict(fk[i]), ys[i])
                res.setdefault((fam[u], k, size), []).append(acc)
        print(f"{u} ({fam[u]}) done at {time.time() - t0:.0f} s", flush=True)
    print("family, k (0: all 1782 features), fitted clips: best translation cm/s (lambda), rotation deg/s (lambda)")
    for key in sorted(res):
        tot = np.sum(res[key], axis=0)
        t, rot = 100 * np.sqrt(tot[:, 0] / tot[:, 2]), np.rad2deg(tot[:, 1] / tot[:, 2])
        print(key, f"{t.min():.2f} ({LAMBDAS[t.argmin()]:g}), {rot.min():.2f} ({LAMBDAS[rot.argmin()]:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
