"""The vetting's settings (:class:`FeatureConfig`, :class:`VetConfig`) and their choices, without numpy.

One definition for the filter (``quality.dtw``, ``quality.vet``) and for the
command line, which builds its options from these defaults without loading
numpy (``cchp --help`` stays fast).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cchp.core.errors import DataError

__all__ = ["DEFAULT_KEYPOINTS", "NAN_POLICIES", "ORIGINS", "FeatureConfig", "VetConfig"]

NAN_POLICIES = ("interpolate", "drop")
ORIGINS = ("world", "clip_start", "wrist")
#: wrist + the five fingertips (OpenPose/MediaPipe order)
DEFAULT_KEYPOINTS: tuple[int, ...] = (0, 4, 8, 12, 16, 20)


@dataclass(frozen=True)
class FeatureConfig:
    """Which per-frame features of a hand clip the vetting DTW compares.

    keypoints: indices into the 21-keypoint layout (default wrist + fingertips).
    origin: "world" (raw world-frame positions), "clip_start" (minus the
    clip's first finite wrist position: the motion, not where the user
    stands), "wrist" (minus the same frame's wrist: hand shape only).
    velocity: append finite-difference velocities (m/s) multiplied by
    ``velocity_scale_s`` (s), so that they weigh like positions (m).
    frame_step: keep every ``frame_step``-th frame (after NaN filling and
    velocities). The default 2 compares 30 Hz clips at 15 Hz, which keeps the
    shape of a 5 s gesture and makes the (exact) DTW four times cheaper; 1
    compares every frame.
    """

    keypoints: tuple[int, ...] = DEFAULT_KEYPOINTS
    origin: str = "clip_start"
    velocity: bool = False
    velocity_scale_s: float = 0.2
    frame_step: int = 2

    def __post_init__(self) -> None:
        kp = tuple(int(k) for k in self.keypoints)
        if not kp or len(set(kp)) != len(kp) or not all(0 <= k < 21 for k in kp):
            raise DataError(f"keypoints must be distinct indices in 0..20, got {self.keypoints}")
        object.__setattr__(self, "keypoints", kp)
        if self.origin not in ORIGINS:
            raise DataError(f"origin must be one of {ORIGINS}, got {self.origin!r}")
        if not self.velocity_scale_s > 0:
            raise DataError("velocity_scale_s must be > 0")
        if int(self.frame_step) != self.frame_step or self.frame_step < 1:
            raise DataError(f"frame_step must be a positive integer, got {self.frame_step!r}")

    @property
    def dim(self) -> int:
        return 3 * len(self.keypoints) * (2 if self.velocity else 1)


@dataclass(frozen=True)
class VetConfig:
    """Vetting settings.

    alpha: accept a user when the one-sided p-value is below it.
    features: which keypoint features the DTW compares.
    window: Sakoe-Chiba band in compared frames, i.e. after ``features.frame_step`` (None = full DTW).
    nan_policy: how NaN frames are handled before the DTW kernel.
    max_nan_fraction: clips with a larger fraction of missing keypoint
    coordinates are excluded. redo_ratio: a clip is named for redo when the
    distance to its nearest same-label clip is at least ``redo_ratio`` times
    the user's median distance between clips of different labels.
    """

    alpha: float = 1e-4
    features: FeatureConfig = field(default_factory=FeatureConfig)
    window: int | None = None
    nan_policy: str = "interpolate"
    max_nan_fraction: float = 0.5
    redo_ratio: float = 0.75

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise DataError(f"alpha must be in (0, 1), got {self.alpha}")
        if self.window is not None and (int(self.window) != self.window or self.window < 1):
            raise DataError(f"window must be a positive number of frames or None, got {self.window}")
        if self.nan_policy not in NAN_POLICIES:
            raise DataError(f"nan_policy must be one of {NAN_POLICIES}, got {self.nan_policy!r}")
        if not 0 <= self.max_nan_fraction < 1:
            raise DataError("max_nan_fraction must be in [0, 1)")
        if not self.redo_ratio > 0:
            raise DataError("redo_ratio must be > 0")

    def to_dict(self) -> dict:
        f = self.features
        return {"alpha": self.alpha, "window": self.window, "nan_policy": self.nan_policy,
                "max_nan_fraction": self.max_nan_fraction, "redo_ratio": self.redo_ratio,
                "features": {"keypoints": list(f.keypoints), "origin": f.origin, "velocity": f.velocity,
                             "velocity_scale_s": f.velocity_scale_s, "frame_step": f.frame_step}}
