"""Gesture style families: how a user's hand encodes a commanded box twist.

Every family takes the user's command ``c`` (n, 6) (the intended box twist
after the user's axis mapping and gains; m/s, rad/s, world frame) and its
running integral ``C`` (n, 6) (m, rad) and returns a :class:`HandCommand`:
the wrist offset from its rest position, the hand's rotation-vector offset
from its rest orientation (both world frame), whether the hand turns about
its palm centre (whole arm) or about the wrist, and the finger angles.

Families:

- ``mimic``: the hand moves as the box should (displacement-coded);
- ``mirror``: as mimic, but the user faces the robot, so their mapping
  reflects the lateral axes (see :func:`family_mapping`);
- ``wrist_only``: translation by the whole hand, rotation by the wrist alone
  (about the wrist, range-limited, axes remapped to the user's wrist axes);
- ``pointing``: the index finger points along the commanded translation and
  extends with its speed (curled when still); rotation turns the hand. The
  pointing turn and the finger's extension follow their targets at a
  limited rate (:data:`POINT_TURN_RATE`, :data:`POINT_EXTEND_RATE`), so the
  finger sweeps instead of jumping when a fast command swings it;
- ``rate``: rate control, the hand's offset from rest is proportional to the
  commanded velocity (``rate_k_s`` seconds of gain).

Context families (:data:`CONTEXT_FAMILIES`, not in the default cycle): each
user's map from box motion to hand motion is drawn from a continuous
distribution (a 6 x 6 matrix, ``UserSpec.axes``), so no population of other
users can tell it and only the user's own clips reveal it:

- ``remap``: displacement-coded as mimic, but through two independent
  random rotations (translation axes, rotation axes) instead of the world's;
- ``cross``: the roles swapped: the hand's rotation (about the palm)
  commands the box's translation and the hand's translation its rotation,
  each through a random rotation (:data:`CROSS_RAD_PER_M`,
  :data:`CROSS_M_PER_RAD`);
- ``remap_rate``: rate control through random rotations, with a random
  cross-coupling of :data:`RATE_COUPLING` between translation and rotation;
- ``fingers``: the hand stays where it rests and the fingers code the
  command at rate: each of the six mapped command axes bends one finger
  group (:data:`FINGER_CODE`), so the box moves with hand features that no
  default family uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.so3 import exp_map, log_map

FAMILIES: tuple[str, ...] = ("mimic", "mirror", "wrist_only", "pointing", "rate")
#: Families whose map only the user's own context reveals (see the module doc); opt-in (``--families``).
CONTEXT_FAMILIES: tuple[str, ...] = ("remap", "cross", "remap_rate", "fingers")
ALL_FAMILIES: tuple[str, ...] = FAMILIES + CONTEXT_FAMILIES
#: The hand encoding each context family uses for its mapped command (a default family's, or its own).
HAND_STYLE = {"remap": "mimic", "cross": "mimic", "remap_rate": "rate", "fingers": "fingers"}
#: cross family: hand rotation (rad) per metre of box translation, hand translation (m) per radian of box rotation
CROSS_RAD_PER_M = 3.0
CROSS_M_PER_RAD = 0.12
#: remap_rate family: the cross terms' scale (hand m/s per box rad/s, and hand rad/s per box m/s, / this)
RATE_COUPLING = 0.3

#: Peak cue speeds of the default protocol (1.875 * 0.20 m / 5 s, 1.875 * 60 deg / 5 s).
REF_LIN_SPEED = 0.075
REF_ANG_SPEED = float(np.deg2rad(22.5))
#: fingers family: joint angle offsets (5 fingers x 4: abduction, three flexions; rad) per unit of the mapped
#: command, (6, 5, 4): vx, vy, vz bend the index, middle and ring fingers, wx the little finger, wy the thumb
#: (FINGER_BEND_RAD over the three flexions at the protocol's peak speeds), wz spreads the four fingers
FINGER_BEND_RAD = 0.7
FINGER_CODE = np.zeros((6, 5, 4))
for _axis, _finger in ((0, 1), (1, 2), (2, 3), (3, 4), (4, 0)):
    FINGER_CODE[_axis, _finger, 1:] = FINGER_BEND_RAD * np.array([0.5, 0.3, 0.2])
FINGER_CODE[5, 1:, 0] = 0.5 * FINGER_BEND_RAD * np.array([-1.0, -0.3, 0.3, 1.0])
FINGER_CODE[:3] /= REF_LIN_SPEED
FINGER_CODE[3:] /= REF_ANG_SPEED

#: Relaxed finger angles (5, 4) rad: abduction, then three flexions (thumb first).
RELAXED = np.array([[0.25, 0.25, 0.2, 0.15], [0.05, 0.25, 0.3, 0.2], [0.0, 0.25, 0.35, 0.2],
                    [-0.05, 0.3, 0.35, 0.2], [-0.12, 0.35, 0.35, 0.2]])
#: A fist with the index finger free (pointing pose) (5, 4) rad.
CURLED = np.array([[0.1, 0.7, 0.6, 0.5], [0.05, 1.35, 1.5, 0.9], [0.0, 1.45, 1.6, 1.0],
                   [-0.05, 1.45, 1.6, 1.0], [-0.1, 1.4, 1.55, 1.0]])
#: Wrist range (rad) used by wrist-only users, per world rotation axis.
WRIST_RANGE = np.array([0.9, 0.8, 0.6])
#: Fastest turn of the pointing direction (rad/s; ~0.6 m/s at the index tip) and fastest change of the
#: finger's extension (full range per second x this) of pointing users.
POINT_TURN_RATE = 3.0
POINT_EXTEND_RATE = 3.0


@dataclass(frozen=True, eq=False)
class HandCommand:
    """``dp`` (n, 3) m and ``theta`` (n, 3) rad offsets (world frame), ``about_palm``: turn about
    the palm centre (True) or the wrist (False), ``fingers`` (n, 5, 4) rad."""

    dp: np.ndarray
    theta: np.ndarray
    about_palm: bool
    fingers: np.ndarray
    #: pointing family: the rate-limited (turn rotation vector (3,), extension share) after the last
    #: sample, (4,), to continue from in the next call; None for the other families
    state: np.ndarray | None = None


def reflection(yaw_rad: float) -> np.ndarray:
    """(3, 3) reflection across the vertical plane whose normal points at ``yaw_rad`` from +x."""
    n = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    return np.eye(3) - 2.0 * np.outer(n, n)


def family_mapping(family: str, yaw_rad: float, wrist_perm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The family's canonical (translation, rotation) axis maps (3, 3) each: ``c = M @ u``.

    Mirror: a reflection ``S`` maps velocities as ``S v`` and angular
    velocities (pseudo-vectors) as ``-S w``. Wrist-only users turn box axes
    into their own wrist axes by the signed permutation ``wrist_perm``.
    """
    eye = np.eye(3)
    if family == "mirror":
        S = reflection(yaw_rad)
        return S, -S
    if family == "wrist_only":
        return eye, np.asarray(wrist_perm, float)
    return eye, eye


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation matrix (3, 3) uniform on SO(3) (QR of a Gaussian matrix, signs fixed, det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else q * np.array([1.0, 1.0, -1.0])


def context_axes(family: str, rng: np.random.Generator) -> np.ndarray:
    """A context family's own map (6, 6), drawn from ``rng``: hand command ``c = A @ u`` for the box twist
    ``u`` (vx vy vz [m/s], wx wy wz [rad/s]); rows: hand translation (m/s) then hand rotation (rad/s)."""
    a = np.zeros((6, 6))
    r1, r2 = random_rotation(rng), random_rotation(rng)
    if family in ("remap", "fingers"):
        a[:3, :3], a[3:, 3:] = r1, r2
    elif family == "cross":
        a[3:, :3], a[:3, 3:] = CROSS_RAD_PER_M * r1, CROSS_M_PER_RAD * r2
    elif family == "remap_rate":
        a[:3, :3], a[3:, 3:] = r1, r2
        a[:3, 3:] = RATE_COUPLING * CROSS_M_PER_RAD * random_rotation(rng)
        a[3:, :3] = RATE_COUPLING * CROSS_RAD_PER_M * random_rotation(rng)
    else:
        raise ValueError(f"{family!r} is not a context family (those: {', '.join(CONTEXT_FAMILIES)})")
    return a


def _pointing_rotation(c_lin: np.ndarray, d0: np.ndarray, lateral: np.ndarray, gain: float) -> tuple:
    """Rotation vectors (n, 3) turning the rest finger direction d0 towards c_lin, and the speed share (n,)."""
    speed = np.linalg.norm(c_lin, axis=1)
    share = np.clip(speed / (REF_LIN_SPEED * gain), 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        v_hat = c_lin / speed[:, None]
    v_hat = np.where(speed[:, None] > 1e-9, v_hat, d0)
    axis = np.cross(d0, v_hat)
    s = np.linalg.norm(axis, axis=1)
    cosang = np.clip(v_hat @ d0, -1.0, 1.0)
    angle = np.arctan2(s, cosang)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(s[:, None] > 1e-6, axis / s[:, None], lateral)
    return axis * (angle * share)[:, None], share


def rate_limit(target: np.ndarray, step: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Follow ``target`` (n, m) from ``start`` (m,), moving at most ``step[k]`` (n,) (Euclidean norm)
    at sample k: the output (n, m) is continuous whatever the target does."""
    out = np.empty_like(target)
    x = np.asarray(start, float).copy()
    for k in range(target.shape[0]):
        d = target[k] - x
        norm = float(np.sqrt(d @ d))
        x = target[k].copy() if norm <= step[k] else x + d * (step[k] / norm)
        out[k] = x
    return out


def hand_command(family: str, c: np.ndarray, C: np.ndarray, *, gain_lin: float, rate_k_s: float,
                 d0: np.ndarray, lateral: np.ndarray, dt: np.ndarray | None = None,
                 state: np.ndarray | None = None) -> HandCommand:
    """Encode command ``c`` (n, 6) and its integral ``C`` (n, 6) as a hand pose offset (see module doc).

    ``d0`` (3,) is the index finger's rest direction and ``lateral`` (3,) the
    hand's rest x axis, world frame; ``dt`` (n,) s the time from the previous
    sample to each (0 for a first sample; None: no rate limit), ``state`` (4,)
    the pointing pose reached before the first sample (default: rest, zeros);
    pointing only.
    """
    n = c.shape[0]
    family = HAND_STYLE.get(family, family)
    fingers = np.broadcast_to(RELAXED, (n, 5, 4)).copy()
    if family in ("mimic", "mirror"):
        return HandCommand(C[:, :3], C[:, 3:], True, fingers)
    if family == "wrist_only":
        theta = WRIST_RANGE * np.tanh(C[:, 3:] / WRIST_RANGE)
        return HandCommand(C[:, :3], theta, False, fingers)
    if family == "rate":
        return HandCommand(rate_k_s * c[:, :3], rate_k_s * c[:, 3:], False, fingers)
    if family == "fingers":  # the hand rests; the fingers bend with the command (rate coding)
        fingers = fingers + np.einsum("nk,kfj->nfj", c, FINGER_CODE)
        return HandCommand(np.zeros((n, 3)), np.zeros((n, 3)), False, fingers)
    if family == "pointing":
        rot, share = _pointing_rotation(c[:, :3], d0, lateral, gain_lin)
        step = np.full(n, np.inf) if dt is None else np.broadcast_to(np.asarray(dt, float), (n,))
        s0 = np.zeros(4) if state is None else np.asarray(state, float)
        rot = rate_limit(rot, POINT_TURN_RATE * step, s0[:3])
        share = rate_limit(share[:, None], POINT_EXTEND_RATE * step, s0[3:])[:, 0]
        # the pointing turn first, then the commanded rotation, composed as matrices
        theta = log_map(exp_map(C[:, 3:]) @ exp_map(rot))
        idx = CURLED[1] * (1.0 - share[:, None])
        fingers = np.broadcast_to(CURLED, (n, 5, 4)).copy()
        fingers[:, 1, 1:] = idx[:, 1:]
        return HandCommand(0.15 * C[:, :3], theta, False, fingers, np.concatenate([rot[-1], share[-1:]]))
    raise ValueError(f"unknown style family {family!r} (known: {', '.join(ALL_FAMILIES)})")
