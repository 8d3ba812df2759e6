"""Box twists (v, w), world frame, from the tracked box poses.

Pipeline (:func:`box_twists`):

1. keep the valid poses (``valid`` flag, finite position and quaternion),
   check that time increases, make the quaternion signs continuous
   (the double cover, :func:`cchp.core.so3.continuous_sign`);
2. place them on a uniform grid at the recording's frame rate by gap-aware
   linear interpolation; grid steps in a gap longer than ``bridge_s`` become
   missed measurements;
3. smooth position (3 series) and the quaternion components (4 series) with
   a constant-acceleration Kalman/RTS smoother (:mod:`annotate.filtering`);
   the measurement noise is estimated from the data unless given;
4. linear velocity = the smoothed velocity state; angular velocity from the
   smoothed quaternion ``q`` and its rate: ``w = 2 vec(q' * conj(q))`` with
   ``q`` normalised and ``q'`` projected onto the tangent of the unit sphere,
   which is the world-frame (spatial) angular velocity of ``R(q)``.

Grid steps farther than ``max_gap_s`` from a valid pose are flagged ``lost``:
their twist is the smoother's guess and a clip that covers them is flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core import so3
from annotate.filtering import constant_acceleration, rts_smooth_each
from annotate.resample import check_times, interp_gaps
from cchp.core.errors import DataError


@dataclass(frozen=True)
class TwistConfig:
    """Smoother settings.

    q_lin: white-noise jerk density of the position [m^2/s^5];
    q_ang: same for each quaternion component [1/s^5];
    r_lin / r_ang: measurement variance [m^2] / [quaternion units^2], None =
    estimated from the data (robust second-difference noise estimate);
    rate_hz: grid rate, None = the recording's median frame rate;
    bridge_s: gaps up to this are interpolated before smoothing;
    max_gap_s: grid steps farther than half of this from a valid pose are ``lost``;
    min_poses: fewer valid poses than this is an error;
    outlier_sigma: poses this many noise standard deviations off the first
    smoothed track are dropped before the second pass.
    """

    q_lin: float = 0.02
    q_ang: float = 0.02
    r_lin: float | None = None
    r_ang: float | None = None
    rate_hz: float | None = None
    bridge_s: float = 0.1
    max_gap_s: float = 0.5
    min_poses: int = 10
    outlier_sigma: float = 6.0

    def __post_init__(self) -> None:
        if not (self.q_lin > 0 and self.q_ang > 0):
            raise DataError("TwistConfig: q_lin and q_ang must be > 0")
        for name in ("r_lin", "r_ang", "rate_hz"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise DataError(f"TwistConfig: {name} must be > 0 or None")
        if not (0 < self.bridge_s <= self.max_gap_s):
            raise DataError("TwistConfig: need 0 < bridge_s <= max_gap_s")
        if self.min_poses < 3:
            raise DataError("TwistConfig: min_poses must be >= 3")
        if not self.outlier_sigma > 0:
            raise DataError("TwistConfig: outlier_sigma must be > 0")


@dataclass(frozen=True, eq=False)
class BoxTwist:
    """Smoothed box motion on a uniform grid.

    t_ns (m,) int64; position (m, 3) m and quat_xyzw (m, 4) box pose, world frame;
    twist (m, 6): vx vy vz [m/s], wx wy wz [rad/s], world frame;
    lost (m,) bool: no valid pose within ``max_gap_s / 2``;
    noise: the measurement standard deviations used (``lin_m``, ``quat``).
    """

    t_ns: np.ndarray
    position: np.ndarray
    quat_xyzw: np.ndarray
    twist: np.ndarray
    lost: np.ndarray
    noise: dict

    def at(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Twist (k, 6) linearly interpolated at ``t_ns`` (k,) and the ``lost`` flag (k,)."""
        ts = (self.t_ns - self.t_ns[0]) * 1e-9
        tq = (np.asarray(t_ns, dtype=np.int64) - self.t_ns[0]) * 1e-9
        tw = np.stack([np.interp(tq, ts, self.twist[:, i]) for i in range(6)], axis=1)
        lost = np.interp(tq, ts, self.lost.astype(float)) > 0
        lost |= (tq < ts[0] - 1e-9) | (tq > ts[-1] + 1e-9)
        return tw, lost


def noise_std(z: np.ndarray) -> float:
    """Robust white-noise standard deviation of smooth series ``z`` (n, d) (NaN allowed).

    Uses the median absolute second difference: for white noise of std s the
    second difference has std s * sqrt(6).
    """
    d2 = np.diff(z, n=2, axis=0)
    d2 = d2[np.isfinite(d2)]
    if d2.size < 3:
        return float("nan")
    return float(np.median(np.abs(d2)) / 0.6745 / np.sqrt(6.0))


