"""The live page of ``cchp live --robot sim``: a viser scene of the simulated arm and the rig, updated as
the loop runs.

Two groups in one scene, both z up:

- ``/robot``: the Gen3 (its links as a polyline from ``base_link`` to the box), the box it holds, and the
  commanded twist as two arrows from the box (linear: where 1 s at that speed goes, green; angular: the
  rotation vector of 1 s, scaled by 0.25 m per rad, orange);
- ``/rig``: the hand skeleton and the tracked box in the calibration's world frame, turned as the twists
  are (``world_yaw``) and set :data:`RIG_OFFSET` beside the robot so both are seen at once.

The page is served on ``host:port`` (127.0.0.1 by default: this machine only) and redrawn at most
``max_hz`` times a second, after the twist is sent (the view never delays a twist).
"""

from __future__ import annotations

import contextlib
import sys
import time
from typing import TYPE_CHECKING, cast

import numpy as np

from cchp.core.errors import DataError

if TYPE_CHECKING:
    import viser

#: where the rig's world origin is drawn in the robot's base frame (m)
RIG_OFFSET = (0.0, -1.0, 0.0)
_GREEN, _ORANGE, _GREY, _BLUE = (40, 170, 60), (240, 140, 30), (150, 150, 160), (60, 90, 220)


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from cchp.core.so3 import from_matrix

    x, y, z, w = (float(v) for v in from_matrix(R))
    return (w, x, y, z)


class LiveView:
    """The page over a running :class:`cchp.live.backends.SimRobot` (``robot``, entered); ``box_size`` (3,) m
    of the tracked box; ``world_to_base`` (3, 3). Use as a context manager; call it after each step
    (``view(pair, twist_world, status)``)."""

    def __init__(self, robot, box_size, world_to_base: np.ndarray, host: str = "127.0.0.1", port: int = 8092,
                 max_hz: float = 15.0) -> None:
        self.robot, self.R = robot, np.asarray(world_to_base)
        self.box_size = cast(tuple[float, float, float], tuple(float(s) for s in box_size))
        self.host, self.port, self.min_interval_ns = host, int(port), int(1e9 / max_hz)
        self._server: viser.ViserServer | None = None
        self._last_ns = -(10**18)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def __enter__(self) -> "LiveView":
        import viser

        try:
            with contextlib.redirect_stdout(sys.stderr):  # viser's banner must not reach a --json stdout
                self._server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        except OSError as e:
            raise DataError(f"cannot serve the live page on {self.host}:{self.port}: {e.strerror} "
                            "(choose another --view-port, or --no-view)") from e
        self._build()
        return self

    def __exit__(self, *exc) -> None:
        if self._server is not None:
            with contextlib.redirect_stdout(sys.stderr):
                self._server.stop()
            self._server = None

    def _build(self) -> None:
        from collect import BONES, frame_view

        s = self._server
        assert s is not None  # built on entering
        scene = s.scene
        scene.add_grid("/robot/grid", width=2.0, height=2.0, cell_size=0.1)
        self._links = scene.add_line_segments("/robot/links", self._link_segments(), _GREY, thickness=0.02)
        size = self.robot.config.box.size
        self._box = scene.add_box("/robot/box", color=(220, 150, 60), dimensions=tuple(size))
        self._twist = scene.add_arrows("/robot/twist", np.zeros((2, 2, 3), np.float32),
                                       np.array([_GREEN, _ORANGE], np.uint8), shaft_radius=0.006, head_radius=0.015,
                                       head_length=0.03)
        scene.add_frame("/rig", show_axes=True, axes_length=0.1, axes_radius=0.004, position=RIG_OFFSET,
                        wxyz=_wxyz(self.R))
        self._bones = np.array(BONES)
        self._hand = scene.add_line_segments("/rig/hand", np.zeros((len(BONES), 2, 3), np.float32), _BLUE,
                                             thickness=0.006)
        self._tracked = scene.add_box("/rig/box", color=(200, 200, 90), dimensions=self.box_size, opacity=0.8)
        self._tracked.visible = False
        self._text = s.gui.add_markdown("waiting for the first frame pair")
        box = self.robot.box_pose()[:3, 3]
        frame_view(s, np.array([[0.0, 0.0, 0.0], box, np.array(RIG_OFFSET) + [0.3, 0.3, 0.4]]))
        self._show_robot(np.zeros(6))

    def _link_segments(self) -> np.ndarray:
        from cchp.sim import gen3

        P = gen3.link_poses(self.robot.q, self.robot.config.box.tool())[:, :3, 3]
        return np.stack([P[:-1], P[1:]], axis=1).astype(np.float32)

    def _show_robot(self, twist_base: np.ndarray) -> None:
        T = self.robot.box_pose()
        self._links.points = self._link_segments()
        self._box.position, self._box.wxyz = tuple(T[:3, 3]), _wxyz(T[:3, :3])
        o = T[:3, 3]
        self._twist.points = np.array([[o, o + twist_base[:3]], [o, o + 0.25 * twist_base[3:]]], np.float32)

    def __call__(self, pair, twist_world: np.ndarray, status: str) -> None:
        now = time.monotonic_ns()
        if self._server is None or now - self._last_ns < self.min_interval_ns:
            return
        self._last_ns = now
        tw = np.asarray(twist_world, dtype=np.float64)
        self._show_robot(np.concatenate([self.R @ tw[:3], self.R @ tw[3:]]))
        xyz = np.asarray(pair.xyz, dtype=np.float32)
        seg = xyz[self._bones]
        seg[~np.isfinite(seg).all(axis=(1, 2))] = 0.0  # a bone with a missing end collapses to the origin
        self._hand.points = seg
        box = pair.box
        self._tracked.visible = bool(box.valid)
        if box.valid:
            qx, qy, qz, qw = (float(v) for v in box.quat_xyzw)
            px, py, pz = (float(v) for v in box.position)
            self._tracked.position, self._tracked.wxyz = (px, py, pz), (qw, qx, qy, qz)
        self._text.content = (f"**{status}**  \nv {np.linalg.norm(tw[:3]):.3f} m/s, "
                              f"w {np.linalg.norm(tw[3:]):.3f} rad/s (commanded)")
