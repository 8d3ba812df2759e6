"""The synthetic image renderer: virtual cameras, the ChArUco board and the marker-textured box.

A camera is placed by its centre ``eye`` (metres, world frame: board on the
table, z up) and the world point ``target`` it looks at; image "up" is the
world +z projected into the image (OpenCV camera frame: x right, y down,
z forward).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.geometry import Calibration, CameraModel


def look_at(name: str, eye, target, *, width: int = 640, height: int = 480, focal_px: float = 600.0,
            dist=None, up=(0.0, 0.0, 1.0)) -> CameraModel:
    """A pinhole :class:`CameraModel` at ``eye`` (3,) looking at ``target`` (3,), metres, world frame."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-6:
        raise DataError("camera eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        raise DataError("camera looks along the up vector; choose another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world -> world->camera rotation
    t = -R @ eye
    K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
    return CameraModel(name=name, width=width, height=height, K=K,
                       dist=np.zeros(5) if dist is None else np.asarray(dist, float), R=R, t=t)


def stereo_rig(baseline_m: float = 0.3, distance_m: float = 0.9, height_m: float = 0.45,
               target=(0.0, 0.0, 0.1), *, width: int = 640, height: int = 480, focal_px: float = 600.0,
               dist=None) -> Calibration:
    """Two cameras ``cam0``/``cam1`` side by side, ``baseline_m`` apart, in front of ``target`` (world frame)."""
    target = np.asarray(target, dtype=float)
    cams = []
    for i, sx in enumerate((-0.5, 0.5)):
        eye = target + np.array([sx * baseline_m, -distance_m, height_m])
        cams.append(look_at(f"cam{i}", eye, target, width=width, height=height, focal_px=focal_px, dist=dist))
    return Calibration(tuple(cams), {})


# --------------------------------------------------------------------------- rendering


@dataclass(frozen=True, eq=False)
class TexturedQuad:
    """A planar textured rectangle: ``texture`` (h, w) uint8 and its corners (4, 3) metres, world frame,
    in the order top-left, top-right, bottom-right, bottom-left of the texture image."""

    texture: np.ndarray
    corners_w: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.corners_w, dtype=float)
        if c.shape != (4, 3) or self.texture.ndim != 2:
            raise DataError("a textured quad needs a 2D texture and (4, 3) corners")
        object.__setattr__(self, "corners_w", c)

    @property
    def normal(self) -> np.ndarray:
        """(3,) unit normal on the texture's visible side (world frame)."""
        c = self.corners_w
        n = np.cross(c[3] - c[0], c[1] - c[0])
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class RenderEffects:
    """Image degradations: Gaussian blur (px sigma), sensor noise (grey-level sigma), lighting gain/offset,
    a horizontal lighting ramp (fraction of the grey level across the image), JPEG-free 8-bit output.
    ``occluders`` are image-space ellipses ``(cx, cy, rx, ry)`` in pixels painted dark (a hand, an arm)."""

    blur_px: float = 0.0
    noise: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    ramp: float = 0.0
    occluders: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.blur_px < 0 or self.noise < 0 or not 0 < self.gain < 4 or not -1 < self.ramp < 1:
            raise DataError("render effects: blur and noise >= 0, gain in (0, 4), ramp in (-1, 1)")


def board_quad(spec, px_per_m: float = 2500.0, margin_m: float = 0.01, R: np.ndarray | None = None,
               t: np.ndarray | None = None) -> TexturedQuad:
    """The ChArUco board with a white margin ``margin_m``: lying face up on the table (the world frame,
    see :mod:`collect.board`), then moved by ``X -> R X + t`` (world frame, metres) when given."""
    from collect.board import board_texture, board_to_world

    tex = board_texture(spec, px_per_m)
    m = int(round(margin_m * px_per_m))
    page = np.full((tex.shape[0] + 2 * m, tex.shape[1] + 2 * m), 255, np.uint8)
    page[m:m + tex.shape[0], m:m + tex.shape[1]] = tex
    w, h = spec.size_m
    mm = m / px_per_m
    corners_b = np.array([[-mm, -mm, 0], [w + mm, -mm, 0], [w + mm, h + mm, 0], [-mm, h + mm, 0]])
    corners_w = board_to_world(corners_b)
    if R is not None or t is not None:
        corners_w = corners_w @ (np.eye(3) if R is None else np.asarray(R)).T + (0 if t is None else np.asarray(t))
    return TexturedQuad(page, corners_w)


