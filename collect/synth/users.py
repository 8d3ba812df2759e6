"""Simulated users: a style family with sampled parameters, performing gestures for intended twists.

A :class:`UserSpec` holds everything that makes a user (family, gains, axis
preferences, reaction lag, disturbances, consistency, hand size).
:class:`SimulatedUser` turns an intended box twist ``(n, 6)`` (vx vy vz
[m/s], wx wy wz [rad/s], world frame) into 21 hand keypoints ``(n, 21, 3)``
(metres, world frame): offline for whole clips (:meth:`SimulatedUser.gesture`,
:meth:`SimulatedUser.perform`) or online, one frame at a time
(:meth:`SimulatedUser.stream`).

Consistency: for each clip a user performs their own mapping with
probability ``consistency`` and otherwise an improvised one (random signed
axis permutation, other gain, other timing), so users with low consistency
fail the DTW + t-test filter.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import exp_map
from collect.synth.hand_model import HandShape, hand_keypoints
from collect.synth.noise import Disturbance, DisturbanceSpec
from collect.synth.rig import HAND_REST
from collect.synth.styles import ALL_FAMILIES, CONTEXT_FAMILIES, FAMILIES, context_axes, family_mapping, hand_command

#: Users at or above this consistency are expected to pass the consistency filter.
CONSISTENT_AT = 0.5
#: Palm centre in the hand frame (m, scale 1): the pivot of whole-arm rotations.
_PALM = np.array([0.0, 0.05, 0.0])


@dataclass(frozen=True)
class UserSpec:
    """One simulated user. Units: m, rad, s; gains are hand motion per box motion.

    ``axis_gain`` (6,) per-axis preference factors (box axes); ``yaw_rad`` the
    mirror plane's / body's facing; ``rest_yaw_rad`` the hand's rest heading;
    ``wrist_perm`` a signed permutation (3x3 as nested tuples) of rotation
    axes (wrist-only users); ``lag_s`` the reaction lag to the cue (negative =
    anticipation); ``consistency`` in (0, 1]; ``hand_scale`` ~ 1 for a 19 cm hand; ``axes`` (6 x 6 as
    nested tuples) the own map of a context family (:data:`collect.synth.styles.CONTEXT_FAMILIES`),
    hand command = axes @ (box twist x gains), None for the other families.
    """

    id: str
    family: str
    gain_lin: float = 1.0
    gain_ang: float = 1.0
    axis_gain: tuple[float, ...] = (1.0,) * 6
    yaw_rad: float = 0.0
    rest_yaw_rad: float = 0.0
    wrist_perm: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    rate_k_s: float = 1.2
    lag_s: float = 0.15
    consistency: float = 0.95
    hand_scale: float = 1.0
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    seed: int = 0
    axes: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        if self.family not in ALL_FAMILIES:
            raise DataError(f"user {self.id}: unknown family {self.family!r} (known: {', '.join(ALL_FAMILIES)})")
        if (self.axes is None) != (self.family not in CONTEXT_FAMILIES):
            raise DataError(f"user {self.id}: axes (a 6 x 6 map) are given exactly for the context families "
                            f"({', '.join(CONTEXT_FAMILIES)})")
        if self.axes is not None and (np.asarray(self.axes, float).shape != (6, 6)
                                      or not np.all(np.isfinite(np.asarray(self.axes, float)))):
            raise DataError(f"user {self.id}: axes must be a finite 6 x 6 map")
        if len(self.axis_gain) != 6 or min(self.axis_gain) <= 0:
            raise DataError(f"user {self.id}: axis_gain must be 6 positive factors")
        P = np.asarray(self.wrist_perm, float)
        if P.shape != (3, 3) or not np.allclose(np.abs(P).sum(0), 1) or not np.allclose(np.abs(P).sum(1), 1):
            raise DataError(f"user {self.id}: wrist_perm must be a signed 3x3 permutation")
        if not (0 < self.consistency <= 1 and self.gain_lin > 0 and self.gain_ang > 0 and self.rate_k_s > 0):
            raise DataError(f"user {self.id}: consistency in (0, 1], gains and rate_k_s > 0")
        if not -1.0 <= self.lag_s <= 1.0:
            raise DataError(f"user {self.id}: lag_s {self.lag_s} outside [-1, 1] s")

    @property
    def consistent(self) -> bool:
        return self.consistency >= CONSISTENT_AT

    def params(self) -> dict:
        """Plain-JSON parameters (for ``/truth/style`` and the generator metadata)."""
        d = asdict(self)
        d["axis_gain"] = list(self.axis_gain)
        d["wrist_perm"] = [list(r) for r in self.wrist_perm]
        if self.axes is None:  # the default families' records stay as they were before context families
            del d["axes"]
        else:
            d["axes"] = [list(r) for r in self.axes]
        return d

    @classmethod
    def from_params(cls, d: dict) -> "UserSpec":
        d = dict(d)
        d["axis_gain"] = tuple(d["axis_gain"])
        d["wrist_perm"] = tuple(tuple(r) for r in d["wrist_perm"])
        if d.get("axes") is not None:
            d["axes"] = tuple(tuple(float(v) for v in r) for r in d["axes"])
        d["disturbance"] = DisturbanceSpec(**d["disturbance"])
        return cls(**d)


def _signed_perms(rng: np.random.Generator) -> np.ndarray:
    P = np.eye(3)[rng.permutation(3)]
    return P * rng.choice([-1.0, 1.0], size=3)[:, None]


def _sample_one(uid: str, family: str, consistent: bool, rng: np.random.Generator, seed: int) -> UserSpec:
    perm = np.eye(3)
    if family == "wrist_only":  # remap: at least two rotation axes swapped
        perm = np.eye(3)[[[1, 0, 2], [2, 1, 0], [0, 2, 1], [1, 2, 0], [2, 0, 1]][rng.integers(5)]]
        perm = perm * rng.choice([-1.0, 1.0], size=3)[:, None]
    dist = DisturbanceSpec(
        tremor_hz=float(rng.uniform(8.0, 12.0)), tremor_m=float(rng.lognormal(np.log(0.0004), 0.5)),
        tremor_rad=float(rng.lognormal(np.log(0.004), 0.5)), jerk_rate_hz=float(rng.uniform(0.0, 0.06)),
        jerk_m=float(rng.uniform(0.01, 0.035)), jerk_rad=float(rng.uniform(0.08, 0.25)),
        drift_m=float(rng.uniform(0.004, 0.02)), drift_rad=float(rng.uniform(0.02, 0.08)),
        drift_period_s=float(rng.uniform(20.0, 60.0)))
    spec: dict[str, Any] = dict(
        id=uid, family=family, gain_lin=float(rng.uniform(0.7, 1.3)), gain_ang=float(rng.uniform(0.7, 1.3)),
        axis_gain=tuple(float(g) for g in rng.uniform(0.75, 1.25, 6)),
        yaw_rad=float(rng.uniform(-0.35, 0.35)), rest_yaw_rad=float(rng.uniform(-0.3, 0.3)),
        wrist_perm=tuple(tuple(float(v) for v in r) for r in perm), rate_k_s=float(rng.uniform(0.9, 1.6)),
        lag_s=float(rng.uniform(-0.15, 0.45)),
        consistency=float(rng.uniform(0.9, 1.0) if consistent else rng.uniform(0.1, 0.3)),
        hand_scale=float(rng.uniform(0.88, 1.12)), disturbance=dist, seed=seed)
    if family in CONTEXT_FAMILIES:  # drawn last, so the other parameters are those of any family
        spec["axes"] = tuple(tuple(float(v) for v in r) for r in context_axes(family, rng))
    return UserSpec(**spec)


def sample_users(n: int = 15, seed: int = 0, n_inconsistent: int | None = None,
                 families: tuple[str, ...] | None = None) -> list[UserSpec]:
    """``n`` users ``U01..``: families in a seeded cycle over ``families`` (default :data:`FAMILIES`),
    ``n_inconsistent`` (default ``round(n / 5)``, 3 of 15) of them inconsistent, parameters seeded by
    ``seed``."""
    if n < 1:
        raise DataError("need at least one user")
    fam = FAMILIES if families is None else tuple(families)
    unknown = [f for f in fam if f not in ALL_FAMILIES]
    if not fam or unknown:
        raise DataError(f"unknown style families {unknown or '(none given)'} (known: {', '.join(ALL_FAMILIES)})")
    k = round(n / 5) if n_inconsistent is None else int(n_inconsistent)
    if not 0 <= k <= n:
        raise DataError(f"n_inconsistent must be in [0, {n}]")
    rng = np.random.default_rng([seed, 1])
    start = int(rng.integers(len(fam)))
    cycle = [fam[(start + i) % len(fam)] for i in range(n)]
    # spread inconsistent users over the list (never all at the end, where out-sample splits look)
    bad = set(int(i) for i in rng.choice(n, size=k, replace=False)) if k else set()
    return [_sample_one(f"U{i + 1:02d}", cycle[i], i not in bad, np.random.default_rng([seed, 2, i]),
                        seed=int(np.random.default_rng([seed, 3, i]).integers(2**31)))
            for i in range(n)]


@dataclass(frozen=True, eq=False)
class Variant:
    """How a user performs one clip: axis maps ``Mt``/``Mr`` (3, 3), gains (6,), time shift (s), own?, and a
    context family's whole map ``axes`` (6, 6) (None: the block map ``Mt``/``Mr``)."""

    Mt: np.ndarray
    Mr: np.ndarray
    gains: np.ndarray
    lag_s: float
    own: bool
    axes: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class HandTrajectory:
    """A performed gesture: ``keypoints`` (n, 21, 3) m, ``wrist`` (n, 3) m, ``R_hand`` (n, 3, 3) hand->world,
    ``command`` (n, 6) the encoded twist, all world frame, at times ``t`` (n,) s."""

    t: np.ndarray
    keypoints: np.ndarray
    wrist: np.ndarray
    R_hand: np.ndarray
    command: np.ndarray
    variants: tuple = ()


