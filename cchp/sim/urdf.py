"""The Gen3 7-DoF URDF, written by code from :mod:`cchp.sim.gen3`'s joint table.

Collision and visual geometry are capsules from each link's origin to the
next joint's origin (radius sized to Kinova's actuators), a cylinder for the
base, and optionally the held box as a fixed link on ``end_effector_link``.
Inertias are solid-cylinder approximations with Kinova's published link
masses; the validator drives the model kinematically, so they only matter
for a dynamic simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from cchp.core.errors import DataError
from cchp.sim import gen3

#: Capsule radius (m) and mass (kg) per actuator link, base first.
_LINK_RADIUS = (0.055, 0.05, 0.05, 0.045, 0.045, 0.038, 0.038, 0.038)
_LINK_MASS = (1.70, 1.38, 1.16, 1.16, 0.93, 0.68, 0.68, 0.50)
BOX_LINK = "box_link"


@dataclass(frozen=True)
class BoxSpec:
    """The held box: ``size`` (3,) metres; its origin ``offset`` m along the flange z axis.

    The box frame is ``end_effector_link`` translated by ``offset`` along z,
    so the box axes are the flange's axes.
    """

    size: tuple[float, float, float] = (0.20, 0.15, 0.10)
    offset: float = 0.12
    mass: float = 0.5

    def __post_init__(self) -> None:
        if len(self.size) != 3 or min(self.size) <= 0 or not np.all(np.isfinite(self.size)):
            raise DataError(f"box size must be three positive lengths in m, got {self.size}")
        if not (np.isfinite(self.offset) and self.offset > self.size[2] / 2):
            raise DataError(f"box offset ({self.offset} m) must exceed half its depth ({self.size[2] / 2} m) "
                            "so the box clears the flange")
        if not self.mass > 0:
            raise DataError("box mass must be > 0 kg")

    def tool(self) -> np.ndarray:
        """(4, 4) pose of the box frame in ``end_effector_link``."""
        T = np.eye(4)
        T[2, 3] = self.offset
        return T


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def _matrix_rpy(R: np.ndarray) -> np.ndarray:
    """URDF rpy (r, p, y) of a rotation matrix (inverse of :func:`gen3.rpy_matrix`)."""
    p = np.arcsin(-np.clip(R[2, 0], -1.0, 1.0))
    if abs(np.cos(p)) < 1e-9:  # gimbal lock: put everything in roll
        return np.array([np.arctan2(-R[1, 2], R[1, 1]), p, 0.0])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), p, np.arctan2(R[1, 0], R[0, 0])])


def _align_z(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z to the unit direction ``d`` (3,)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.arctan2(s, c)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _segment_geometry(end: np.ndarray, radius: float) -> tuple[str, str, float]:
    """(origin xml, geometry xml, length) of a capsule from the link origin to ``end`` (3,) m."""
    length = float(np.linalg.norm(end))
    rpy = _matrix_rpy(_align_z(end / length))
    origin = f'<origin xyz="{_fmt(end / 2)}" rpy="{_fmt(rpy)}"/>'
    return origin, f'<capsule radius="{radius:.6g}" length="{length:.6g}"/>', length


def _inertial(mass: float, radius: float, length: float, origin: str) -> str:
    ixx = mass * (3 * radius**2 + length**2) / 12
    izz = mass * radius**2 / 2
    return (f'<inertial>{origin}<mass value="{mass:.6g}"/><inertia ixx="{ixx:.6g}" ixy="0" ixz="0" '
            f'iyy="{ixx:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')


def _link(name: str, origin: str, geometry: str, inertial: str, rgba: str) -> str:
    return (f'  <link name={quoteattr(name)}>\n    {inertial}\n'
            f'    <visual>{origin}<geometry>{geometry}</geometry>'
            f'<material name="{name}_mat"><color rgba="{rgba}"/></material></visual>\n'
            f'    <collision>{origin}<geometry>{geometry}</geometry></collision>\n  </link>\n')


def _joint(j: gen3.JointSpec) -> str:
    kind = "continuous" if j.continuous else "revolute"
    lim = (f'<limit effort="39" velocity="{j.velocity}"/>' if j.continuous else
           f'<limit lower="{j.lower}" upper="{j.upper}" effort="39" velocity="{j.velocity}"/>')
    return (f'  <joint name="{j.name}" type="{kind}"><parent link="{j.parent}"/><child link="{j.child}"/>'
            f'<origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/><axis xyz="0 0 1"/>{lim}</joint>\n')


def gen3_urdf(box: BoxSpec | None = None) -> str:
    """URDF text of the Gen3 7-DoF arm (links and joints named as Kinova's), optionally holding ``box``."""
    parts = ['<?xml version="1.0"?>\n<robot name="gen3_7dof_cchp">\n']
    ends = [np.array(j.xyz) for j in gen3.JOINTS] + [np.array(gen3.EE_XYZ)]
    for i, name in enumerate(gen3.LINKS):
        end = ends[i]
        if i == 0:  # the base: a cylinder up to joint 1
            length = float(end[2])
            origin = f'<origin xyz="0 0 {length / 2:.10g}" rpy="0 0 0"/>'
            geometry = f'<cylinder radius="{_LINK_RADIUS[0]}" length="{length:.6g}"/>'
        else:
            origin, geometry, length = _segment_geometry(end, _LINK_RADIUS[i])
        parts.append(_link(name, origin, geometry, _inertial(_LINK_MASS[i], _LINK_RADIUS[i], length, origin),
                           "0.75 0.75 0.78 1"))
        if i < gen3.N_JOINTS:
            parts.append(_joint(gen3.JOINTS[i]))
    parts.append(f'  <link name="{gen3.EE_LINK}"><inertial><mass value="0.001"/>'
                 '<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>\n')
    parts.append(f'  <joint name="end_effector" type="fixed"><parent link="{gen3.LINKS[-1]}"/>'
                 f'<child link="{gen3.EE_LINK}"/><origin xyz="{_fmt(gen3.EE_XYZ)}" rpy="{_fmt(gen3.EE_RPY)}"/>'
                 '</joint>\n')
    if box is not None:
        geometry = f'<box size="{_fmt(box.size)}"/>'
        origin = '<origin xyz="0 0 0" rpy="0 0 0"/>'
        sx, sy, sz = box.size
        inertial = (f'<inertial>{origin}<mass value="{box.mass}"/><inertia ixx="{box.mass * (sy**2 + sz**2) / 12:.6g}"'
                    f' ixy="0" ixz="0" iyy="{box.mass * (sx**2 + sz**2) / 12:.6g}" iyz="0" '
                    f'izz="{box.mass * (sx**2 + sy**2) / 12:.6g}"/></inertial>')
        parts.append(_link(BOX_LINK, origin, geometry, inertial, "0.85 0.6 0.3 1"))
        parts.append(f'  <joint name="box_attach" type="fixed"><parent link="{gen3.EE_LINK}"/>'
                     f'<child link="{BOX_LINK}"/><origin xyz="0 0 {box.offset:.10g}" rpy="0 0 0"/></joint>\n')
    parts.append("</robot>\n")
    return "".join(parts)


def write_gen3_urdf(path: str | Path, box: BoxSpec | None = None) -> Path:
    """Write :func:`gen3_urdf` to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(gen3_urdf(box))
    return path