def box_quads(model, R_wb: np.ndarray, t_wb: np.ndarray, px_per_face: int = 360) -> list[TexturedQuad]:
    """The six faces of ``model`` (a :class:`collect.box.BoxModel` cube) posed at ``R_wb``, ``t_wb``
    (box -> world, metres), each a white face with its marker centred (texture up = marker +y)."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, model.dictionary))
    side = model.size_m[0]
    marker_px = int(round(px_per_face * model.marker_size_m / side))
    off = (px_per_face - marker_px) // 2
    h = side / 2
    local = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    quads = []
    for f in model.faces:
        tex = np.full((px_per_face, px_per_face), 255, np.uint8)
        tex[off:off + marker_px, off:off + marker_px] = cv2.aruco.generateImageMarker(dictionary, f.marker_id,
                                                                                    marker_px, borderBits=1)
        corners_b = local @ f.R.T + f.t
        quads.append(TexturedQuad(tex, corners_b @ np.asarray(R_wb).T + np.asarray(t_wb)))
    return quads


def _scaled_K(K: np.ndarray, ss: int) -> np.ndarray:
    S = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1.0]])
    return S @ K


def _draw_quad(canvas: np.ndarray, cam: CameraModel, K: np.ndarray, quad: TexturedQuad) -> None:
    import cv2

    pc = cam.to_camera(quad.corners_w)
    if np.any(pc[:, 2] < 0.02) or quad.normal @ (cam.center - quad.corners_w.mean(axis=0)) <= 0:
        return  # behind the camera or seen from the back
    img = (pc @ K.T)[:, :2] / pc[:, 2:3]
    th, tw = quad.texture.shape
    src = np.array([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]], np.float32)
    H = cv2.getPerspectiveTransform(src, img.astype(np.float32))
    size = (canvas.shape[1], canvas.shape[0])
    warped = cv2.warpPerspective(quad.texture, H, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.warpPerspective(np.full_like(quad.texture, 255), H, size, flags=cv2.INTER_NEAREST)
    np.copyto(canvas, warped, where=mask > 0)


def _distort(ideal: np.ndarray, cam: CameraModel) -> np.ndarray:
    """Resample an undistorted image into the camera's distorted pixel grid."""
    import cv2

    if not np.any(cam.dist):
        return ideal
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(pts, cam.K, cam.dist, P=cam.K).reshape(cam.height, cam.width, 2)
    return cv2.remap(ideal, und[..., 0].astype(np.float32), und[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderValue=128)


def render_view(cam: CameraModel, quads: list[TexturedQuad], effects: RenderEffects = RenderEffects(),
                rng: np.random.Generator | None = None, background: int = 110, supersample: int = 2) -> np.ndarray:
    """Render ``quads`` (painter's order: later ones on top) into ``cam``: (height, width) uint8 grey image."""
    import cv2

    rng = rng or np.random.default_rng(0)
    ss = max(1, int(supersample))
    K = _scaled_K(cam.K, ss)
    canvas = np.full((cam.height * ss, cam.width * ss), background, np.uint8)
    for q in quads:
        _draw_quad(canvas, cam, K, q)
    img = cv2.resize(canvas, (cam.width, cam.height), interpolation=cv2.INTER_AREA) if ss > 1 else canvas
    img = _distort(img, cam).astype(np.float32)
    for cx, cy, rx, ry in effects.occluders:
        cv2.ellipse(img, (int(cx), int(cy)), (max(int(rx), 1), max(int(ry), 1)), 0, 0, 360, 60.0, -1)
    if effects.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), effects.blur_px)
    ramp = 1 + effects.ramp * (np.linspace(-1, 1, cam.width, dtype=np.float32)[None, :])
    img = img * effects.gain * ramp + effects.offset
    if effects.noise > 0:
        img = img + rng.normal(0, effects.noise, img.shape).astype(np.float32)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A rotation taking unit vector ``a`` to unit vector ``b``."""
    from cchp.core.so3 import exp_map

    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-9:
        return np.eye(3) if c > 0 else exp_map(np.pi * np.array([1.0, 0, 0]))
    return exp_map(axis / s * np.arctan2(s, c))


def charuco_views(calib: Calibration, spec, n_views: int, rng: np.random.Generator,
                  effects: RenderEffects = RenderEffects(), distance_m=(0.45, 0.8),
                  tilt_deg: float = 35.0, supersample: int = 2) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Rendered calibration image pairs: view 0 is the board lying on the table (the world frame), the
    others show it held at ``distance_m`` from the rig, tilted up to ``tilt_deg`` (grey uint8 images)."""
    from cchp.core.so3 import exp_map

    cams = calib.cameras[:2]
    mid = 0.5 * (cams[0].center + cams[1].center)
    w, h = spec.size_m
    center_table = np.array([w / 2, -h / 2, 0.0])
    fwd = np.mean([c.R[2] for c in cams], axis=0)
    fwd /= np.linalg.norm(fwd)
    views0, views1 = [], []
    for i in range(n_views):
        if i == 0:
            quad = board_quad(spec)
        else:
            d = rng.uniform(*distance_m)
            p = mid + d * fwd + rng.uniform(-0.04, 0.04, 3)
            R_face = _rotation_between(np.array([0, 0, 1.0]), -fwd)
            R = exp_map(np.radians(tilt_deg) * rng.uniform(-1, 1, 3) * np.array([1, 1, 0.5])) @ R_face
            quad = board_quad(spec, R=R, t=p - R @ center_table)
        views0.append(render_view(cams[0], [quad], effects, rng, supersample=supersample))
        views1.append(render_view(cams[1], [quad], effects, rng, supersample=supersample))
    return views0, views1