class SimulatedUser:
    """A user performing gestures; deterministic for ``(spec, seed)``.

    >>> u = SimulatedUser(sample_users(1)[0], seed=0)
    >>> u.gesture(np.zeros((10, 6)), dt=1 / 30).shape
    (10, 21, 3)
    """

    def __init__(self, spec: UserSpec, seed: int = 0) -> None:
        self.spec = spec
        self.seed = int(seed)
        self.shape = HandShape.scaled(spec.hand_scale,
                                      np.random.default_rng([spec.seed, 5]).uniform(0.96, 1.04, 20))
        self.disturbance = Disturbance(spec.disturbance, seed=spec.seed * 7919 + self.seed)
        self._rng = np.random.default_rng([spec.seed, self.seed, 13])
        Mt, Mr = family_mapping(spec.family, spec.yaw_rad, np.asarray(spec.wrist_perm))
        self._own = (Mt, Mr)
        self._axes = None if spec.axes is None else np.asarray(spec.axes, float)
        c, s = np.cos(spec.rest_yaw_rad), np.sin(spec.rest_yaw_rad)
        fingers = np.array([c, s, 0.0])  # hand y: towards the box (+x world), palm down, tilted to the cameras
        dorsal = np.array([0.0, -0.35, 1.0])
        dorsal -= fingers * (dorsal @ fingers)
        dorsal /= np.linalg.norm(dorsal)
        self.R_rest = np.stack([np.cross(fingers, dorsal), fingers, dorsal], axis=1)
        self.wrist_rest = HAND_REST.copy()

    # --- per-clip variants -------------------------------------------------
    def draw_variant(self, rng: np.random.Generator | None = None) -> Variant:
        """Draw how the next clip is performed (own mapping with probability ``consistency``)."""
        rng = self._rng if rng is None else rng
        sp = self.spec
        base = np.array([sp.gain_lin] * 3 + [sp.gain_ang] * 3) * np.asarray(sp.axis_gain)
        own = bool(rng.random() < sp.consistency)
        if own:
            Mt, Mr = self._own
            gains = base * rng.lognormal(0.0, 0.06, 6)
            lag = sp.lag_s + rng.normal(0.0, 0.03)
            return Variant(Mt, Mr, gains, float(lag), own, self._axes)
        Mt, Mr = _signed_perms(rng), _signed_perms(rng)  # improvised (any family): a random block map
        gains = base * rng.lognormal(0.0, 0.35, 6)
        lag = sp.lag_s + rng.normal(0.0, 0.25)
        return Variant(Mt, Mr, gains, float(lag), own)

    def _command(self, u: np.ndarray, v: Variant) -> np.ndarray:
        g = u * v.gains
        if v.axes is not None:
            return g @ v.axes.T
        return np.concatenate([g[:, :3] @ v.Mt.T, g[:, 3:] @ v.Mr.T], axis=1)

    # --- pose from command -------------------------------------------------
    def _pose(self, t: np.ndarray, c: np.ndarray, C: np.ndarray, dt: np.ndarray,
              state: np.ndarray | None = None) -> tuple[HandTrajectory, np.ndarray | None]:
        """The hand at times ``t`` (n,) s for command ``c`` (n, 6) and its integral ``C`` (n, 6), ``dt`` (n,)
        s since each previous sample; also the pointing state to continue from (see ``hand_command``)."""
        sp = self.spec
        hc = hand_command(sp.family, c, C, gain_lin=sp.gain_lin, rate_k_s=sp.rate_k_s,
                          d0=self.R_rest[:, 1], lateral=self.R_rest[:, 0], dt=dt, state=state)
        dist = self.disturbance.pose(t)
        R = exp_map(hc.theta + dist[:, 3:]) @ self.R_rest
        wrist = self.wrist_rest + hc.dp + dist[:, :3]
        if hc.about_palm:  # turn about the palm centre: the wrist swings around it
            palm = _PALM * sp.hand_scale
            wrist = wrist + self.R_rest @ palm - R @ palm
        fingers = hc.fingers + self.disturbance.fingers(t)
        kp = hand_keypoints(self.shape, wrist, R, fingers)
        return HandTrajectory(t, kp, wrist, R, c), hc.state

    def perform(self, t: np.ndarray, intent: np.ndarray, segments: list[tuple[int, int]] | None = None
                ) -> HandTrajectory:
        """Perform ``intent`` (n, 6) sampled at increasing times ``t`` (n,) s (world frame).

        ``segments``: ``[start, stop)`` index ranges that are separate clips,
        each performed with its own :meth:`draw_variant`; samples outside any
        segment use the user's own mapping. The intent is read ``lag_s``
        late (earlier for negative lag) by linear interpolation. The
        displacement-coded families integrate the command by the trapezoid
        rule, so every family's hand pose at ``t[k]`` is the continuous-time
        pose for the intent at ``t[k] - lag_s`` (no half-sample offset).
        """
        t = np.asarray(t, dtype=float)
        u = np.asarray(intent, dtype=float)
        if u.ndim != 2 or u.shape[1] != 6 or u.shape[0] != t.shape[0]:
            raise DataError(f"intent must be (n, 6) with n = len(t) = {t.shape[0]}, got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise DataError("intent twist must be finite")
        own = Variant(*self._own, np.array([self.spec.gain_lin] * 3 + [self.spec.gain_ang] * 3)
                      * np.asarray(self.spec.axis_gain), self.spec.lag_s, True, self._axes)
        parts = [(0, t.shape[0], own)] + [(a, b, self.draw_variant()) for a, b in (segments or [])]
        c = np.zeros_like(u)
        for a, b, var in parts:
            shifted = np.stack([np.interp(t[a:b] - var.lag_s, t, u[:, k], left=0.0, right=0.0)
                                for k in range(6)], axis=1)
            c[a:b] = self._command(shifted, var)
        dt = np.diff(t, prepend=t[0])
        C = np.zeros_like(c)
        C[1:] = np.cumsum(0.5 * (c[1:] + c[:-1]) * dt[1:, None], axis=0)
        traj, _ = self._pose(t, c, C, dt)
        return HandTrajectory(traj.t, traj.keypoints, traj.wrist, traj.R_hand, traj.command,
                              tuple(v for _, _, v in parts[1:]))

    def gesture(self, intent_twist: np.ndarray, dt: float, t0: float = 0.0) -> np.ndarray:
        """Keypoints (n, 21, 3) m, world frame, for one clip of intended twist (n, 6), sampled every ``dt`` s."""
        if not dt > 0:
            raise DataError("dt must be positive seconds")
        u = np.asarray(intent_twist, dtype=float)
        t = t0 + dt * np.arange(u.shape[0])
        return self.perform(t, u, [(0, u.shape[0])]).keypoints

    def stream(self, dt: float) -> "UserStream":
        """An online user: ``.step(intent (6,)) -> (21, 3)`` keypoints every ``dt`` seconds."""
        return UserStream(self, dt)


class UserStream:
    """Closed-loop user: feed the intended twist one frame at a time, get the hand keypoints back.

    The reaction lag is a delay line (a negative lag, anticipation, is not
    possible online and counts as zero). Inconsistent users switch to an
    improvised mapping now and then (on average every 6 s).
    """

    def __init__(self, user: SimulatedUser, dt: float) -> None:
        if not dt > 0:
            raise DataError("dt must be positive seconds")
        self.user, self.dt = user, float(dt)
        self._rng = np.random.default_rng([user.spec.seed, user.seed, 17])
        self.reset()

    def reset(self) -> None:
        """Back to the rest pose at time 0 with an empty delay line."""
        self.t = 0.0
        self._C = np.zeros(6)
        self._c = np.zeros(6)  # the previous command (trapezoid rule), m/s and rad/s
        self._state: np.ndarray | None = None  # pointing pose reached (see styles.hand_command)
        self._variant = self.user.draw_variant(self._rng)
        self._delay = [np.zeros(6)] * max(0, int(round(self._variant.lag_s / self.dt)))

    def step(self, intent_twist: np.ndarray) -> np.ndarray:
        """One frame: intended twist (6,) [m/s, rad/s] world frame -> keypoints (21, 3) m, world frame."""
        u = np.asarray(intent_twist, dtype=float).reshape(-1)
        if u.shape != (6,) or not np.all(np.isfinite(u)):
            raise DataError(f"intent twist must be 6 finite numbers, got shape {u.shape}")
        self._delay.append(u)
        u_late = self._delay.pop(0)
        if self._rng.random() < self.dt / 6.0:
            self._variant = self.user.draw_variant(self._rng)
        c = self.user._command(u_late[None, :], self._variant)
        self._C = self._C + 0.5 * (self._c + c[0]) * self.dt
        self._c = c[0]
        traj, self._state = self.user._pose(np.array([self.t]), c, self._C[None, :], np.array([self.dt]),
                                            self._state)
        out = traj.keypoints[0]
        self.t += self.dt
        return out
