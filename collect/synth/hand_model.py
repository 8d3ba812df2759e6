"""Kinematic right hand: 21 keypoints (OpenPose order) from a wrist pose and joint angles.

Hand frame (right hand, origin at the wrist keypoint): +y from the wrist
towards the middle finger's base, +z out of the back of the hand (dorsal
normal), +x = y cross z (towards the little finger). Fingers flex towards
the palm (-z). Each finger has four angles, in radians:
``(abduction, mcp_flexion, pip_flexion, dip_flexion)`` (the thumb's are its
CMC abduction, CMC, MCP and IP flexion). Bones are rigid, so every bone
length is the user's constant ``HandShape.bone_lengths`` at every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.hand_topology import BONES, N_KEYPOINTS
from cchp.core.so3 import exp_map

#: Reference (scale 1, ~19 cm hand) finger bases in the hand frame, metres: thumb CMC, then index..little MCP.
_BASES = np.array([[-0.022, 0.022, -0.012], [-0.026, 0.088, 0.0], [-0.006, 0.092, 0.0],
                   [0.012, 0.086, 0.0], [0.029, 0.076, 0.0]])
#: Reference phalanx lengths (m) of the three bones beyond each base, thumb..little.
_PHALANGES = np.array([[0.044, 0.032, 0.027], [0.042, 0.025, 0.021], [0.046, 0.028, 0.022],
                       [0.043, 0.027, 0.021], [0.034, 0.020, 0.019]])
#: Rest direction of each finger in the hand frame (unit, palm plane; the thumb points out and forward).
_DIRS = np.array([[-0.72, 0.60, -0.35], [-0.10, 1.0, 0.0], [0.0, 1.0, 0.0], [0.10, 1.0, 0.0], [0.22, 1.0, 0.0]])
_DIRS = _DIRS / np.linalg.norm(_DIRS, axis=1, keepdims=True)


@dataclass(frozen=True, eq=False)
class HandShape:
    """A user's hand: ``bases`` (5, 3) finger bases in the hand frame and ``phalanges`` (5, 3) lengths, metres."""

    bases: np.ndarray
    phalanges: np.ndarray

    def __post_init__(self) -> None:
        b, p = np.asarray(self.bases, float), np.asarray(self.phalanges, float)
        if b.shape != (5, 3) or p.shape != (5, 3) or not (np.all(np.isfinite(b)) and np.all(p > 0)):
            raise DataError("HandShape needs finite bases (5, 3) and positive phalanges (5, 3), metres")
        object.__setattr__(self, "bases", b)
        object.__setattr__(self, "phalanges", p)

    @classmethod
    def scaled(cls, scale: float = 1.0, jitter: np.ndarray | None = None) -> "HandShape":
        """The reference hand scaled by ``scale`` (1.0 ~ 19 cm long), with optional per-bone factors (20,)."""
        if not 0.5 < scale < 1.5:
            raise DataError(f"hand scale {scale} outside (0.5, 1.5)")
        j = np.ones(20) if jitter is None else np.asarray(jitter, float)
        if j.shape != (20,):
            raise DataError("bone jitter must be 20 factors")
        j = j.reshape(5, 4)
        return cls(_BASES * scale * j[:, :1], _PHALANGES * scale * j[:, 1:])

    @property
    def bone_lengths(self) -> np.ndarray:
        """(20,) bone lengths in ``collect.hand_topology.BONES`` order, metres."""
        out = np.empty(20)
        for f in range(5):
            out[4 * f] = np.linalg.norm(self.bases[f])
            out[4 * f + 1: 4 * f + 4] = self.phalanges[f]
        return out


def _frame_of(direction: np.ndarray) -> np.ndarray:
    """(3, 3) columns (lateral, along, normal) of a finger whose rest direction is ``direction``."""
    along = direction / np.linalg.norm(direction)
    lateral = np.cross(along, np.array([0.0, 0.0, 1.0]))
    lateral /= np.linalg.norm(lateral)
    normal = np.cross(lateral, along)
    return np.stack([lateral, along, normal], axis=1)


_FINGER_FRAMES = np.stack([_frame_of(d) for d in _DIRS])  # (5, 3, 3)


def hand_keypoints_local(shape: HandShape, angles: np.ndarray) -> np.ndarray:
    """Keypoints in the hand frame: ``angles`` (n, 5, 4) rad -> (n, 21, 3) metres.

    Abduction turns a finger about its normal; flexion turns the following
    bones about the finger's lateral axis, towards the palm.
    """
    a = np.asarray(angles, dtype=float)
    if a.ndim != 3 or a.shape[1:] != (5, 4):
        raise DataError(f"finger angles must be (n, 5, 4) radians, got {a.shape}")
    n = a.shape[0]
    out = np.zeros((n, N_KEYPOINTS, 3))
    for f in range(5):
        frame = _FINGER_FRAMES[f]
        R = exp_map(a[:, f, 0:1] * frame[:, 2]) @ frame          # (n, 3, 3) after abduction
        pos = np.broadcast_to(shape.bases[f], (n, 3)).copy()
        out[:, 1 + 4 * f] = pos
        for j in range(3):
            lat = R[:, :, 0]
            R = exp_map(-a[:, f, j + 1:j + 2] * lat) @ R  # flex towards the palm (-normal)
            pos = pos + R[:, :, 1] * shape.phalanges[f, j]
            out[:, 2 + 4 * f + j] = pos
    return out


def hand_keypoints(shape: HandShape, wrist: np.ndarray, R_hand: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """World keypoints (n, 21, 3) metres from the wrist position (n, 3) m, world frame,
    hand orientation ``R_hand`` (n, 3, 3) hand->world, and finger angles (n, 5, 4) rad."""
    local = hand_keypoints_local(shape, angles)
    return np.asarray(wrist, float)[:, None, :] + np.einsum("nij,nkj->nki", R_hand, local)


def bone_lengths(keypoints: np.ndarray) -> np.ndarray:
    """(n, 21, 3) keypoints -> (n, 20) bone lengths (``BONES`` order), NaN where a keypoint is missing."""
    kp = np.asarray(keypoints, dtype=float)
    parent = np.array([p for p, _ in BONES])
    child = np.array([c for _, c in BONES])
    return np.linalg.norm(kp[:, child] - kp[:, parent], axis=-1)


def hand_axes(keypoints: np.ndarray) -> np.ndarray:
    """(n, 21, 3) keypoints -> (n, 3, 3) hand frame (columns x, y, z, world frame) from wrist, index and little MCP.

    y points from the wrist to the middle of the index and little bases, z is
    the dorsal normal of the palm triangle (right hand), x = y cross z.
    """
    kp = np.asarray(keypoints, dtype=float)
    w, i, l = kp[:, 0], kp[:, 5], kp[:, 17]
    y = 0.5 * (i + l) - w
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    across = l - i
    z = np.cross(across, y)
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)
