"""The ArUco-marked box: marker detection, the fused box pose and the printable faces.

The model itself (faces, marker ids, the ``cchp.box`` file and its checks) is
:mod:`collect.box_model`; its names are re-exported here. A pose
``(position, quat_xyzw)`` maps box coordinates to world coordinates:
``X_w = R(q) X_b + position`` (metres).

Pose estimation (:func:`estimate_box_pose`): every detected marker of every
camera gives up to two candidate poses (``SOLVEPNP_IPPE_SQUARE``); the
candidate (or the prior) that explains the most markers wins, markers it
does not explain are rejected as outliers, and the pose is refined by
Levenberg-Marquardt over all corners of the remaining markers in all views.
How many markers were rejected is part of the result (``n_rejected``): a
model whose face layout does not match the cube rejects markers in most
frames (:mod:`collect.box_fit`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import exp_map, from_matrix, to_matrix
from collect.board import check_dpi
from collect.box_model import BoxFace, BoxModel, cube_box, default_box, face_turn_deg
from collect.geometry import CameraModel

__all__ = ["BoxFace", "BoxModel", "BoxPose", "BoxPoseConfig", "cube_box", "default_box", "detect_markers",
           "estimate_box_pose", "make_detector", "marker_corners_box_frame", "marker_corners_marker_frame",
           "printable_faces"]


def marker_corners_marker_frame(marker_size_m: float) -> np.ndarray:
    """(4, 3) corners of a marker in its own frame, ArUco order (TL, TR, BR, BL), metres."""
    h = marker_size_m / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=float)


def marker_corners_box_frame(model: BoxModel) -> dict[int, np.ndarray]:
    """``{marker_id: (4, 3)}`` corners in the box frame, metres, ArUco corner order."""
    local = marker_corners_marker_frame(model.marker_size_m)
    return {f.marker_id: local @ f.R.T + f.t for f in model.faces}


@dataclass(frozen=True)
class BoxPoseConfig:
    """Thresholds of :func:`estimate_box_pose` (pixels, metres, degrees)."""

    outlier_px: float = 6.0
    max_reproj_px: float = 3.0
    max_jump_m: float = 0.15
    max_jump_deg: float = 60.0
    lm_iterations: int = 10

    def __post_init__(self) -> None:
        if not (self.outlier_px > 0 and self.max_reproj_px > 0 and self.max_jump_m > 0 and self.max_jump_deg > 0):
            raise DataError("box pose thresholds must be positive")
        if self.lm_iterations < 1:
            raise DataError("lm_iterations must be at least 1")


@dataclass(frozen=True, eq=False)
class BoxPose:
    """Box pose in the world frame: ``position`` (3,) m, ``quat_xyzw`` (4,) unit (box -> world).

    NaN position/quaternion with ``valid=False`` and a reason in ``flags`` when no usable marker was seen.
    ``n_markers`` counts inlier marker observations over all cameras, ``n_rejected`` the observations
    rejected as outliers (their corners more than ``outlier_px`` from where the pose puts them);
    ``reproj_px`` is the RMS corner error of the inliers, undistorted pixels.
    """

    position: np.ndarray
    quat_xyzw: np.ndarray
    n_markers: int
    reproj_px: float
    valid: bool
    flags: tuple[str, ...] = field(default_factory=tuple)
    n_rejected: int = 0

    @property
    def R(self) -> np.ndarray:
        """(3, 3) rotation box -> world (NaN when invalid)."""
        return to_matrix(self.quat_xyzw)

    @classmethod
    def invalid(cls, *flags: str, n_markers: int = 0, n_rejected: int = 0,
                reproj_px: float = float("nan")) -> "BoxPose":
        return cls(np.full(3, np.nan), np.full(4, np.nan), n_markers, reproj_px, False, tuple(flags), n_rejected)


def make_detector(model: BoxModel):
    """A ``cv2.aruco.ArucoDetector`` for the model's dictionary with sub-pixel corner refinement."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, model.dictionary.upper()))
    return cv2.aruco.ArucoDetector(dictionary, params)


