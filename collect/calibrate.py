"""Stereo calibration from ChArUco views: intrinsics, extrinsics and the table world frame.

Steps (OpenCV conventions throughout, see :mod:`collect.geometry`):

1. ChArUco corners are detected in every image (``cv2.aruco.CharucoDetector``).
2. Per camera, ``cv2.calibrateCamera`` over the views with at least
   ``min_corners`` corners; views whose RMS reprojection error exceeds
   ``outlier_factor`` x the median (and ``min_outlier_px``) are dropped and
   the camera is calibrated again (outlier-frame rejection).
3. ``cv2.stereoCalibrate`` with fixed intrinsics over the image pairs in
   which both cameras see the board gives camera 1 relative to camera 0;
   the stereo epipolar error is the mean distance (pixels) of the common
   corners to their epipolar lines.
4. The world frame is the board lying on the table in pair ``world_index``
   (see :mod:`collect.board`): camera 0's pose is solved from that view.

The result is refused (DataError naming the reason) when a per-camera RMS,
the stereo RMS or the epipolar error is above its threshold, or too few
views remain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.board import R_WORLD_BOARD, BoardSpec, make_board
from collect.geometry import Calibration, CameraModel


@dataclass(frozen=True)
class CalibrationConfig:
    """Thresholds (pixels) and view requirements of :func:`calibrate_stereo`; ``fix_k3`` keeps the
    sixth-order radial term at 0 (webcam lenses; it overfits otherwise)."""

    min_corners: int = 8
    min_views: int = 6
    outlier_factor: float = 3.0
    min_outlier_px: float = 0.5
    max_rms_px: float = 1.0
    max_epipolar_px: float = 1.5
    world_index: int = 0
    fix_k3: bool = True

    def __post_init__(self) -> None:
        if self.min_corners < 6:
            raise DataError("min_corners must be at least 6 (OpenCV needs 6 points per view)")
        if self.min_views < 3:
            raise DataError("min_views must be at least 3")
        if not (self.outlier_factor > 1 and self.max_rms_px > 0 and self.max_epipolar_px > 0):
            raise DataError("outlier_factor must exceed 1 and the error thresholds be positive")
        if self.world_index < 0:
            raise DataError("world_index must be >= 0")


@dataclass(frozen=True, eq=False)
class BoardView:
    """ChArUco corners found in one image: ``ids`` (n,) int, ``pixels`` (n, 2), ``object_points`` (n, 3) m."""

    ids: np.ndarray
    pixels: np.ndarray
    object_points: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


def detect_board(images: Sequence[np.ndarray], spec: BoardSpec) -> list[BoardView | None]:
    """ChArUco corners of each image (grey or BGR); None where the board was not found."""
    import cv2

    board = make_board(spec)
    detector = cv2.aruco.CharucoDetector(board)
    corners_b = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
    size = None
    out: list[BoardView | None] = []
    for img in images:
        if img is None or img.ndim not in (2, 3):
            raise DataError("calibration images must be grey or BGR arrays")
        if size is None:
            size = img.shape[:2]
        elif img.shape[:2] != size:
            raise DataError(f"calibration images of one camera differ in size: {img.shape[:2]} vs {size}")
        cc, ci, _, _ = detector.detectBoard(img)
        if ci is None or len(ci) < 4:
            out.append(None)
            continue
        ids = ci.ravel().astype(int)
        out.append(BoardView(ids, cc.reshape(-1, 2).astype(np.float64), corners_b[ids]))
    return out


def _calibrate_one(views: list[BoardView], size_wh: tuple[int, int], cfg: CalibrationConfig, name: str):
    """Intrinsics of one camera with outlier-view rejection; returns K, dist, rms, kept indices, per-view errors."""
    import cv2

    keep = [i for i, v in enumerate(views) if v is not None and len(v) >= cfg.min_corners]
    for _ in range(3):
        if len(keep) < cfg.min_views:
            raise DataError(f"{name}: only {len(keep)} usable board views (need {cfg.min_views}); "
                            f"record more views with the whole board visible")
        obj = [views[i].object_points.astype(np.float32) for i in keep]
        img = [views[i].pixels.astype(np.float32) for i in keep]
        flags = cv2.CALIB_FIX_K3 if cfg.fix_k3 else 0
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size_wh, None, None, flags=flags)
        errs = np.array([np.sqrt(np.mean(np.sum((cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2) - p) ** 2,
                                                  axis=1))) for o, p, r, t in zip(obj, img, rvecs, tvecs)])
        limit = max(cfg.outlier_factor * float(np.median(errs)), cfg.min_outlier_px)
        bad = errs > limit
        if not bad.any():
            return K, dist.ravel()[:5], float(rms), keep, errs
        keep = [k for k, b in zip(keep, bad) if not b]
    return K, dist.ravel()[:5], float(rms), keep, errs


def _common(a: BoardView, b: BoardView):
    ids, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    return a.object_points[ia], a.pixels[ia], b.pixels[ib]


def _epipolar_px(F: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Symmetric point-to-epipolar-line distances (pixels) for undistorted points (n, 2)."""
    h0 = np.hstack([p0, np.ones((len(p0), 1))])
    h1 = np.hstack([p1, np.ones((len(p1), 1))])
    l1 = h0 @ F.T
    l0 = h1 @ F
    d1 = np.abs(np.sum(l1 * h1, axis=1)) / np.hypot(l1[:, 0], l1[:, 1])
    d0 = np.abs(np.sum(l0 * h0, axis=1)) / np.hypot(l0[:, 0], l0[:, 1])
    return 0.5 * (d0 + d1)


