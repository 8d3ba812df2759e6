"""Replay a twist sequence on the simulated Gen3 and record what the arm did.

Frames: twists come in the data set's world frame (v of the box origin
[m/s], w [rad/s]); the robot base is turned ``world_yaw`` about z against
the world, so ``v_base = Rz(world_yaw) v_world``. Poses are returned in
``base_link``. The box is the controller's tool (:class:`BoxSpec`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cchp.core.errors import DataError
from cchp.sim import gen3
from cchp.sim.bullet import Gen3Sim
from cchp.sim.control import ControllerConfig, ResolvedRateController, integrate, solve_ik
from cchp.core.so3 import exp_map, integrate_matrix, log_map
from cchp.sim.urdf import BoxSpec

FLAG_NAMES = ("linear_clipped", "angular_clipped", "nonfinite", "velocity_limited", "position_limited",
              "acceleration_limited")


@dataclass(frozen=True)
class ReplayConfig:
    """Where the replay starts and what counts as leaving the workspace.

    ``start_position`` (3,) m and ``start_rotvec`` (3,) rad: the box pose in
    ``base_link`` (None: the box where Kinova's home pose holds it).
    ``workspace_min``/``workspace_max`` (3,) m: the allowed box-origin
    region in ``base_link``. ``world_yaw_deg``: base yaw against the world.
    """

    controller: ControllerConfig = field(default_factory=ControllerConfig)
    box: BoxSpec = field(default_factory=BoxSpec)
    start_position: tuple[float, float, float] | None = None
    start_rotvec: tuple[float, float, float] | None = None
    world_yaw_deg: float = 0.0
    workspace_min: tuple[float, float, float] = (0.15, -0.75, 0.05)
    workspace_max: tuple[float, float, float] = (0.95, 0.75, 1.10)
    check_collisions: bool = True

    def __post_init__(self) -> None:
        for name in ("start_position", "start_rotvec"):
            v = getattr(self, name)
            if v is not None and (len(v) != 3 or not np.all(np.isfinite(v))):
                raise DataError(f"{name} must be three finite numbers, got {v}")
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise DataError("workspace_min must be below workspace_max on every axis (3 values each, m)")
        if not np.isfinite(self.world_yaw_deg):
            raise DataError("world_yaw_deg must be finite")

    @property
    def world_to_base(self) -> np.ndarray:
        """(3, 3) rotation taking world-frame vectors to ``base_link``."""
        return exp_map(np.array([0.0, 0.0, np.deg2rad(self.world_yaw_deg)]))

    def start_pose(self) -> np.ndarray:
        """(4, 4) box pose in ``base_link`` at the start."""
        T = gen3.link_poses(gen3.HOME, self.box.tool())[9].copy()
        if self.start_position is not None:
            T[:3, 3] = self.start_position
        if self.start_rotvec is not None:
            T[:3, :3] = exp_map(np.asarray(self.start_rotvec, float))
        return T

    def start_q(self) -> np.ndarray:
        """(7,) joint angles holding the box at :meth:`start_pose` (IK from home)."""
        if self.start_position is None and self.start_rotvec is None:
            return gen3.HOME.copy()
        return solve_ik(self.start_pose(), tool=self.box.tool())


@dataclass
class Replay:
    """What the arm did over n control steps (all in ``base_link``).

    q (n+1, 7) rad; qd (n, 7) rad/s; box (n+1, 4, 4) achieved box poses;
    commanded / executed / achieved (n, 6) twists; manipulability (n,);
    flags: name -> (n,) bool; collision (n+1,) bool; collision_pairs: link
    name pairs seen in contact; outside (n+1,) bool box origin out of the workspace.
    """

    dt: float
    q: np.ndarray
    qd: np.ndarray
    box: np.ndarray
    commanded: np.ndarray
    executed: np.ndarray
    achieved: np.ndarray
    manipulability: np.ndarray
    flags: dict[str, np.ndarray]
    collision: np.ndarray
    collision_pairs: set[tuple[str, str]]
    outside: np.ndarray

    @property
    def n(self) -> int:
        return int(self.qd.shape[0])


def _outside(T: np.ndarray, cfg: ReplayConfig) -> bool:
    p = T[:3, 3]
    return bool(np.any(p < cfg.workspace_min) or np.any(p > cfg.workspace_max))


def replay_twists(twists_world: np.ndarray, cfg: ReplayConfig, sim: Gen3Sim | None = None,
                  q0: np.ndarray | None = None) -> Replay:
    """Drive the arm with (n, 6) world-frame box twists, one per ``cfg.controller.dt``.

    ``sim`` answers self-collision queries (None or ``check_collisions=False``:
    none checked). ``q0`` (7,) overrides the start joint angles.
    """
    u = np.asarray(twists_world, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != 6:
        raise DataError(f"twists must have shape (n, 6), got {u.shape}")
    n, dt, tool = u.shape[0], cfg.controller.dt, cfg.box.tool()
    ub = world_twists_to_base(u, cfg)
    ctl = ResolvedRateController(cfg.controller, tool=tool)
    q = np.empty((n + 1, 7))
    q[0] = cfg.start_q() if q0 is None else q0
    qd, cmd, exe, ach = (np.zeros((n, k)) for k in (7, 6, 6, 6))
    man = np.zeros(n)
    flags = {k: np.zeros(n, bool) for k in FLAG_NAMES}
    box = np.empty((n + 1, 4, 4))
    box[0] = gen3.link_poses(q[0], tool)[9]
    coll, outside = np.zeros(n + 1, bool), np.zeros(n + 1, bool)
    pairs: set[tuple[str, str]] = set()
    check = sim is not None and cfg.check_collisions

    def observe(k: int) -> None:
        outside[k] = _outside(box[k], cfg)
        if sim is not None:  # also drives the GUI when there is one
            sim.set_q(q[k])
        if check and sim is not None:
            hits = sim.self_collisions()
            coll[k] = bool(hits)
            pairs.update((sim.link_name(a), sim.link_name(b)) for a, b in hits)

    observe(0)
    for k in range(n):
        r = ctl.step(q[k], ub[k])
        qd[k], cmd[k], exe[k], ach[k], man[k] = r.qd, r.commanded, r.executed, r.achieved, r.manipulability
        for name in FLAG_NAMES:
            flags[name][k] = getattr(r, name)
        q[k + 1] = integrate(q[k], r.qd, dt)
        box[k + 1] = gen3.link_poses(q[k + 1], tool)[9]
        observe(k + 1)
    return Replay(dt, q, qd, box, cmd, exe, ach, man, flags, coll, pairs, outside)


def integrate_twists(T0: np.ndarray, twists: np.ndarray, dt: float) -> np.ndarray:
    """Box poses (n+1, 4, 4) from pose ``T0`` under (n, 6) twists held for ``dt`` s each.

    Twists and poses share one frame; w is the spatial angular velocity, so
    ``R_{k+1} = exp(w_k dt) R_k`` and ``p_{k+1} = p_k + v_k dt``.
    """
    tw = np.asarray(twists, dtype=np.float64)
    out = np.repeat(np.asarray(T0, np.float64)[None], tw.shape[0] + 1, axis=0)
    out[:, :3, :3] = integrate_matrix(out[0, :3, :3], tw[:, 3:], dt)
    out[:, :3, 3] = np.cumsum(np.concatenate([out[:1, :3, 3], tw[:, :3] * dt]), axis=0)
    return out


def pose_errors(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-time translation (m) and rotation (rad) distance between pose stacks (n, 4, 4)."""
    dp = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    dr = np.array([np.linalg.norm(log_map(a.T @ b)) for a, b in zip(A[:, :3, :3], B[:, :3, :3])])
    return dp, dr


def world_twists_to_base(twists: np.ndarray, cfg: ReplayConfig) -> np.ndarray:
    """(n, 6) world-frame twists expressed in ``base_link``."""
    R = cfg.world_to_base
    tw = np.asarray(twists, dtype=np.float64)
    return np.concatenate([tw[:, :3] @ R.T, tw[:, 3:] @ R.T], axis=1)