def detect_markers(detector, image: np.ndarray, ids: Sequence[int] | None = None) -> dict[int, np.ndarray]:
    """``{id: (4, 2) pixel corners}`` of the markers found in ``image`` (grey or BGR), restricted to ``ids``.

    A marker id seen twice in one image is ambiguous and dropped.
    """
    corners, found, _ = detector.detectMarkers(image)
    out: dict[int, np.ndarray] = {}
    if found is None:
        return out
    seen: set[int] = set()
    for c, i in zip(corners, found.ravel()):
        i = int(i)
        if ids is not None and i not in ids:
            continue
        if i in seen:
            out.pop(i, None)
            continue
        seen.add(i)
        out[i] = np.asarray(c, dtype=np.float64).reshape(4, 2)
    return out


@dataclass(frozen=True, eq=False)
class _Corners:
    """All usable corners of all marker observations, stacked (N = 4 * n_obs).

    ``Pb`` (N, 3) box-frame corners (m); ``xn`` (N, 2) undistorted normalised image coordinates;
    ``Rc`` (N, 3, 3), ``tc`` (N, 3) world->camera of the corner's camera; ``f`` (N,) focal length (px);
    ``obs`` list of (cam_index, marker_id) per observation.
    """

    Pb: np.ndarray
    xn: np.ndarray
    Rc: np.ndarray
    tc: np.ndarray
    f: np.ndarray
    obs: list

    def subset(self, keep: np.ndarray) -> "_Corners":
        m = np.repeat(keep, 4)
        return _Corners(self.Pb[m], self.xn[m], self.Rc[m], self.tc[m], self.f[m],
                        [o for o, k in zip(self.obs, keep) if k])


def _gather(cameras, detections_per_cam, corners_box) -> _Corners | None:
    from collect.triangulation import undistort_pixels

    if len(detections_per_cam) != len(cameras):
        raise DataError(f"{len(cameras)} cameras but detections for {len(detections_per_cam)}")
    Pb, xn, Rc, tc, f, obs = [], [], [], [], [], []
    for c, dets in enumerate(detections_per_cam):
        cam = cameras[c]
        for mid, px in dets.items():
            px = np.asarray(px, dtype=np.float64)
            if px.shape != (4, 2):
                raise DataError(f"marker {mid} corners must be (4, 2) pixels, got {px.shape}")
            if int(mid) not in corners_box or not np.all(np.isfinite(px)):
                continue
            obs.append((c, int(mid)))
            Pb.append(corners_box[int(mid)])
            xn.append(undistort_pixels(cam, px))
            Rc.append(np.broadcast_to(cam.R, (4, 3, 3)))
            tc.append(np.broadcast_to(cam.t, (4, 3)))
            f.append(np.full(4, 0.5 * (cam.K[0, 0] + cam.K[1, 1])))
    if not obs:
        return None
    return _Corners(np.concatenate(Pb), np.concatenate(xn), np.concatenate(Rc), np.concatenate(tc),
                    np.concatenate(f), obs)


def _candidates(corners: _Corners, model: BoxModel, cameras) -> list[tuple[np.ndarray, np.ndarray]]:
    """Candidate box poses (R_wb, t_wb): both IPPE_SQUARE solutions of each marker observation."""
    import cv2

    local = marker_corners_marker_frame(model.marker_size_m)
    faces = {f.marker_id: f for f in model.faces}
    out = []
    for k, (c, mid) in enumerate(corners.obs):
        cam, face = cameras[c], faces[mid]
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(local, corners.xn[4 * k:4 * k + 4], np.eye(3), None,
                                                 flags=cv2.SOLVEPNP_IPPE_SQUARE)
        for j in range(n):
            R_cb = exp_map(np.ravel(rvecs[j])) @ face.R.T  # box -> camera
            t_cb = np.ravel(tvecs[j]) - R_cb @ face.t
            out.append((cam.R.T @ R_cb, cam.R.T @ (t_cb - cam.t)))
    return out


def _project_n(corners: _Corners, R: np.ndarray, t: np.ndarray):
    """Camera-frame points (..., N, 3) and normalised projections (..., N, 2) for poses R (..., 3, 3), t (..., 3)."""
    Xw = np.einsum("...ij,nj->...ni", R, corners.Pb) + t[..., None, :]
    Xc = np.einsum("nij,...nj->...ni", corners.Rc, Xw) + corners.tc
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = Xc[..., :2] / Xc[..., 2:3]
    return Xw, Xc, xy


