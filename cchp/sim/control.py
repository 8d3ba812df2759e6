"""Resolved-rate control of the Gen3: a tool twist -> joint velocities within limits.

One step (:meth:`ResolvedRateController.step`):

1. the commanded twist (6,) (v [m/s] of the tool origin, w [rad/s], both in
   ``base_link``) is clipped to the Cartesian limits (norms of v and w, each
   scaled down alone) and the clipping is reported; a non-finite twist is
   replaced by zero and reported;
2. damped least squares ``qd = J^T (J J^T + lambda^2 I)^-1 v`` with damping
   that grows as Yoshikawa's manipulability falls below a threshold, so the
   joint rates stay bounded at and near singularities;
3. a posture term in the null space of J pulls the arm toward its posture;
4. a joint that would cross its position limit within the step is held at
   the limit rate and the task is solved again with the other joints
   (joint clamping), so the arm keeps tracking with six joints;
5. the joint rates are scaled (direction kept) into the joint velocity and
   position-limit boxes, the change from the last rate is scaled into the
   acceleration box, then a final per-joint clamp guarantees the velocity and
   position limits whatever happened before, and a last uniform scaling
   keeps the achieved tool twist within the Cartesian limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import log_map
from cchp.sim import gen3


@dataclass(frozen=True)
class ControllerConfig:
    """Resolved-rate controller settings (SI units: s, m/s, rad/s, rad/s^2).

    ``max_linear``/``max_angular`` default to Kinova's own limits
    and may only be set lower. ``velocity_scale`` (0, 1] scales Kinova's
    joint speed limits. ``damping`` is the largest lambda (at zero
    manipulability), applied below ``manipulability_threshold``.
    """

    dt: float = 1.0 / 30.0
    max_linear: float = gen3.MAX_LINEAR_SPEED
    max_angular: float = gen3.MAX_ANGULAR_SPEED
    velocity_scale: float = 1.0
    max_joint_acceleration: float = 8.0
    damping: float = 0.08
    manipulability_threshold: float = 0.01
    posture_gain: float = 0.5
    position_margin: float = 0.02
    posture: tuple[float, ...] = tuple(float(a) for a in gen3.HOME)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and 0 < self.dt <= 0.1):
            raise DataError(f"controller dt must be in (0, 0.1] s, got {self.dt}")
        if not 0 < self.max_linear <= gen3.MAX_LINEAR_SPEED:
            raise DataError(f"max_linear must be in (0, {gen3.MAX_LINEAR_SPEED}] m/s (Kinova's limit)")
        if not 0 < self.max_angular <= gen3.MAX_ANGULAR_SPEED:
            raise DataError(f"max_angular must be in (0, {gen3.MAX_ANGULAR_SPEED}] rad/s (Kinova's limit)")
        if not 0 < self.velocity_scale <= 1:
            raise DataError("velocity_scale must be in (0, 1]")
        for name in ("max_joint_acceleration", "damping", "manipulability_threshold"):
            if not getattr(self, name) > 0:
                raise DataError(f"{name} must be > 0")
        if not (self.posture_gain >= 0 and 0 <= self.position_margin < 0.5):
            raise DataError("posture_gain must be >= 0 and position_margin in [0, 0.5) rad")
        if len(self.posture) != gen3.N_JOINTS or not np.all(np.isfinite(self.posture)):
            raise DataError("posture must be 7 finite joint angles (rad)")

    @property
    def joint_velocity_limits(self) -> np.ndarray:
        return gen3.VELOCITY_LIMITS * self.velocity_scale


@dataclass(frozen=True)
class StepReport:
    """What one control step did.

    ``qd`` (7,) rad/s joint rates sent; ``commanded`` (6,) the twist asked
    for; ``executed`` (6,) after Cartesian clipping; ``achieved`` (6,) = J qd,
    the tool twist the joint rates produce; flags say which limit acted.
    """

    qd: np.ndarray
    commanded: np.ndarray
    executed: np.ndarray
    achieved: np.ndarray
    manipulability: float
    damping: float
    linear_clipped: bool
    angular_clipped: bool
    nonfinite: bool
    velocity_limited: bool
    position_limited: bool
    acceleration_limited: bool


def clip_twist(twist: np.ndarray, max_linear: float, max_angular: float) -> tuple[np.ndarray, bool, bool, bool]:
    """Scale v and w of a (6,) twist to norms within the limits; NaN/inf -> zero twist.

    Returns ``(clipped, linear_clipped, angular_clipped, nonfinite)``.
    """
    twist = np.asarray(twist, dtype=np.float64).reshape(6)
    if not np.all(np.isfinite(twist)):
        return np.zeros(6), False, False, True
    out = twist.copy()
    flags = []
    for sl, lim in ((slice(0, 3), max_linear), (slice(3, 6), max_angular)):
        n = float(np.linalg.norm(out[sl]))
        flags.append(n > lim)
        if n > lim:
            out[sl] *= lim / n
    return out, flags[0], flags[1], False


def _scale_into(qd: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest s in [0, 1] with lo <= s qd <= hi (lo <= 0 <= hi assumed)."""
    s = 1.0
    pos, neg = qd > 1e-12, qd < -1e-12
    if np.any(pos):
        s = min(s, float(np.min(hi[pos] / qd[pos])))
    if np.any(neg):
        s = min(s, float(np.min(lo[neg] / qd[neg])))
    return max(s, 0.0)


