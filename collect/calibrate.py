"""Stereo calibration from ChArUco views: intrinsics, extrinsics and the table world frame.

Steps (OpenCV conventions throughout, see :mod:`collect.geometry`):

1. ChArUco corners are detected in every image (``cv2.aruco.CharucoDetector``).
2. Per camera, ``cv2.calibrateCamera`` over the views with at least
   ``min_corners`` corners (terms fixed as the config says: ``k3`` by default,
   the principal point, the tangential terms or all distortion); views whose
   RMS reprojection error exceeds ``outlier_factor`` x the median (and
   ``min_outlier_px``) are dropped and the camera is calibrated again
   (outlier-frame rejection). With known intrinsics (``intrinsics``) only the
   board poses are solved, ``K`` and ``dist`` are kept as given.
3. ``cv2.stereoCalibrate`` with fixed intrinsics over the image pairs in
   which both cameras see the board gives camera 1 relative to camera 0;
   the stereo epipolar error is the mean distance (pixels) of the common
   corners to their epipolar lines.
4. The world frame is the board lying on the table in the world view pair
   (``world_view``: first, last or an index; see :mod:`collect.board`):
   camera 0's pose is solved from that view, and :mod:`collect.world_check`
   checks against the session's other views that the board lay level.

The result is refused (DataError naming the reason) when a per-camera RMS,
the stereo RMS or the epipolar error is above its threshold, too few views
remain, or the world view fails the level check (unless
``accept_tilted_world``). The metrics name the views without a board, with
too few corners and rejected as outliers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.board import R_WORLD_BOARD, BoardSpec, make_board
from collect.geometry import Calibration, CameraModel
from collect.world_check import BoardPlane, check_world_view


@dataclass(frozen=True)
class CalibrationConfig:
    """Thresholds (pixels, degrees), view requirements and fixed terms of :func:`calibrate_stereo`.

    ``fix_k3`` keeps the sixth-order radial term at 0 (webcam lenses overfit it); ``fix_principal_point``
    keeps the principal point at the image centre; ``zero_tangent`` holds p1 = p2 = 0; ``no_distortion``
    holds every distortion term at 0. ``world_view``: ``"first"``, ``"last"`` or a view-pair index (from 0).
    """

    min_corners: int = 8
    min_views: int = 6
    outlier_factor: float = 3.0
    min_outlier_px: float = 0.5
    max_rms_px: float = 1.0
    max_epipolar_px: float = 1.5
    world_view: int | str = "first"
    fix_k3: bool = True
    fix_principal_point: bool = False
    zero_tangent: bool = False
    no_distortion: bool = False
    max_world_tilt_deg: float = 10.0
    min_world_facing_deg: float = 30.0
    accept_tilted_world: bool = False

    def __post_init__(self) -> None:
        if self.min_corners < 6:
            raise DataError("min_corners must be at least 6 (OpenCV needs 6 points per view)")
        if self.min_views < 3:
            raise DataError("min_views must be at least 3")
        if not (self.outlier_factor > 1 and self.max_rms_px > 0 and self.max_epipolar_px > 0):
            raise DataError("outlier_factor must exceed 1 and the error thresholds be positive")
        if not (isinstance(self.world_view, int) and self.world_view >= 0) and self.world_view not in ("first",
                                                                                                        "last"):
            raise DataError(f"world_view must be 'first', 'last' or a view-pair index >= 0, got {self.world_view!r}")
        if not (0 < self.max_world_tilt_deg < 90 and 0 <= self.min_world_facing_deg < 90):
            raise DataError("max_world_tilt_deg must be in (0, 90) and min_world_facing_deg in [0, 90)")

    def world_index(self, n_pairs: int) -> int:
        """The index of the world view among ``n_pairs`` view pairs."""
        wv = self.world_view
        i = {"first": 0, "last": n_pairs - 1}.get(wv, -1) if isinstance(wv, str) else wv  # -1: an unknown name
        if not 0 <= i < n_pairs:
            raise DataError(f"world view {self.world_view} is beyond the {n_pairs} view pairs (0..{n_pairs - 1})")
        return int(i)

    def flags(self) -> int:
        """``cv2.calibrateCamera`` flags of the fixed terms."""
        import cv2

        f = cv2.CALIB_FIX_K3 if self.fix_k3 else 0
        if self.fix_principal_point:
            f |= cv2.CALIB_FIX_PRINCIPAL_POINT
        if self.zero_tangent:
            f |= cv2.CALIB_ZERO_TANGENT_DIST
        if self.no_distortion:
            f |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
        return f

    def fixed_terms(self) -> list[str]:
        """Names of the terms held fixed (for the metrics)."""
        names = [("k3", self.fix_k3 or self.no_distortion), ("principal_point", self.fix_principal_point),
                 ("p1_p2", self.zero_tangent or self.no_distortion), ("k1_k2", self.no_distortion)]
        return [n for n, on in names if on]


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


def _view_errors(obj, img, rvecs, tvecs, K, dist) -> np.ndarray:
    """Per-view RMS reprojection error (px) of board poses ``rvecs``, ``tvecs``."""
    import cv2

    return np.array([np.sqrt(np.mean(np.sum((cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2) - p) ** 2,
                                            axis=1))) for o, p, r, t in zip(obj, img, rvecs, tvecs)])


def _fit(obj, img, size_wh, cfg: CalibrationConfig, fixed: CameraModel | None):
    """K, dist, RMS and per-view errors over the views ``obj``/``img`` (float32 lists)."""
    import cv2

    if fixed is None:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size_wh, None, None, flags=cfg.flags())
        return K, dist.ravel()[:5], float(rms), _view_errors(obj, img, rvecs, tvecs, K, dist)
    K, dist = fixed.K, fixed.dist
    poses = [cv2.solvePnP(o.astype(np.float64), p.astype(np.float64), K, dist)[1:] for o, p in zip(obj, img)]
    errs = _view_errors(obj, img, [r for r, _ in poses], [t for _, t in poses], K, dist)
    n = np.array([len(o) for o in obj])
    return K, dist, float(np.sqrt(np.sum(errs**2 * n) / n.sum())), errs


def _calibrate_one(views: list[BoardView | None], size_wh: tuple[int, int], cfg: CalibrationConfig, name: str,
                   fixed: CameraModel | None = None):
    """Intrinsics of one camera with outlier-view rejection (``fixed``: K and dist given, only checked);
    returns K, dist, rms, kept view indices, per-view errors."""
    keep = [i for i, v in enumerate(views) if v is not None and len(v) >= cfg.min_corners]
    for _ in range(3):
        if len(keep) < cfg.min_views:
            raise DataError(f"{name}: only {len(keep)} usable board views (need {cfg.min_views}); "
                            f"record more views with the whole board visible")
        kept = [cast(BoardView, views[i]) for i in keep]  # keep holds views that are there
        obj = [v.object_points.astype(np.float32) for v in kept]
        img = [v.pixels.astype(np.float32) for v in kept]
        K, dist, rms, errs = _fit(obj, img, size_wh, cfg, fixed)
        limit = max(cfg.outlier_factor * float(np.median(errs)), cfg.min_outlier_px)
        bad = errs > limit
        if not bad.any():
            return K, dist, rms, keep, errs
        keep = [k for k, b in zip(keep, bad) if not b]
    return K, dist, rms, keep, errs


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


def _board_planes(views: list[BoardView | None], K, dist, spec: BoardSpec) -> dict[int, BoardPlane]:
    """The board plane (camera frame) of every view with at least 6 corners (:mod:`collect.world_check`)."""
    import cv2

    w, h = spec.size_m
    centre_b = np.array([w / 2, h / 2, 0.0])
    out = {}
    for i, v in enumerate(views):
        if v is None or len(v) < 6:
            continue
        ok, rvec, tvec = cv2.solvePnP(v.object_points, v.pixels, K, dist)
        if ok:
            R_cb = cv2.Rodrigues(rvec)[0]
            out[i] = BoardPlane(R_cb @ np.array([0.0, 0.0, -1.0]), R_cb @ centre_b + tvec.ravel())
    return out


def _view_lists(views, keep, names, min_corners: int) -> dict[str, list[str]]:
    """View names without a board, with fewer than ``min_corners`` corners, and rejected as outliers."""
    found = [i for i, v in enumerate(views) if v is not None]
    few = [i for i in found if len(views[i]) < min_corners]
    return {"without_board": [names[i] for i, v in enumerate(views) if v is None],
            "few_corners": [names[i] for i in few],
            "outliers": [names[i] for i in found if i not in keep and i not in few]}


def _view_metrics(views, keeps, cams, view_names, min_corners: int) -> dict:
    """``views_used`` / ``views_rejected`` counts and the names of the views not used, per camera."""
    lists = [_view_lists(v, k, n, min_corners) for v, k, n in zip(views, keeps, view_names)]
    out: dict[str, dict] = {"views_used": {c: len(k) for c, k in zip(cams, keeps)},
           "views_rejected": {c: sum(v is not None for v in vs) - len(k) for c, vs, k in zip(cams, views, keeps)}}
    for key in ("without_board", "few_corners", "outliers"):
        out[f"views_{key}"] = {c: lst[key] for c, lst in zip(cams, lists)}
    return out


def calibrate_stereo(images0: Sequence[np.ndarray], images1: Sequence[np.ndarray], spec: BoardSpec,
                     config: CalibrationConfig | None = None, names=("cam0", "cam1"), serials=("", ""),
                     view_names: tuple[Sequence[str], Sequence[str]] | None = None,
                     intrinsics: tuple[CameraModel, CameraModel] | None = None) -> Calibration:
    """Calibrate a camera pair from synchronised image pairs of a ChArUco board.

    ``images0[i]`` and ``images1[i]`` are taken at the same moment (grey or BGR); the pair
    ``config.world_view`` shows the board lying on the table and defines the world frame. ``view_names``
    (one list of names per camera, e.g. file names) name the views in the metrics; ``intrinsics`` keeps
    each camera's K and dist as given. Returns a :class:`Calibration` whose ``metrics`` hold per-camera
    RMS (px), views used/rejected and which, stereo RMS (px), epipolar error (px), baseline (m) and the
    world view's level check (degrees).
    """
    cfg = config or CalibrationConfig()
    if len(images0) != len(images1) or not len(images0):
        raise DataError(f"need the same, non-zero number of images per camera, got {len(images0)} and {len(images1)}")
    world = cfg.world_index(len(images0))
    vn = view_names or tuple([f"view {i}" for i in range(len(images0))] for _ in range(2))
    sizes = {images0[0].shape[:2], images1[0].shape[:2]}
    if len(sizes) != 1:
        raise DataError(f"the cameras' image sizes differ ({sorted(sizes)}); calibrate at the recording resolution")
    h, w = images0[0].shape[:2]
    _check_fixed(intrinsics, names, w, h)
    views = [detect_board(images0, spec), detect_board(images1, spec)]
    intr = [_calibrate_one(v, (w, h), cfg, n, None if intrinsics is None else intrinsics[c])
            for c, (v, n) in enumerate(zip(views, names))]
    (K0, d0, rms0, keep0, _), (K1, d1, rms1, keep1, _) = intr
    R01, T01, srms, epi, n_pairs = _stereo(views[0], views[1], K0, d0, K1, d1, (w, h), cfg)
    R0, t0 = _world_pose(views[0][world], K0, d0, names[0])
    level = check_world_view(_board_planes(views[0], K0, d0, spec), world, (np.eye(3)[2], R01.T @ np.eye(3)[2]),
                             cfg.max_world_tilt_deg, cfg.min_world_facing_deg)
    cams = (CameraModel(names[0], w, h, K0, d0, R0, t0, serials[0]),
            CameraModel(names[1], w, h, K1, d1, R01 @ R0, R01 @ t0 + T01, serials[1]))
    metrics = {"rms_px": {names[0]: rms0, names[1]: rms1},
               **_view_metrics(views, (keep0, keep1), names, vn, cfg.min_corners),
               "stereo_rms_px": srms, "epipolar_px": epi, "stereo_pairs": n_pairs,
               "baseline_m": float(np.linalg.norm(T01)), "board": spec.to_dict(),
               "fixed": ["intrinsics"] if intrinsics is not None else cfg.fixed_terms(),
               "world_view": {"index": world, "name": vn[0][world], **level,
                              "table_views": [vn[0][i] for i in level["table_views"]]}}
    _refuse_if_bad(metrics, cfg)
    _refuse_if_tilted(metrics["world_view"], cfg)
    return Calibration(cams, metrics)


def _check_fixed(intrinsics, names, w: int, h: int) -> None:
    for cam, name in zip(intrinsics or (), names):
        if (cam.width, cam.height) != (w, h):
            raise DataError(f"{name}: the given intrinsics are for {cam.width}x{cam.height} images, the views are "
                            f"{w}x{h}; calibrate at the recording resolution")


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


def world_problem(wv: dict) -> str | None:
    """What is wrong with the world view (``metrics["world_view"]``), or None when it passed the level check."""
    if wv["verdict"] == "tilted":
        return (f"the world view {wv['name']} is tilted {wv['tilt_deg']:.1f} deg from the table (the plane the "
                f"board lies in in {', '.join(wv['table_views'])}; at most {wv['max_tilt_deg']:g} deg)")
    if wv["verdict"] == "faces":
        return (f"the board in the world view {wv['name']} faces the cameras: its plane is "
                f"{wv['facing_deg']:.1f} deg from the plane perpendicular to their mean optical axis (at least "
                f"{wv['min_facing_deg']:g} deg for a board lying on the table), and no other view lies in a plane "
                f"with it")
    return None


def _refuse_if_tilted(wv: dict, cfg: CalibrationConfig) -> None:
    problem = world_problem(wv)
    wv["accepted_anyway"] = bool(problem and cfg.accept_tilted_world)
    if problem and not cfg.accept_tilted_world:
        raise DataError(f"calibration refused: {problem}; the world frame must be the board lying on the table: "
                        f"choose that view pair with --world-view N, add views with the board lying elsewhere on "
                        f"the table, or pass --accept-tilted-world")
