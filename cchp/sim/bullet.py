"""The Gen3 in PyBullet: a context manager that owns one physics client.

The arm is driven kinematically (joint states are set, not simulated); the
client answers forward kinematics of the generated URDF and self-collision
queries between links that are not neighbours in the chain. DIRECT mode by
default; ``gui=True`` opens PyBullet's window and needs a display.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from typing import Any
from pathlib import Path

import numpy as np

from cchp.core.errors import CchpError, DataError
from cchp.sim import gen3
from cchp.sim.urdf import BOX_LINK, BoxSpec, write_gen3_urdf


@contextlib.contextmanager
def _stdout_to_stderr():
    """PyBullet's C code prints to fd 1; keep stdout clean for ``--json``."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        _c_fflush()
        os.dup2(saved, 1)
        os.close(saved)


def _c_fflush() -> None:
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _import_pybullet():
    with _stdout_to_stderr():
        import pybullet

    return pybullet


class Gen3Sim:
    """One PyBullet client with the generated Gen3 (holding ``box`` when given).

    Link indices (PyBullet's): -1 base_link, 0..6 shoulder..bracelet,
    7 end_effector_link, 8 box_link. Use as ``with Gen3Sim(box) as sim: ...``.
    """

    def __init__(self, box: BoxSpec | None = None, gui: bool = False, urdf_path: str | Path | None = None) -> None:
        self.box = box
        self.gui = gui
        self._urdf_path = urdf_path
        self._tmp: tempfile.TemporaryDirectory | None = None
        self.client: int | None = None
        self.robot: int | None = None
        self.pb: Any = None  # the pybullet module (no type information), once entered

    def __enter__(self) -> "Gen3Sim":
        self.pb = pb = _import_pybullet()
        if self._urdf_path is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="cchp-gen3-")
            path = write_gen3_urdf(Path(self._tmp.name) / "gen3.urdf", self.box)
        else:
            path = Path(self._urdf_path)
            if not path.is_file():
                raise DataError(f"URDF {path} not found")
        if self.gui and not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
            raise CchpError("--gui needs a display (DISPLAY is not set); run without --gui for headless DIRECT mode")
        with _stdout_to_stderr():
            self.client = pb.connect(pb.GUI if self.gui else pb.DIRECT)
            if self.client < 0:
                raise CchpError("cannot start PyBullet")
            flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
            try:
                self.robot = pb.loadURDF(str(path), useFixedBase=True, flags=flags, physicsClientId=self.client)
            except pb.error as e:
                raise DataError(f"PyBullet cannot load {path}: {e}") from e
        names = [pb.getJointInfo(self.robot, i, physicsClientId=self.client)[12].decode()
                 for i in range(pb.getNumJoints(self.robot, physicsClientId=self.client))]
        self.link_index = {n: i for i, n in enumerate(names)} | {"base_link": -1}
        missing = [n for n in (*gen3.LINKS[1:], gen3.EE_LINK) if n not in self.link_index]
        if missing:
            raise DataError(f"URDF {path} lacks Gen3 links {missing}")
        self._movable = [self.link_index[j.child] for j in gen3.JOINTS]
        self._ignored = self._neighbour_pairs()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None and self.pb is not None:
            with contextlib.suppress(Exception):
                self.pb.disconnect(physicsClientId=self.client)
        self.client = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def _neighbour_pairs(self) -> set[tuple[int, ...]]:
        """Link pairs never checked: chain neighbours, fixed links (flange, box) merged with the bracelet."""
        chain = [-1, *self._movable]
        pairs = {tuple(sorted(p)) for p in zip(chain, chain[1:])}
        bracelet, wrist_2 = chain[-1], chain[-2]
        for name in (gen3.EE_LINK, BOX_LINK):
            if name in self.link_index:
                i = self.link_index[name]
                pairs |= {tuple(sorted((bracelet, i))), tuple(sorted((wrist_2, i)))}
        if BOX_LINK in self.link_index:
            pairs.add(tuple(sorted((self.link_index[gen3.EE_LINK], self.link_index[BOX_LINK]))))
        return pairs

    def set_q(self, q: np.ndarray) -> None:
        """Set the seven joint angles (rad)."""
        for idx, a in zip(self._movable, np.asarray(q, dtype=np.float64)):
            self.pb.resetJointState(self.robot, idx, float(a), physicsClientId=self.client)

    def link_pose(self, link: str) -> np.ndarray:
        """(4, 4) pose in ``base_link`` of ``link``'s URDF frame, as PyBullet computes it."""
        pb = self.pb
        s = pb.getLinkState(self.robot, self.link_index[link], computeForwardKinematics=True,
                            physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = s[4]
        return T

    def self_collisions(self) -> list[tuple[int, int]]:
        """Link index pairs (a < b) in contact at the current joint angles, neighbours excluded."""
        pb = self.pb
        pb.performCollisionDetection(physicsClientId=self.client)
        hits = set()
        for c in pb.getContactPoints(self.robot, self.robot, physicsClientId=self.client):
            pair = tuple(sorted((c[3], c[4])))
            if pair not in self._ignored and c[8] < 0.0:
                hits.add(pair)
        return sorted(hits)

    def link_name(self, index: int) -> str:
        return next(n for n, i in self.link_index.items() if i == index)