def _marker_errors(corners: _Corners, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., n_obs) RMS corner error in pixels under poses R (..., 3, 3), t (..., 3); inf behind a camera."""
    _, Xc, xy = _project_n(corners, R, t)
    d2 = np.sum((xy - corners.xn) ** 2, axis=-1) * corners.f**2
    d2 = np.where(Xc[..., 2] > 1e-3, d2, np.inf)
    return np.sqrt(d2.reshape(*d2.shape[:-1], -1, 4).mean(axis=-1))


def _refine(corners: _Corners, R: np.ndarray, t: np.ndarray, iterations: int):
    """Levenberg-Marquardt over all corners (residuals in pixels); returns R, t, RMS px."""

    def residual(R, t):
        Xw, Xc, xy = _project_n(corners, R, t)
        return Xw, Xc, ((xy - corners.xn) * corners.f[:, None]).ravel()

    Xw, Xc, r = residual(R, t)
    cost, lam = float(r @ r), 1e-3
    for _ in range(iterations):
        z = Xc[:, 2]
        dproj = np.zeros((len(z), 2, 3))
        dproj[:, 0, 0] = dproj[:, 1, 1] = corners.f / z
        dproj[:, 0, 2] = -corners.f * Xc[:, 0] / z**2
        dproj[:, 1, 2] = -corners.f * Xc[:, 1] / z**2
        A = np.einsum("nij,njk->nik", dproj, corners.Rc)  # (N, 2, 3) d residual / d X_w
        q = Xw - t                                        # R @ Pb
        skew = np.zeros((len(z), 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = q[:, 2], -q[:, 1], q[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = -q[:, 2], q[:, 1], -q[:, 0]
        J = np.concatenate([np.einsum("nij,njk->nik", A, skew), A], axis=2).reshape(-1, 6)
        H, g = J.T @ J, J.T @ r
        step = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), -g)
        Rn, tn = exp_map(step[:3]) @ R, t + step[3:]
        Xwn, Xcn, rn = residual(Rn, tn)
        cn = float(rn @ rn) if np.all(np.isfinite(rn)) and np.all(Xcn[:, 2] > 1e-3) else np.inf
        if cn < cost:
            done = cost - cn < 1e-8 * cost
            R, t, Xw, Xc, r, cost, lam = Rn, tn, Xwn, Xcn, rn, cn, lam * 0.3
            if done:
                break
        else:
            lam *= 10
    return R, t, float(np.sqrt(cost / max(len(r) // 2, 1)))


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    c = (np.einsum("...ij,...ij->...", Ra, Rb) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def _best_candidate(corners, cands, prior, cfg):
    """Pick the candidate explaining the most markers with the least error; with a prior, the one nearest
    the prior among those that fit about as well (this resolves the single-marker IPPE ambiguity)."""
    R = np.stack([c[0] for c in cands])
    t = np.stack([c[1] for c in cands])
    e = _marker_errors(corners, R, t)                     # (n_cand, n_obs)
    n_in = np.sum(e < cfg.outlier_px, axis=1)
    cost = np.sum(np.minimum(e, cfg.outlier_px) ** 2, axis=1)
    best = int(np.lexsort((cost, -n_in))[0])
    if prior is not None:
        near_best = (n_in == n_in[best]) & (cost <= cost[best] + e.shape[1] * 1.0)  # within ~1 px per marker
        dist = _angle_deg(R, prior.R) + 100 * np.linalg.norm(t - prior.position, axis=1)  # deg + 1 cm ~ 1 deg
        best = int(np.flatnonzero(near_best)[np.argmin(dist[near_best])])
    return R[best], t[best], e[best] < cfg.outlier_px


def estimate_box_pose(cameras: Sequence[CameraModel], detections_per_cam: Sequence[Mapping[int, np.ndarray]],
                      model: BoxModel, prior: BoxPose | None = None,
                      config: BoxPoseConfig | None = None) -> BoxPose:
    """Fuse the markers seen by all cameras into one box pose (world frame).

    ``detections_per_cam[c]`` is ``{marker_id: (4, 2) distorted pixel corners}`` for camera ``c``.
    ``prior`` (the last valid pose, if recent) breaks the single-marker ambiguity, and a pose resting on a
    single marker observation that jumps away from it (``max_jump_m`` / ``max_jump_deg``) is rejected.
    Returns :class:`BoxPose` (``reproj_px``: RMS corner error in undistorted pixels); invalid (NaN + flag)
    when no marker, or no consistent set of markers, is usable.
    """
    cfg = config or BoxPoseConfig()
    corners = _gather(cameras, detections_per_cam, marker_corners_box_frame(model))
    if corners is None:
        return BoxPose.invalid("no_markers")
    prior = prior if prior is not None and prior.valid else None
    cands = _candidates(corners, model, cameras)
    if prior is not None:
        cands.append((prior.R, np.asarray(prior.position, float)))
    R, t, inl = _best_candidate(corners, cands, prior, cfg)
    if not inl.any():
        return BoxPose.invalid("no_consistent_markers", n_rejected=len(inl))
    for _ in range(2):
        R, t, rms = _refine(corners.subset(inl), R, t, cfg.lm_iterations)
        new_inl = _marker_errors(corners, R, t) < cfg.outlier_px
        if np.array_equal(new_inl, inl) or not new_inl.any():
            break
        inl = new_inl
    flags = []
    if not inl.all():
        flags.append("outlier_markers_rejected")
    if len(cameras) > 1 and len({o[0] for o, k in zip(corners.obs, inl) if k}) == 1:
        flags.append("single_camera")
    n_used = int(inl.sum())
    n_out = len(inl) - n_used
    if n_used == 1:
        flags.append("single_marker")
    if not rms <= cfg.max_reproj_px:
        return BoxPose.invalid("high_reprojection", *flags, n_markers=n_used, n_rejected=n_out, reproj_px=rms)
    if prior is not None and n_used == 1 and (np.linalg.norm(t - prior.position) > cfg.max_jump_m
                                              or _angle_deg(R, prior.R) > cfg.max_jump_deg):
        return BoxPose.invalid("jump_rejected", *flags, n_markers=n_used, n_rejected=n_out)
    return BoxPose(np.array(t), from_matrix(R), n_used, rms, True, tuple(flags), n_out)


def printable_faces(model: BoxModel, dpi: int = 300) -> np.ndarray:
    """(H, W) uint8 sheet with every face of ``model`` at true scale (marker centred on its face square,
    a thin cut line around each face, the id and face name underneath).

    The top of each square is the edge a cube face's upright marker points to (box +z on the side faces,
    +y on the top face, -y on the bottom face); a turned marker (:func:`collect.box_model.face_turn_deg`, a
    multiple of 90 degrees) is printed turned inside its square, so gluing every square upright puts every
    marker where the model says."""
    import cv2

    check_dpi(dpi)
    px_per_m = dpi / 0.0254
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, model.dictionary))
    face_px = int(round(max(model.size_m) * px_per_m))
    marker_px = int(round(model.marker_size_m * px_per_m))
    gap = int(round(0.01 * px_per_m))
    cols = 3
    rows = (len(model.faces) + cols - 1) // cols
    sheet = np.full((rows * (face_px + 3 * gap) + gap, cols * (face_px + gap) + gap), 255, np.uint8)
    off = (face_px - marker_px) // 2
    for k, f in enumerate(model.faces):
        y, x = gap + (k // cols) * (face_px + 3 * gap), gap + (k % cols) * (face_px + gap)
        cv2.rectangle(sheet, (x - 1, y - 1), (x + face_px, y + face_px), 180, 1)
        turn = face_turn_deg(f) or 0.0
        quarter = int(round(turn / 90.0)) % 4 if abs(turn / 90.0 - round(turn / 90.0)) < 1e-6 else 0
        marker = cv2.aruco.generateImageMarker(dictionary, f.marker_id, marker_px, borderBits=1)
        sheet[y + off:y + off + marker_px, x + off:x + off + marker_px] = np.rot90(marker, quarter)
        label = f"id {f.marker_id} face {f.name}" + (f" turned {turn:.0f}" if turn else "")
        cv2.putText(sheet, label, (x, y + face_px + 2 * gap), cv2.FONT_HERSHEY_SIMPLEX,
                    gap / 40, 0, max(1, gap // 30), cv2.LINE_AA)
    return sheet
