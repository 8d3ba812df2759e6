"""The sensing model: what two cameras and their detectors report about the hand and the box.

Everything is vectorised over frames. Inputs are true 3D points (metres,
world frame); outputs are distorted pixels of each camera (NaN = not
detected) with detector confidences, ArUco marker corners, and the frame
clock (capture and receive times in int nanoseconds, dropped frames).

Hand keypoints: Gaussian pixel noise whose sigma grows as the confidence
falls (fingertips noisier), confidences ~ Beta, reduced when the palm is
seen edge-on (fingers overlap); missed keypoints, whole-hand misses and
occlusion episodes (the hand hidden in one camera for 0.3-1.5 s); points
outside the image are not detected. Markers: a face is detected when it
faces the camera within ``max_marker_angle_deg`` and lies inside the image,
minus random misses that grow with the box's speed (motion blur); corner
noise is Gaussian. Clock: nominal ``1 / fps`` exposure times, capture
timestamps with jitter, receive (log) times after a latency, dropped frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.geometry import CameraModel

_TIP = np.zeros(21, dtype=bool)
_TIP[[3, 4, 7, 8, 11, 12, 15, 16, 19, 20]] = True  # distal keypoints: noisier, more often occluded


@dataclass(frozen=True)
class SensingSpec:
    """Noise and failure levels of the cameras and detectors (pixels, probabilities per frame, seconds)."""

    fps: float = 30.0
    kp_sigma_px: float = 1.2
    tip_sigma_factor: float = 1.4
    kp_miss: float = 0.02
    hand_miss: float = 0.01
    occlusion_rate_hz: float = 0.02
    occlusion_s: tuple[float, float] = (0.3, 1.5)
    corner_sigma_px: float = 0.35
    marker_miss: float = 0.03
    marker_blur_s_per_m: float = 1.5
    max_marker_angle_deg: float = 72.0
    drop_prob: float = 0.004
    jitter_ms: float = 1.5
    latency_ms: tuple[float, float] = (18.0, 35.0)

    def __post_init__(self) -> None:
        probs = (self.kp_miss, self.hand_miss, self.marker_miss, self.drop_prob)
        if not all(0 <= p < 1 for p in probs):
            raise DataError("sensing probabilities must be in [0, 1)")
        if not (self.fps > 0 and self.kp_sigma_px >= 0 and self.corner_sigma_px >= 0 and self.jitter_ms >= 0):
            raise DataError("fps must be > 0 and noise levels >= 0")
        if not (0 < self.occlusion_s[0] <= self.occlusion_s[1] and 0 <= self.latency_ms[0] <= self.latency_ms[1]):
            raise DataError("occlusion_s and latency_ms are (low, high) ranges")
        if not 0 < self.max_marker_angle_deg < 90:
            raise DataError("max_marker_angle_deg must be in (0, 90)")

    def params(self) -> dict:
        return asdict(self)


def _inside(cam: CameraModel, uv: np.ndarray) -> np.ndarray:
    return ((uv[..., 0] >= 0) & (uv[..., 0] <= cam.width - 1) & (uv[..., 1] >= 0)
            & (uv[..., 1] <= cam.height - 1))


def _episodes(n: int, fps: float, rate_hz: float, span: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """(n,) bool: frames inside random episodes (Poisson starts, uniform lengths)."""
    mask = np.zeros(n, dtype=bool)
    k = rng.poisson(rate_hz * n / fps)
    starts = rng.integers(0, max(n, 1), k)
    lengths = (rng.uniform(*span, k) * fps).astype(int) + 1
    for s, ln in zip(starts, lengths):
        mask[s:s + ln] = True
    return mask


def sense_hand(cameras: tuple[CameraModel, ...], keypoints: np.ndarray, R_hand: np.ndarray,
               spec: SensingSpec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """2D hand detections in every camera.

    ``keypoints`` (n, 21, 3) m and ``R_hand`` (n, 3, 3) hand->world (its
    third column is the dorsal normal), world frame. Returns ``uv`` (C, n, 21, 2)
    distorted pixels (NaN = missed) and ``conf`` (C, n, 21) in [0, 1] (0 = missed).
    """
    kp = np.asarray(keypoints, dtype=float)
    n = kp.shape[0]
    uvs, confs = [], []
    for cam in cameras:
        uv = cam.project(kp)
        view = cam.center - kp[:, 0]
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        face_on = np.abs(np.einsum("ni,ni->n", R_hand[:, :, 2], view))  # 1 face-on, 0 edge-on
        conf = rng.beta(9.0, 2.0, (n, 21))
        fingers = np.ones(21, dtype=bool)
        fingers[[0, 1, 5, 9, 13, 17]] = False
        conf = np.where(fingers, conf * (0.55 + 0.45 * face_on[:, None]), conf)
        sigma = spec.kp_sigma_px * np.where(_TIP, spec.tip_sigma_factor, 1.0) * (0.6 + 1.6 * (1.0 - conf))
        uv = uv + rng.normal(size=uv.shape) * sigma[..., None]
        p_miss = spec.kp_miss + np.where(_TIP, 0.12, 0.0) * (1.0 - face_on[:, None])
        miss = rng.random((n, 21)) < p_miss
        miss |= np.asarray(rng.random(n) < spec.hand_miss)[:, None]
        miss |= _episodes(n, spec.fps, spec.occlusion_rate_hz, spec.occlusion_s, rng)[:, None]
        miss |= ~_inside(cam, uv) | ~np.all(np.isfinite(uv), axis=-1)
        uv[miss] = np.nan
        conf = np.where(miss, 0.0, conf)
        uvs.append(uv)
        confs.append(conf)
    return np.stack(uvs), np.stack(confs)


def sense_markers(cameras: tuple[CameraModel, ...], corners_box: np.ndarray, normals_box: np.ndarray,
                  position: np.ndarray, R_box: np.ndarray, spec: SensingSpec,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """ArUco detections in every camera.

    ``corners_box`` (M, 4, 3) marker corners and ``normals_box`` (M, 3) face
    normals in the box frame; box pose ``position`` (n, 3) m, ``R_box``
    (n, 3, 3) box->world. Returns ``corners`` (C, n, M, 4, 2) distorted pixels
    and ``seen`` (C, n, M) bool.
    """
    Xw = np.einsum("nij,mkj->nmki", R_box, corners_box) + position[:, None, None, :]
    Nw = np.einsum("nij,mj->nmi", R_box, normals_box)
    centre = Xw.mean(axis=2)
    speed = np.linalg.norm(np.diff(position, axis=0, prepend=position[:1]), axis=1) * spec.fps
    cos_max = np.cos(np.deg2rad(spec.max_marker_angle_deg))
    out, seen_all = [], []
    for cam in cameras:
        view = cam.center - centre
        view /= np.linalg.norm(view, axis=-1, keepdims=True)
        facing = np.einsum("nmi,nmi->nm", Nw, view) > cos_max
        uv = cam.project(Xw) + rng.normal(0.0, spec.corner_sigma_px, Xw.shape[:-1] + (2,))
        inside = np.all(_inside(cam, uv), axis=-1)
        p_miss = np.clip(spec.marker_miss + spec.marker_blur_s_per_m * 0.05 * speed, 0, 0.9)
        seen = facing & inside & (rng.random(facing.shape) >= p_miss[:, None])
        out.append(uv)
        seen_all.append(seen)
    return np.stack(out), np.stack(seen_all)


@dataclass(frozen=True, eq=False)
class FrameClock:
    """``exposure_ns`` (n,) true exposure times; per camera ``capture_ns`` (C, n) reported capture times,
    ``receive_ns`` (C, n) receive times, ``dropped`` (C, n) bool."""

    exposure_ns: np.ndarray
    capture_ns: np.ndarray
    receive_ns: np.ndarray
    dropped: np.ndarray


def frame_clock(t_s: np.ndarray, n_cams: int, t0_ns: int, spec: SensingSpec, rng: np.random.Generator) -> FrameClock:
    """Camera timestamps for frames at session times ``t_s`` (n,) s, session start ``t0_ns``."""
    exposure = t0_ns + np.round(np.asarray(t_s) * 1e9).astype(np.int64)
    n = exposure.shape[0]
    jitter = np.round(rng.normal(0.0, spec.jitter_ms * 1e6, (n_cams, n))).astype(np.int64)
    capture = exposure[None, :] + jitter
    # keep each camera's capture stamps strictly increasing
    capture = np.maximum.accumulate(capture, axis=1)
    latency = np.round(rng.uniform(*spec.latency_ms, (n_cams, n)) * 1e6).astype(np.int64)
    dropped = rng.random((n_cams, n)) < spec.drop_prob
    return FrameClock(exposure, capture, capture + latency, dropped)
