"""The human handler: moves the box as the user asks, with a reaction delay and imperfect tracking.

The handler reads the user's gesture, so they follow the intended twist
``lag_s + delay_s`` late, through a first-order lag (``tau_s``), with a
per-clip gain error and a smooth velocity wobble. In each rest they bring
the box back to its home pose (from wherever it actually is). The box
motion is the label: its twist ``(n, 6)`` (v [m/s], w [rad/s], world frame)
integrates exactly to its poses: ``p[k+1] = p[k] + v[k] dt``,
``R[k+1] = exp(w[k] dt) R[k]``.

Timing: ``v[k]`` is the handler's continuous-time twist at the middle of
the step ``[t[k], t[k+1]]`` (the intent read at ``t[k] + dt/2 - late``, the
first-order lag discretised exactly for an input linear between samples,
each return's profile evaluated at the exact time since its intended
start), so the poses are the continuous motion at the frame times, with no
half-sample offset: the box's motion trails the user's hand by exactly
``lag_s + delay_s`` behind the cue (plus ``tau_s`` on the followed part).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.protocol import min_jerk_velocity
from cchp.core.so3 import integrate_matrix, log_map
from collect.synth.motions import Timeline
from collect.synth.rig import BOX_HOME


@dataclass(frozen=True)
class HandlerSpec:
    """Delay (s) after the user's gesture, tracking time constant (s), per-clip gain spread,
    wobble RMS (m/s, rad/s)."""

    delay_s: float = 0.25
    tau_s: float = 0.12
    gain_sd: float = 0.08
    wobble_lin: float = 0.004
    wobble_ang: float = 0.025

    def __post_init__(self) -> None:
        if not (0 <= self.delay_s <= 1.0 and 0 < self.tau_s <= 1.0):
            raise DataError("handler delay in [0, 1] s and tau in (0, 1] s")
        if min(self.gain_sd, self.wobble_lin, self.wobble_ang) < 0:
            raise DataError("handler noise levels must be >= 0")

    def params(self) -> dict:
        return asdict(self)


def sample_handler(rng: np.random.Generator) -> HandlerSpec:
    """A handler with delay 0.15-0.35 s, tau 0.08-0.2 s."""
    return HandlerSpec(delay_s=float(rng.uniform(0.15, 0.35)), tau_s=float(rng.uniform(0.08, 0.2)),
                       gain_sd=0.08, wobble_lin=float(rng.uniform(0.002, 0.006)),
                       wobble_ang=float(rng.uniform(0.01, 0.04)))


@dataclass(frozen=True, eq=False)
class BoxMotion:
    """``twist`` (n, 6), ``position`` (n, 3) m, ``R`` (n, 3, 3) box->world, at the timeline's times."""

    twist: np.ndarray
    position: np.ndarray
    R: np.ndarray


def _wobble(t: np.ndarray, rng: np.random.Generator, rms: np.ndarray) -> np.ndarray:
    f = rng.uniform(0.3, 1.5, (5, 6))
    ph = rng.uniform(0, 2 * np.pi, (5, 6))
    a = rng.normal(0, 1, (5, 6)) / np.sqrt(5 / 2)
    return np.einsum("kc,nkc->nc", a, np.sin(2 * np.pi * f * t[:, None, None] + ph)) * rms


def _lowpass(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """First-order lag ``tau y' = u - y`` (y = 0 before the first sample) of ``u`` (n, m) sampled every
    ``dt`` s, exact for an input linear between samples (so it delays a slow input by ``tau``, no more)."""
    a = np.exp(-dt / tau)
    b = 1.0 - tau / dt * (1.0 - a)  # weight of the step's input change
    y = np.empty_like(u)
    acc, prev = np.zeros(u.shape[1]), np.zeros(u.shape[1])
    for k in range(u.shape[0]):
        acc = a * acc + (1.0 - a) * prev + b * (u[k] - prev)
        prev = u[k]
        y[k] = acc
    return y


def box_motion(tl: Timeline, spec: HandlerSpec, user_lag_s: float, rng: np.random.Generator,
               home_position: np.ndarray = BOX_HOME, home_R: np.ndarray | None = None) -> BoxMotion:
    """Simulate the handler over a session timeline; returns the true box twist and poses."""
    t, dt = tl.t, 1.0 / tl.rate_hz
    tm = t + 0.5 * dt  # step midpoints: twist k is held over [t[k], t[k+1]]
    home_R = np.eye(3) if home_R is None else np.asarray(home_R, float)
    late = user_lag_s + spec.delay_s
    u = np.stack([np.interp(tm - late, t, tl.intent[:, k], left=0.0, right=0.0) for k in range(6)], axis=1)
    # remove the intent's own return phases: the handler returns the box from where it really is
    follow = np.zeros_like(u)
    for w in tl.cues:
        inside = (tm >= w.start_s + late) & (tm < w.end_s + late + 0.5 * (w.return_start_s - w.end_s))
        follow[inside] = u[inside] * rng.lognormal(0.0, spec.gain_sd, 6)
    wob = _wobble(tm, rng, np.array([spec.wobble_lin] * 3 + [spec.wobble_ang] * 3))
    activity = np.clip(np.abs(follow) / (np.abs(follow).max(axis=0) + 1e-12), 0, 1).max(axis=1, keepdims=True)
    twist = _lowpass(follow, dt, spec.tau_s) + wob * (0.2 + activity)
    # returns: piecewise, from the actual pose after the clip back to home (poses before k0 are final)
    p_done, R_done, k_done = home_position, home_R, 0
    for w in tl.cues:
        r0, r1 = w.return_start_s + late, w.return_end_s + late
        k0 = int(np.searchsorted(tm, r0))  # first step whose midpoint is past the return's start
        if k0 >= len(t) or r1 <= r0:
            continue
        p, R = _integrate(twist[k_done:k0 + 1], p_done, R_done, dt)
        p_done, R_done, k_done = p[-1], R[-1], k0
        dp = home_position - p_done
        dth = log_map(home_R @ R_done.T)
        prof = min_jerk_velocity((tm - r0) / (r1 - r0)) / (r1 - r0)  # exact onset, zero before r0
        prof[:k0] = 0.0
        # the profile's Riemann sum is not exactly 1: rescale so the return lands on home
        prof *= 1.0 / max(prof.sum() * dt, 1e-12)
        twist = twist + prof[:, None] * np.concatenate([dp, dth])[None, :]
    pos, R = _integrate(twist, home_position, home_R, dt)
    return BoxMotion(twist, pos, R)


def _integrate(twist: np.ndarray, p0: np.ndarray, R0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses (n, 3), (n, 3, 3) from a twist (n, 6) held over each step of ``dt`` s."""
    pos = np.concatenate([p0[None], p0 + np.cumsum(twist[:-1, :3] * dt, axis=0)])
    return pos, integrate_matrix(R0, twist[:-1, 3:], dt)