def _stereo(views0, views1, K0, d0, K1, d1, size_wh, cfg):
    import cv2

    pairs = [i for i, (a, b) in enumerate(zip(views0, views1))
             if a is not None and b is not None and len(np.intersect1d(a.ids, b.ids)) >= cfg.min_corners]
    if len(pairs) < cfg.min_views // 2:
        raise DataError(f"only {len(pairs)} image pairs show the board in both cameras "
                        f"(need {cfg.min_views // 2}); hold the board where both cameras see it")
    common = [_common(views0[i], views1[i]) for i in pairs]
    obj = [c[0].astype(np.float32) for c in common]
    p0 = [c[1].astype(np.float32) for c in common]
    p1 = [c[2].astype(np.float32) for c in common]
    rms, *_, R, T, E, F = cv2.stereoCalibrate(obj, p0, p1, K0, d0, K1, d1, size_wh, flags=cv2.CALIB_FIX_INTRINSIC)
    u0 = np.concatenate([cv2.undistortPoints(p.reshape(-1, 1, 2), K0, d0, P=K0).reshape(-1, 2) for p in p0])
    u1 = np.concatenate([cv2.undistortPoints(p.reshape(-1, 1, 2), K1, d1, P=K1).reshape(-1, 2) for p in p1])
    Kinv0, Kinv1 = np.linalg.inv(K0), np.linalg.inv(K1)
    tx = np.array([[0, -T[2, 0], T[1, 0]], [T[2, 0], 0, -T[0, 0]], [-T[1, 0], T[0, 0], 0]])
    F_und = Kinv1.T @ tx @ R @ Kinv0
    epi = float(np.mean(_epipolar_px(F_und, u0, u1)))
    return R, T.ravel(), float(rms), epi, len(pairs)


def _world_pose(view: BoardView | None, K, dist, name: str):
    """World -> camera (R, t) from a view of the board lying on the table."""
    import cv2

    if view is None or len(view) < 6:
        raise DataError(f"{name}: the world-frame view does not show the board (need it lying on the table, "
                        f"fully visible)")
    ok, rvec, tvec = cv2.solvePnP(view.object_points, view.pixels, K, dist)
    if not ok:
        raise DataError(f"{name}: could not solve the board pose in the world-frame view")
    R_cb = cv2.Rodrigues(rvec)[0]
    R_cw = R_cb @ R_WORLD_BOARD.T  # world -> camera (board and world share the origin)
    return R_cw, tvec.ravel()