def box_twists(t_ns: np.ndarray, position: np.ndarray, quat_xyzw: np.ndarray, valid: np.ndarray | None = None,
               config: TwistConfig = TwistConfig()) -> BoxTwist:
    """Smoothed pose and twist of the box from its tracked poses.

    t_ns: (n,) int64 capture times [ns]; position: (n, 3) m, world frame;
    quat_xyzw: (n, 4) box->world; valid: (n,) bool (None = finite rows).
    Raises DataError when time goes backwards or fewer than ``min_poses``
    valid poses exist.
    """
    t_ns = check_times(t_ns, "box track")
    position = np.asarray(position, dtype=float)
    quat = np.asarray(quat_xyzw, dtype=float)
    if position.shape != (t_ns.size, 3) or quat.shape != (t_ns.size, 4):
        raise DataError(f"box poses must be (n, 3) and (n, 4) for n = {t_ns.size} timestamps")
    ok = np.all(np.isfinite(position), axis=1) & np.all(np.isfinite(quat), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    if ok.sum() < config.min_poses:
        raise DataError(f"box track has {int(ok.sum())} valid poses (need >= {config.min_poses}): "
                        "the box was never tracked; check the markers and the box model")
    tv, pv = t_ns[ok], position[ok]
    qv = so3.continuous_sign(so3.normalize(quat[ok]))
    rate = config.rate_hz or 1e9 / float(np.median(np.diff(tv)))
    step_ns = 1e9 / rate
    grid = tv[0] + np.round(np.arange(int((tv[-1] - tv[0]) / step_ns) + 1) * step_ns).astype(np.int64)
    rel, grel = (tv - tv[0]) * 1e-9, (grid - tv[0]) * 1e-9
    keep = np.ones(tv.size, bool)
    for _ in range(2):  # second pass without the outliers of the first
        pos_s, vel, quat_s, omega, r_lin, r_ang = _pass(rel[keep], pv[keep], qv[keep], grel, rate, config)
        outlier = _outliers(rel, pv, qv, grel, pos_s, quat_s, r_lin, r_ang, config)
        if not (outlier & keep).any():
            break
        keep &= ~outlier
    near, _ = interp_gaps(rel[keep], np.zeros((int(keep.sum()), 1)), grel, config.max_gap_s)
    return BoxTwist(grid, pos_s, quat_s, np.concatenate([vel, omega], axis=1), np.isnan(near[:, 0]),
                    {"lin_m": float(np.sqrt(r_lin)), "quat": float(np.sqrt(r_ang)), "rate_hz": rate,
                     "outliers": int((~keep).sum())})


def _pass(rel, pv, qv, grel, rate, config: TwistConfig):
    """Grid the poses, smooth them; returns position, velocity, unit quaternion, angular velocity
    (all (m, .) on the grid) and the measurement variances used."""
    meas, _ = interp_gaps(rel, np.concatenate([pv, qv], axis=1), grel, config.bridge_s)
    dt = 1.0 / rate
    r_lin = config.r_lin or max(noise_std(meas[:, :3]) ** 2, 1e-10)
    r_ang = config.r_ang or max(noise_std(meas[:, 3:]) ** 2, 1e-12)
    val, rate_of = _smooth(meas, dt, [config.q_lin] * 3 + [config.q_ang] * 4, [r_lin] * 3 + [r_ang] * 4)
    pos_s, vel, q_s, qdot = val[:, :3], rate_of[:, :3], val[:, 3:], rate_of[:, 3:]
    quat_s, omega = _angular_velocity(q_s, qdot)
    return pos_s, vel, quat_s, omega, r_lin, r_ang


def _outliers(rel, pv, qv, grel, pos_s, quat_s, r_lin, r_ang, config: TwistConfig) -> np.ndarray:
    """(k,) bool: tracked poses farther from the smoothed track than ``outlier_sigma`` noise
    standard deviations (and at least 1 cm or 2 degrees): pose flips, bad marker fits."""
    p_at = np.stack([np.interp(rel, grel, pos_s[:, i]) for i in range(3)], axis=1)
    q_at = so3.normalize(np.stack([np.interp(rel, grel, quat_s[:, i]) for i in range(4)], axis=1))
    d_lin = np.linalg.norm(pv - p_at, axis=1)
    d_ang = so3.angle_between(qv, q_at)
    k = config.outlier_sigma
    return (d_lin > max(k * np.sqrt(3 * r_lin), 0.01)) | (d_ang > max(k * 2 * np.sqrt(3 * r_ang), np.deg2rad(2)))


def _smooth(z: np.ndarray, dt: float, q: list[float], r: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Smooth each column ``j`` of ``z`` (m, d) with noise ``q[j]``, ``r[j]`` in one batched pass:
    returns values and first derivatives (m, d)."""
    models = [constant_acceleration(dt, q=qj, r=rj, p0=1.0) for qj, rj in zip(q, r)]
    first = np.flatnonzero(np.all(np.isfinite(z), axis=1))[0]
    x0 = np.zeros((z.shape[1], 3))
    x0[:, 0] = z[first]
    m0 = models[0]
    xs, _ = rts_smooth_each(z.T[:, :, None], m0.F, m0.H, np.stack([m.Q for m in models]),
                            np.stack([m.R for m in models]), x0, m0.P0)
    return xs[:, :, 0].T, xs[:, :, 1].T


def _angular_velocity(q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit quaternions (m, 4) and world-frame angular velocity (m, 3) [rad/s] from smoothed
    (not unit) quaternion components ``q`` and their rates ``qdot``."""
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    qn = q / norm
    qd = (qdot - qn * np.sum(qn * qdot, axis=1, keepdims=True)) / norm
    omega = 2.0 * so3.multiply(qd, so3.conjugate(qn))[:, :3]
    return qn, omega
