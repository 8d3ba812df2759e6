"""The recorder's box track for a whole session at once.

The recorder fuses each frame pair's ArUco corners with
:func:`collect.box.estimate_box_pose` (a few milliseconds a frame). A
session has ~17,000 frames, so this module solves the same problem for all
frames together: the same objective (RMS of corner errors in undistorted
pixels, focal length ``(fx + fy) / 2``, over all markers in all cameras),
initialised by SQPnP where one camera sees two or more markers (else by
the last such pose, as the recorder's prior), then refined by batched
Gauss-Newton steps over both cameras. Frames with no initial pose, or
that do not converge below ``max_reproj_px``, go to
:func:`collect.box.estimate_box_pose` itself. Validity rules and flags are
those of :class:`collect.box.BoxPoseConfig` (``max_reproj_px``, jump
limits against the last valid pose, ``single_marker``, ``single_camera``).
Tests check the batched poses against ``estimate_box_pose`` frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from collect.box import BoxModel, BoxPose, BoxPoseConfig, estimate_box_pose, marker_corners_box_frame
from collect.geometry import CameraModel
from cchp.core.so3 import exp_map, from_matrix
from collect.triangulation import undistort_pixels


@dataclass(frozen=True, eq=False)
class BoxTrack:
    """Per frame: ``position`` (n, 3) m and ``quat_xyzw`` (n, 4) world frame (NaN when invalid),
    ``valid`` (n,), ``n_markers`` (n,) marker observations used, ``reproj_px`` (n,), ``flags`` list of tuples."""

    position: np.ndarray
    quat_xyzw: np.ndarray
    valid: np.ndarray
    n_markers: np.ndarray
    reproj_px: np.ndarray
    flags: list


def _pnp_inits(cameras, Pb, uv, seen_c, seen) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Initial poses (n, 3, 3), (n, 3): SQPnP in the camera that sees the most markers where it sees two
    or more (unambiguous); other frames start from the last such pose (as the recorder's prior does)."""
    import cv2

    n = seen.shape[1]
    per_cam = seen.sum(axis=2)                                             # (C, n)
    best = np.argmax(per_cam, axis=0)
    rv = np.zeros((n, 3))
    tv = np.zeros((n, 3))
    good = np.zeros(n, dtype=bool)
    for k in np.flatnonzero(per_cam.max(axis=0) >= 2):
        c = int(best[k])
        cam, m = cameras[c], seen_c[c, k]
        ok, rvec, tvec = cv2.solvePnP(Pb[m], uv[c, k, m], cam.K, cam.dist, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            rv[k], tv[k], good[k] = np.ravel(rvec), np.ravel(tvec), True
    Rc = np.stack([c.R for c in cameras])[best]
    tc = np.stack([c.t for c in cameras])[best]
    R = Rc.transpose(0, 2, 1) @ exp_map(rv)                                # box -> world
    t = np.einsum("nji,nj->ni", Rc, tv - tc)
    idx = np.where(good, np.arange(n), -1)
    idx = np.maximum.accumulate(idx)                                       # last good frame so far
    has = idx >= 0
    R[has], t[has] = R[idx[has]], t[idx[has]]
    return R, t, has


def _gauss_newton(cameras, Pb, xn, seen, R, t, iterations: int = 3):
    """Refine poses R (n, 3, 3), t (n, 3) on corners Pb (P, 3) seen as xn (n, C, P, 2) where seen (n, C, P).

    Returns R, t and the RMS corner error (pixels). Left perturbations:
    ``R <- exp(d_rot) R``, ``t <- t + d_t``.
    """
    Rc = np.stack([c.R for c in cameras])[None, :, None]                   # (1, C, 1, 3, 3)
    f = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cameras])[None, :, None]
    w = seen.astype(float)
    n = len(t)

    def project(R, t):
        q = np.matmul(Pb[None], R.transpose(0, 2, 1))                      # R Pb (n, P, 3)
        Xw = (q + t[:, None]).reshape(-1, 3)
        Xc = np.stack([(Xw[:, 0:1] * c.R[:, 0] + Xw[:, 1:2] * c.R[:, 1] + Xw[:, 2:3] * c.R[:, 2] + c.t)
                       .reshape(n, -1, 3) for c in cameras], axis=1)                  # (n, C, P, 3)
        xy = Xc[..., :2] / Xc[..., 2:3]
        r = (xy - xn) * f[..., None] * w[..., None]
        return q, Xc, xy, r

    for _ in range(iterations):
        q, Xc, xy, r = project(R, t)
        fz = (f / Xc[..., 2]) * w                                            # (n, C, P)
        au = fz[..., None] * (Rc[..., 0, :] - xy[..., 0:1] * Rc[..., 2, :])  # d r_u / d X_w (n, C, P, 3)
        av = fz[..., None] * (Rc[..., 1, :] - xy[..., 1:2] * Rc[..., 2, :])
        qb = q[:, None]
        J = np.stack([np.concatenate([np.cross(qb, au), au], -1),
                      np.concatenate([np.cross(qb, av), av], -1)], axis=3).reshape(n, -1, 6)
        Jt = np.ascontiguousarray(J.transpose(0, 2, 1))
        H = Jt @ J
        g = Jt @ r.reshape(n, -1, 1)
        step = -np.linalg.solve(H + 1e-9 * np.eye(6), g)[..., 0]
        R = exp_map(step[:, :3]) @ R
        t = t + step[:, 3:]
    _, _, _, r = project(R, t)
    rms = np.sqrt(np.sum(r**2, axis=(1, 2, 3)) / np.maximum(seen.sum(axis=(1, 2)), 1))
    return R, t, rms