@dataclass
class ResolvedRateController:
    """Stateful resolved-rate controller (remembers the last joint rates for the acceleration limit)."""

    config: ControllerConfig = field(default_factory=ControllerConfig)
    tool: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._qd_prev = np.zeros(gen3.N_JOINTS)

    def reset(self, qd: np.ndarray | None = None) -> None:
        self._qd_prev = np.zeros(gen3.N_JOINTS) if qd is None else np.asarray(qd, dtype=np.float64).copy()

    def _dls(self, J: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        c = self.config
        w = gen3.manipulability(J)
        lam = c.damping * (1.0 - w / c.manipulability_threshold) if w < c.manipulability_threshold else 0.0
        A = J @ J.T + (lam**2 + 1e-12) * np.eye(6)
        Jp = J.T @ np.linalg.solve(A, np.eye(6))
        return Jp @ twist, Jp, w, lam

    def _position_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-rate bounds (7,) that keep the bounded joints inside their limits (minus the margin)."""
        c = self.config
        lo, hi = np.full(gen3.N_JOINTS, -np.inf), np.full(gen3.N_JOINTS, np.inf)
        b = ~gen3.CONTINUOUS
        lo[b] = np.minimum(0.0, (gen3.LOWER[b] + c.position_margin - q[b]) / c.dt)
        hi[b] = np.maximum(0.0, (gen3.UPPER[b] - c.position_margin - q[b]) / c.dt)
        return lo, hi

    def _joint_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vmax = self.config.joint_velocity_limits
        plo, phi = self._position_box(q)
        return np.maximum(-vmax, plo), np.minimum(vmax, phi)

    def _solve(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """DLS + null-space posture with joint clamping at the position limits; (qd, damping, clamped)."""
        c = self.config
        err = np.asarray(c.posture) - q
        err[gen3.CONTINUOUS] = np.angle(np.exp(1j * err[gen3.CONTINUOUS]))
        plo, phi = self._position_box(q)
        free = np.ones(gen3.N_JOINTS, bool)
        qd = np.zeros(gen3.N_JOINTS)
        lam = 0.0
        for _ in range(gen3.N_JOINTS):
            Jf = J[:, free]
            x, Jp, _, lam = self._dls(Jf, twist - J[:, ~free] @ qd[~free])
            qd[free] = x + (np.eye(Jf.shape[1]) - Jp @ Jf) @ (c.posture_gain * err[free])
            over = free & ((qd < plo - 1e-12) | (qd > phi + 1e-12))
            if not over.any():
                break
            qd[over] = np.clip(qd[over], plo[over], phi[over])
            free &= ~over
            if not free.any():
                break
        return qd, lam, bool((~free).any())

    def step(self, q: np.ndarray, twist: np.ndarray) -> StepReport:
        """Joint rates (7,) rad/s for joint angles ``q`` (7,) and a tool twist (6,), base frame."""
        c = self.config
        q = np.asarray(q, dtype=np.float64)
        commanded = np.asarray(twist, dtype=np.float64).reshape(6).copy()
        executed, lin_c, ang_c, bad = clip_twist(commanded, c.max_linear, c.max_angular)
        J, _ = gen3.jacobian(q, self.tool)
        w = gen3.manipulability(J)
        qd, lam, clamped = self._solve(J, executed, q)
        lo, hi = self._joint_box(q)
        s = _scale_into(qd, lo, hi)
        vel_lim = s < 1.0
        qd = s * qd
        dmax = c.max_joint_acceleration * c.dt
        delta = qd - self._qd_prev
        worst = float(np.max(np.abs(delta)))
        acc_lim = worst > dmax
        if acc_lim:
            qd = self._qd_prev + delta * (dmax / worst)
        clamped_qd = np.clip(qd, lo, hi)
        pos_lim = clamped or bool(np.any(np.abs(clamped_qd - qd) > 1e-12))
        qd = clamped_qd
        achieved = J @ qd
        over = max(np.linalg.norm(achieved[:3]) / c.max_linear,
                   np.linalg.norm(achieved[3:]) / c.max_angular)
        if over > 1.0:  # a clamped joint dragged the tool: never exceed the Cartesian limits
            qd = qd / over
            achieved = achieved / over
            vel_lim = True
        self._qd_prev = qd.copy()
        return StepReport(qd=qd, commanded=commanded, executed=executed, achieved=achieved, manipulability=w,
                          damping=lam, linear_clipped=lin_c, angular_clipped=ang_c, nonfinite=bad,
                          velocity_limited=vel_lim, position_limited=pos_lim, acceleration_limited=acc_lim)


def integrate(q: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
    """Joint angles after ``dt`` s at rates ``qd``; bounded joints clipped to their limits, continuous wrapped."""
    q = np.asarray(q, dtype=np.float64) + np.asarray(qd, dtype=np.float64) * dt
    return gen3.wrap_continuous(np.clip(q, gen3.LOWER, gen3.UPPER))


def _newton_ik(T_target: np.ndarray, q: np.ndarray, tool: np.ndarray | None, iterations: int, tol_m: float,
               tol_rad: float) -> np.ndarray | None:
    for _ in range(iterations):
        J, T = gen3.jacobian(q, tool)
        e = np.concatenate([T_target[:3, 3] - T[:3, 3], rotation_error(T[:3, :3], T_target[:3, :3])])
        if np.linalg.norm(e[:3]) < tol_m and np.linalg.norm(e[3:]) < tol_rad:
            return q
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e)
        n = float(np.linalg.norm(dq))
        q = gen3.wrap_continuous(np.clip(q + dq * min(1.0, 0.5 / max(n, 1e-12)), gen3.LOWER + 1e-3,
                                         gen3.UPPER - 1e-3))
    return None


def solve_ik(T_target: np.ndarray, q0: np.ndarray | None = None, tool: np.ndarray | None = None,
             iterations: int = 200, tol_m: float = 1e-5, tol_rad: float = 1e-4, restarts: int = 16) -> np.ndarray:
    """Joint angles (7,) putting the tool at pose ``T_target`` (4, 4) in ``base_link``.

    Damped Newton iterations within the joint limits, from ``q0`` (default
    Kinova's home) and then from seeded perturbations of it; of the solutions
    found, the one farthest from the bounded joints' limits. Raises
    DataError when the pose is out of reach.
    """
    base = gen3.HOME.copy() if q0 is None else np.asarray(q0, dtype=np.float64).copy()
    rng = np.random.default_rng(0)
    best, best_margin = None, -np.inf
    for k in range(restarts + 1):
        start = base if k == 0 else np.clip(base + rng.normal(0.0, 0.6, 7), gen3.LOWER + 1e-3, gen3.UPPER - 1e-3)
        q = _newton_ik(T_target, start, tool, iterations, tol_m, tol_rad)
        if q is None:
            continue
        b = ~gen3.CONTINUOUS
        margin = float(np.min(np.minimum(q[b] - gen3.LOWER[b], gen3.UPPER[b] - q[b])))
        if margin > best_margin:
            best, best_margin = q, margin
        if k == 0 and margin > 0.3:
            break
    if best is None:
        raise DataError("start pose out of the Gen3's reach (inverse kinematics did not converge); "
                        "choose another start (Kinova home holds the box at 0.577 0 0.434; e.g. --start 0.6 0 0.4)")
    return best


def rotation_error(R: np.ndarray, R_target: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (rad, base frame) taking ``R`` to ``R_target``: log(R_target R^T)."""
    return log_map(R_target @ R.T)
