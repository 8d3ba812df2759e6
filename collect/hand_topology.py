"""The 21-keypoint right-hand layout (OpenPose / MediaPipe order).

Index 0 is the wrist, then four keypoints per finger from the base to the tip,
thumb (1-4), index (5-8), middle (9-12), ring (13-16), little (17-20).
"""

from __future__ import annotations

N_KEYPOINTS = 21
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
KEYPOINT_NAMES: tuple[str, ...] = ("wrist",) + tuple(
    f"{f}_{j}" for f in FINGERS for j in ("mcp", "pip", "dip", "tip"))
#: (parent, child) bones, 20 of them: wrist to each finger base, then along each finger.
BONES: tuple[tuple[int, int], ...] = tuple(
    pair for f in range(5) for pair in [(0, 1 + 4 * f)] + [(1 + 4 * f + j, 2 + 4 * f + j) for j in range(3)])