def box_views(calib: Calibration, model, R_wb: np.ndarray, t_wb: np.ndarray, rng: np.random.Generator,
              effects: RenderEffects | list[RenderEffects] = RenderEffects(), extra: Sequence[TexturedQuad] = (),
              supersample: int = 2) -> list[np.ndarray]:
    """Grey images of the box posed at ``R_wb``, ``t_wb`` (box -> world, m) from every camera of ``calib``;
    ``effects`` is one setting for all cameras or one per camera; ``extra`` quads are drawn first."""
    quads = [*extra, *box_quads(model, R_wb, t_wb)]
    per_cam = effects if isinstance(effects, list) else [effects] * len(calib.cameras)
    return [render_view(cam, quads, eff, rng, supersample=supersample) for cam, eff in zip(calib.cameras, per_cam)]


def write_videos(calib: Calibration, model, R_seq: np.ndarray, t_seq: np.ndarray, folder, fps: float = 30.0,
                 effects: RenderEffects = RenderEffects(noise=2.0, blur_px=0.5), seed: int = 0,
                 board_spec=None, fourcc: str = "MJPG", supersample: int = 2) -> list:
    """Render the box moving along ``R_seq`` (T, 3, 3), ``t_seq`` (T, 3) (box -> world, m) over the table
    (with the ChArUco board when ``board_spec`` is given) into one ``<cam>.avi`` per camera; returns paths."""
    import cv2
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    extra = [board_quad(board_spec)] if board_spec is not None else []
    paths, writers = [], []
    for cam in calib.cameras:
        p = folder / f"{cam.name}.avi"
        code = cv2.VideoWriter_fourcc(*fourcc)  # type: ignore[attr-defined]  # in cv2, not in its stubs
        w = cv2.VideoWriter(str(p), code, fps, (cam.width, cam.height))
        if not w.isOpened():
            raise DataError(f"cannot write video {p} with codec {fourcc}")
        paths.append(p)
        writers.append(w)
    try:
        for R, t in zip(R_seq, t_seq):
            for w, img in zip(writers, box_views(calib, model, R, t, rng, effects, extra, supersample)):
                w.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    finally:
        for w in writers:
            w.release()
    return paths