def calibrate_stereo(images0: Sequence[np.ndarray], images1: Sequence[np.ndarray], spec: BoardSpec,
                     config: CalibrationConfig | None = None, names=("cam0", "cam1"),
                     serials=("", "")) -> Calibration:
    """Calibrate a camera pair from synchronised image pairs of a ChArUco board.

    ``images0[i]`` and ``images1[i]`` are taken at the same moment; pair ``config.world_index`` shows the
    board lying on the table and defines the world frame. Returns a :class:`Calibration` whose ``metrics``
    hold per-camera RMS (px), views used/rejected, stereo RMS (px), epipolar error (px) and baseline (m).
    """
    cfg = config or CalibrationConfig()
    if len(images0) != len(images1) or not len(images0):
        raise DataError(f"need the same, non-zero number of images per camera, got {len(images0)} and {len(images1)}")
    if cfg.world_index >= len(images0):
        raise DataError(f"world_index {cfg.world_index} is beyond the {len(images0)} image pairs")
    sizes = {images0[0].shape[:2], images1[0].shape[:2]}
    if len(sizes) != 1:
        raise DataError(f"the cameras' image sizes differ ({sorted(sizes)}); calibrate at the recording resolution")
    h, w = images0[0].shape[:2]
    views = [detect_board(images0, spec), detect_board(images1, spec)]
    intr = [_calibrate_one(v, (w, h), cfg, n) for v, n in zip(views, names)]
    (K0, d0, rms0, keep0, _), (K1, d1, rms1, keep1, _) = intr
    R01, T01, srms, epi, n_pairs = _stereo(views[0], views[1], K0, d0, K1, d1, (w, h), cfg)
    R0, t0 = _world_pose(views[0][cfg.world_index], K0, d0, names[0])
    R1, t1 = R01 @ R0, R01 @ t0 + T01
    cams = (CameraModel(names[0], w, h, K0, d0, R0, t0, serials[0]),
            CameraModel(names[1], w, h, K1, d1, R1, t1, serials[1]))
    metrics = {"rms_px": {names[0]: rms0, names[1]: rms1},
               "views_used": {names[0]: len(keep0), names[1]: len(keep1)},
               "views_rejected": {names[0]: sum(v is not None for v in views[0]) - len(keep0),
                                  names[1]: sum(v is not None for v in views[1]) - len(keep1)},
               "stereo_rms_px": srms, "epipolar_px": epi, "stereo_pairs": n_pairs,
               "baseline_m": float(np.linalg.norm(T01)), "board": spec.to_dict()}
    _refuse_if_bad(metrics, cfg)
    return Calibration(cams, metrics)


def _refuse_if_bad(metrics: dict, cfg: CalibrationConfig) -> None:
    for name, rms in metrics["rms_px"].items():
        if not rms <= cfg.max_rms_px:
            raise DataError(f"calibration refused: {name} RMS reprojection error {rms:.2f} px > {cfg.max_rms_px} px "
                            f"(blurred or moving views? record sharper views or raise --max-rms)")
    if not metrics["stereo_rms_px"] <= cfg.max_rms_px * 1.5:
        raise DataError(f"calibration refused: stereo RMS {metrics['stereo_rms_px']:.2f} px is too high "
                        f"(are the image pairs really synchronised?)")
    if not metrics["epipolar_px"] <= cfg.max_epipolar_px:
        raise DataError(f"calibration refused: epipolar error {metrics['epipolar_px']:.2f} px > "
                        f"{cfg.max_epipolar_px} px (cameras moved during calibration, or pairs out of sync)")
