"""Batched linear Kalman filter and Rauch-Tung-Striebel smoother (numpy only).

:func:`rts_smooth` has the meaning of filterpy's ``KalmanFilter.batch_filter``
(predict, then update, at every step) followed by ``KalmanFilter.rts_smoother``:

- forward: ``x = F x``, ``P = F P F' + Q``; then, where a measurement exists,
  ``K = P H' inv(H P H' + R)``, ``x += K (z - H x)`` and the Joseph-form
  ``P = (I - K H) P (I - K H)' + K R K'``;
- backward: ``Pp = F P_k F' + Q``, ``C = P_k F' inv(Pp)``,
  ``x_k += C (x_{k+1} - F x_k)``, ``P_k += C (P_{k+1} - Pp) C'`` with the
  step-``k+1`` transition.

The speed comes from the batch axis: ``b`` independent series that share one
model run through one loop over time, each step a handful of stacked
``(b, dim, dim)`` matrix products. A row of ``zs`` that holds any NaN is a
missed measurement (predict only), which is filterpy's ``None``.

The model builders :func:`constant_velocity` and :func:`constant_acceleration`
make the usual kinematic models of one scalar coordinate, with the process
noise of a continuous white-noise acceleration (resp. jerk) of spectral
density ``q`` (filterpy's ``Q_continuous_white_noise``) and measurement
variance ``r``.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from cchp.core.errors import DataError


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A linear Gaussian state-space model: ``F`` (dim_x, dim_x), ``H`` (dim_z, dim_x),
    ``Q`` (dim_x, dim_x), ``R`` (dim_z, dim_z), prior ``x0`` (dim_x,) and ``P0`` (dim_x, dim_x)."""

    F: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    x0: np.ndarray
    P0: np.ndarray

    def __post_init__(self) -> None:
        for name in ("F", "H", "Q", "R", "x0", "P0"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        dx, dz = self.F.shape[-1], self.H.shape[0]
        want = {"F": (dx, dx), "H": (dz, dx), "Q": (dx, dx), "R": (dz, dz), "x0": (dx,), "P0": (dx, dx)}
        for name, shape in want.items():
            if getattr(self, name).shape != shape:
                raise DataError(f"model {name} has shape {getattr(self, name).shape}, expected {shape}")

    def smooth(self, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`rts_smooth` of ``zs`` (n, dim_z) or (b, n, dim_z) under this model."""
        return rts_smooth(zs, self.F, self.H, self.Q, self.R, self.x0, self.P0)


def _kinematic(order: int, dt: float, q: float, r: float, p0: float) -> LinearModel:
    if not (dt > 0 and q > 0 and r > 0 and p0 > 0):
        raise DataError(f"kinematic model needs dt, q, r, p0 > 0 (got {dt}, {q}, {r}, {p0})")
    dim = order + 1
    F = np.zeros((dim, dim))
    for i in range(dim):
        for j in range(i, dim):
            F[i, j] = dt ** (j - i) / factorial(j - i)
    # Q_ij = q * dt^(2*order+1-i-j) / ((order-i)! (order-j)! (2*order+1-i-j))
    Q = np.empty((dim, dim))
    for i in range(dim):
        for j in range(dim):
            p = 2 * order + 1 - i - j
            Q[i, j] = q * dt**p / (factorial(order - i) * factorial(order - j) * p)
    H = np.zeros((1, dim))
    H[0, 0] = 1.0
    return LinearModel(F, H, Q, np.array([[r]]), np.zeros(dim), np.eye(dim) * p0)


def constant_velocity(dt: float, q: float, r: float, p0: float = 1e4) -> LinearModel:
    """State (position, velocity) of one coordinate sampled every ``dt`` s.

    ``q``: white-noise acceleration spectral density [unit^2 / s^3];
    ``r``: measurement variance [unit^2]; ``p0``: diffuse prior variance.
    """
    return _kinematic(1, dt, q, r, p0)


def constant_acceleration(dt: float, q: float, r: float, p0: float = 1e4) -> LinearModel:
    """State (position, velocity, acceleration); ``q``: white-noise jerk density [unit^2 / s^5]."""
    return _kinematic(2, dt, q, r, p0)


def _per_step(M: np.ndarray, n: int, dim: int, name: str) -> np.ndarray:
    """(dim, dim) or (n, dim, dim) -> (n, dim, dim) view."""
    M = np.asarray(M, dtype=float)
    if M.shape == (dim, dim):
        return np.broadcast_to(M, (n, dim, dim))
    if M.shape == (n, dim, dim):
        return M
    raise DataError(f"{name} must be ({dim}, {dim}) or ({n}, {dim}, {dim}), got {M.shape}")


def rts_smooth(zs: np.ndarray, F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray,
               x0: np.ndarray, P0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kalman filter + RTS smoother of ``zs``; returns smoothed ``(xs, Ps)``.

    zs: (n, dim_z) or (b, n, dim_z); a row with any NaN is a missed measurement.
    F, Q: (dim_x, dim_x) or per step (n, dim_x, dim_x) (``F[k]`` maps step k-1 to k;
    ``F[0]`` maps the prior to step 0). H: (dim_z, dim_x); R: (dim_z, dim_z).
    x0: (dim_x,) or (b, dim_x) prior mean; P0: (dim_x, dim_x) or (b, dim_x, dim_x).
    Returns xs (n, dim_x) and Ps (n, dim_x, dim_x), with a leading b axis when
    ``zs`` has one. Units are those of the inputs.
    """
    zs = np.asarray(zs, dtype=float)
    batched = zs.ndim == 3
    if zs.ndim == 2:
        zs = zs[None]
    if zs.ndim != 3 or zs.shape[1] < 1:
        raise DataError(f"zs must be (n, dim_z) or (b, n, dim_z) with n >= 1, got {np.shape(zs)}")
    b, n, dz = zs.shape
    H, R = np.asarray(H, dtype=float), np.asarray(R, dtype=float)
    dx = H.shape[-1]
    if H.shape != (dz, dx) or R.shape != (dz, dz):
        raise DataError(f"H must be ({dz}, dim_x) and R ({dz}, {dz}), got {H.shape} and {R.shape}")
    Fs, Qs = _per_step(F, n, dx, "F"), _per_step(Q, n, dx, "Q")
    xs, Ps = _smooth(zs, Fs, H, np.broadcast_to(Qs, (b, n, dx, dx)), np.broadcast_to(R, (b, dz, dz)), x0, P0)
    return (xs, Ps) if batched else (xs[0], Ps[0])


def rts_smooth_each(zs: np.ndarray, F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray,
                    x0: np.ndarray, P0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rts_smooth` of ``b`` series that share ``F`` (dim_x, dim_x) and ``H`` but each have
    their own process and measurement noise: ``Q`` (b, dim_x, dim_x), ``R`` (b, dim_z, dim_z).

    Equal to calling :func:`rts_smooth` once per series, at the cost of one call
    (series with equal noise and missing-measurement pattern share their covariances).
    zs: (b, n, dim_z); returns xs (b, n, dim_x) and Ps (b, n, dim_x, dim_x).
    """
    zs = np.asarray(zs, dtype=float)
    if zs.ndim != 3 or zs.shape[1] < 1:
        raise DataError(f"zs must be (b, n, dim_z) with n >= 1, got {zs.shape}")
    b, n, dz = zs.shape
    H = np.asarray(H, dtype=float)
    dx = H.shape[-1]
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    if H.shape != (dz, dx) or Q.shape != (b, dx, dx) or R.shape != (b, dz, dz):
        raise DataError(f"need H ({dz}, dim_x), Q ({b}, {dx}, {dx}), R ({b}, {dz}, {dz}); got "
                        f"{H.shape}, {Q.shape}, {R.shape}")
    return _smooth(zs, _per_step(F, n, dx, "F"), H, np.broadcast_to(Q[:, None], (b, n, dx, dx)), R, x0, P0)


def _smooth(zs, Fs, H, Qb, Rb, x0, P0):
    """Core: zs (b, n, dz); Fs (n, dx, dx); Qb (b, n, dx, dx); Rb (b, dz, dz)."""
    b, n, _ = zs.shape
    dx = H.shape[1]
    x0 = np.broadcast_to(np.asarray(x0, dtype=float), (b, dx))
    P0 = np.broadcast_to(np.asarray(P0, dtype=float), (b, dx, dx))
    seen = ~np.any(np.isnan(zs), axis=2)  # (b, n)
    # Covariances depend only on the noise, the prior and which steps were
    # measured: run them once per distinct combination and share them.
    index: dict[bytes, int] = {}
    group = np.array([index.setdefault(seen[i].tobytes() + P0[i].tobytes() + Qb[i, 0].tobytes()
                                       + Rb[i].tobytes(), len(index)) for i in range(b)])
    first = np.array([int(np.flatnonzero(group == g)[0]) for g in range(len(index))])
    Qg = np.broadcast_to(Qb[first, :1] if Qb.strides[1] == 0 else Qb[first], (first.size, n, dx, dx))
    Pp, Pf, K = _forward_cov(seen[first], Fs, H, Qg, Rb[first], P0[first])
    C = Pf[:, :-1] @ np.swapaxes(Fs[1:], 1, 2) @ np.linalg.inv(Pp[:, 1:])  # (g, n-1, dx, dx)
    Ps = _backward_cov(Pf, Pp, C)[group]
    Kb = K[group] * seen[:, :, None, None]  # zero gain where no measurement
    xf, xp = _forward_mean(np.where(seen[..., None], zs, 0.0), Fs, H, Kb, x0)
    return _backward_mean(xf, xp, C[group]), Ps


def _forward_cov(seen, Fs, H, Qs, R, P):
    """Prior and posterior covariances (g, n, dx, dx) and gains (g, n, dx, dz) of each group;
    ``Qs`` (g, n, dx, dx), ``R`` (g, dz, dz).

    With a time-invariant model, once a run of equally-masked steps has reached
    the filter's steady state (posterior unchanged to 1e-15 relative) the rest
    of the run is filled with that state instead of being recomputed.
    """
    g, n = seen.shape
    dx, dz = H.shape[1], H.shape[0]
    Pp = np.empty((g, n, dx, dx))
    Pf = np.empty((g, n, dx, dx))
    K = np.zeros((g, n, dx, dz))
    eye, HT = np.eye(dx), H.T
    invariant = Fs.strides[0] == 0 and Qs.strides[1] == 0
    change = np.flatnonzero(np.any(seen[:, 1:] != seen[:, :-1], axis=0)) + 1  # mask changes at these steps
    k = 0
    while k < n:
        Fk = Fs[k]
        P = Fk @ P @ Fk.T + Qs[:, k]
        Pp[:, k] = P
        PHT = P @ HT
        Kk = PHT @ np.linalg.inv(H @ PHT + R)
        IKH = eye - Kk @ H
        Pu = IKH @ P @ np.swapaxes(IKH, 1, 2) + Kk @ R @ np.swapaxes(Kk, 1, 2)
        m = seen[:, k]
        if m.all():
            P = Pu
        elif m.any():
            P = np.where(m[:, None, None], Pu, P)
        K[:, k] = Kk
        Pf[:, k] = P
        if (invariant and k > 0 and np.array_equal(m, seen[:, k - 1])
                and np.abs(P - Pf[:, k - 1]).max() <= 1e-15 * np.abs(P).max()
                and np.abs(Pp[:, k] - Pp[:, k - 1]).max() <= 1e-15 * np.abs(Pp[:, k]).max()):
            nxt = change[change > k]
            end = int(nxt[0]) if nxt.size else n
            Pp[:, k + 1:end], Pf[:, k + 1:end], K[:, k + 1:end] = Pp[:, k, None], P[:, None], Kk[:, None]
            k = end
            continue
        k += 1
    return Pp, Pf, K


def _backward_cov(Pf, Pp, C):
    Ps = Pf.copy()
    for k in range(Pf.shape[1] - 2, -1, -1):
        Ck = C[:, k]
        Ps[:, k] += Ck @ (Ps[:, k + 1] - Pp[:, k + 1]) @ np.swapaxes(Ck, 1, 2)
    return Ps


def _forward_mean(zs, Fs, H, K, x):
    """Filtered and predicted means (b, n, dx); ``K`` (b, n, dx, dz) is zero where unmeasured."""
    b, n, _ = zs.shape
    xf = np.empty((b, n, x.shape[1]))
    xp = np.empty_like(xf)
    HT = H.T
    for k in range(n):
        x = x @ Fs[k].T
        xp[:, k] = x
        x = x + (K[:, k] @ (zs[:, k] - x @ HT)[:, :, None])[:, :, 0]
        xf[:, k] = x
    return xf, xp


def _backward_mean(xf, xp, C):
    xs = xf.copy()
    for k in range(xf.shape[1] - 2, -1, -1):
        xs[:, k] += (C[:, k] @ (xs[:, k + 1] - xp[:, k + 1])[:, :, None])[:, :, 0]
    return xs
