"""The fixed part of CCHP's ridge features: principal directions of the train clips' hand features.

The ridge read-out (:meth:`cchp.model.CCHPNet.ridge_features`) regresses a
context's twists on linear features of the frames t, t - s, ..., t - (taps - 1) s
(s the stride). Its fixed part is the top ``k`` eigenvectors of the second
moment of those lagged, normalised features over the train clips, so that a
per-context fit can reach every direction the hand moves in, whatever the
training users' maps asked for (docs/model.md, "context path").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: frames taken from each clip (every ``_EVERY``-th) and clips at most, for the moment (1782 x 1782 at 9 taps)
_EVERY = 2
_MAX_CLIPS = 400


def lagged(f: np.ndarray, taps: int, stride: int) -> np.ndarray:
    """Normalised features f (T, F) -> (T, F * taps), column ``i * taps + j`` = feature i at frame
    t - (taps - 1 - j) * stride (frames before the clip are 0, the train mean): the layout of a conv1d
    kernel (out, F, taps) with that dilation over the left-padded clip."""
    t, n = f.shape
    out = np.zeros((t, n, taps), np.float64)
    for j in range(taps):
        lag = (taps - 1 - j) * stride
        out[lag:, :, j] = f[: t - lag] if lag < t else 0.0
    return out.reshape(t, n * taps)


def ridge_basis(feats: Sequence[np.ndarray], k: int, taps: int, stride: int, seed: int = 0) -> np.ndarray:
    """Train clips' normalised features, each (T_i, F) -> the basis (k, F, taps), float32: the top-k
    eigenvectors (unit norm, sign fixed so the largest entry is positive) of the mean of z z^T over the
    clips' lagged features z (:func:`lagged`), from at most ``_MAX_CLIPS`` clips (a seeded draw), every
    ``_EVERY``-th frame."""
    if not feats:
        raise ValueError("no clips to take the ridge basis from")
    n_f = feats[0].shape[1]
    if not 1 <= k <= n_f * taps:
        raise ValueError(f"k must be in [1, {n_f * taps}], got {k}")
    idx = np.random.default_rng(seed).permutation(len(feats))[:_MAX_CLIPS]
    m = np.zeros((n_f * taps, n_f * taps))
    rows = 0
    for i in sorted(idx):
        z = lagged(np.asarray(feats[i], np.float64), taps, stride)[::_EVERY]
        m += z.T @ z
        rows += len(z)
    w, v = np.linalg.eigh(m / max(rows, 1))
    top = v[:, ::-1][:, :k].T  # (k, F * taps), largest first
    sign = np.sign(top[np.arange(k), np.abs(top).argmax(1)])
    return (top * sign[:, None]).reshape(k, n_f, taps).astype(np.float32)