def track_box(cameras: tuple[CameraModel, ...], corners_px: np.ndarray, seen: np.ndarray, model: BoxModel,
              config: BoxPoseConfig | None = None) -> BoxTrack:
    """Box poses for all frames from ArUco corners ``corners_px`` (C, n, M, 4, 2) distorted pixels
    detected where ``seen`` (C, n, M); markers in ``model.marker_ids`` order (world frame output)."""
    cfg = config or BoxPoseConfig()
    C, n, M = seen.shape
    box_c = marker_corners_box_frame(model)
    Pb = np.concatenate([box_c[i] for i in model.marker_ids])              # (4M, 3)
    seen_c = np.repeat(seen, 4, axis=2)                                     # (C, n, 4M)
    uv = corners_px.reshape(C, n, 4 * M, 2)
    xn = np.stack([undistort_pixels(cam, np.where(seen_c[c][..., None], uv[c], np.nan))
                   for c, cam in enumerate(cameras)])
    R0, t0, fast = _pnp_inits(cameras, Pb, uv, seen_c, seen)
    fast &= seen.any(axis=(0, 2))
    R = np.full((n, 3, 3), np.nan)
    t = np.full((n, 3), np.nan)
    rms = np.full(n, np.nan)
    if fast.any():
        R[fast], t[fast], rms[fast] = _gauss_newton(cameras, Pb, np.nan_to_num(xn[:, fast]).transpose(1, 0, 2, 3),
                                                    seen_c[:, fast].transpose(1, 0, 2), R0[fast], t0[fast])
    fast &= rms <= cfg.max_reproj_px        # not converged: let estimate_box_pose decide
    n_markers = seen.sum(axis=(0, 2))
    return _finish(cameras, corners_px, seen, model, cfg, R, t, rms, fast, n_markers)


def _finish(cameras, corners_px, seen, model, cfg, R, t, rms, fast, n_markers) -> BoxTrack:
    """Apply the validity rules frame by frame (sequential: the jump check needs the last valid pose)."""
    import math

    n = len(t)
    pos = np.full((n, 3), np.nan)
    quat = np.full((n, 4), np.nan)
    valid = np.zeros(n, dtype=bool)
    reproj = np.full(n, np.nan)
    used = n_markers.copy()
    flags: list = [()] * n
    q_fast = from_matrix(np.where(fast[:, None, None], R, np.eye(3)))
    cams_used = (seen.sum(axis=2) > 0).sum(axis=0).tolist()
    t_l, q_l, rms_l, nm_l, fast_l = t.tolist(), q_fast.tolist(), rms.tolist(), n_markers.tolist(), fast.tolist()
    prior: BoxPose | None = None
    p_pos, p_q = None, None
    ids = model.marker_ids
    cos_jump = math.cos(math.radians(cfg.max_jump_deg) / 2)
    for k in range(n):
        nm = int(nm_l[k])
        if nm == 0:
            flags[k] = ("no_markers",)
            continue
        if fast_l[k]:
            fl = []
            if len(cameras) > 1 and cams_used[k] == 1:
                fl.append("single_camera")
            if nm == 1:
                fl.append("single_marker")
            tk, qk = t_l[k], q_l[k]
            if p_pos is not None and p_q is not None and (math.dist(tk, p_pos) > cfg.max_jump_m
                                      or abs(sum(a * b for a, b in zip(qk, p_q))) < cos_jump):
                flags[k] = ("jump_rejected", *fl)
                continue
            flags[k], reproj[k] = tuple(fl), rms_l[k]
            pos[k], quat[k], valid[k] = tk, qk, True
            p_pos, p_q = tk, qk
            prior = None
            continue
        if prior is None and p_pos is not None:
            prior = BoxPose(np.array(p_pos), np.array(p_q), 1, 0.0, True)
        dets = [{ids[m]: corners_px[c, k, m] for m in np.flatnonzero(seen[c, k])} for c in range(len(cameras))]
        p = estimate_box_pose(cameras, dets, model, prior=prior, config=cfg)
        flags[k], used[k], reproj[k] = p.flags, p.n_markers, p.reproj_px
        if p.valid:
            pos[k], quat[k], valid[k] = p.position, p.quat_xyzw, True
            prior, p_pos, p_q = p, p.position.tolist(), p.quat_xyzw.tolist()
    return BoxTrack(pos, quat, valid, used, reproj, flags)
