"""Kinova Gen3 7-DoF kinematics from Kinova's published joint table.

Frames are those of Kinova's official description: ``base_link`` (z up, x
forward), the seven actuator links, and ``end_effector_link`` (the tool
flange, z pointing out of the bracelet). Every joint turns about its own
local z axis after its fixed origin transform. Units: metres, radians.

Public API (docs/architecture.md): :func:`forward_kinematics`. The rest
(:func:`link_poses`, :func:`jacobian`, the joint table) serves the
controller and the validator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError

PI = float(np.pi)


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: fixed origin (parent -> child) then a turn about local z.

    ``xyz`` metres and ``rpy`` radians (URDF convention, R = Rz(y) Ry(p) Rx(r));
    ``lower``/``upper`` in rad (None: continuous); ``velocity`` in rad/s.
    """

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    lower: float | None
    upper: float | None
    velocity: float

    @property
    def continuous(self) -> bool:
        return self.lower is None


LINKS: tuple[str, ...] = ("base_link", "shoulder_link", "half_arm_1_link", "half_arm_2_link",
                          "forearm_link", "spherical_wrist_1_link", "spherical_wrist_2_link",
                          "bracelet_link")
EE_LINK = "end_effector_link"

#: Kinova's published kinematics (issue #8): joint origins, limits, speeds.
JOINTS: tuple[JointSpec, ...] = (
    JointSpec("joint_1", LINKS[0], LINKS[1], (0.0, 0.0, 0.15643), (PI, 0.0, 0.0), None, None, 1.3963),
    JointSpec("joint_2", LINKS[1], LINKS[2], (0.0, 0.005375, -0.12838), (PI / 2, 0.0, 0.0), -2.24, 2.24, 1.3963),
    JointSpec("joint_3", LINKS[2], LINKS[3], (0.0, -0.21038, -0.006375), (-PI / 2, 0.0, 0.0), None, None, 1.3963),
    JointSpec("joint_4", LINKS[3], LINKS[4], (0.0, 0.006375, -0.21038), (PI / 2, 0.0, 0.0), -2.57, 2.57, 1.3963),
    JointSpec("joint_5", LINKS[4], LINKS[5], (0.0, -0.20843, -0.006375), (-PI / 2, 0.0, 0.0), None, None, 1.2218),
    JointSpec("joint_6", LINKS[5], LINKS[6], (0.0, 0.00017505, -0.10593), (PI / 2, 0.0, 0.0), -2.09, 2.09, 1.2218),
    JointSpec("joint_7", LINKS[6], LINKS[7], (0.0, -0.10593, -0.00017505), (-PI / 2, 0.0, 0.0), None, None, 1.2218),
)
#: Fixed bracelet -> end_effector_link transform (xyz m, rpy rad).
EE_XYZ: tuple[float, float, float] = (0.0, 0.0, -0.061525)
EE_RPY: tuple[float, float, float] = (PI, 0.0, 0.0)

N_JOINTS = 7
VELOCITY_LIMITS = np.array([j.velocity for j in JOINTS])
LOWER = np.array([-np.inf if j.lower is None else j.lower for j in JOINTS])
UPPER = np.array([np.inf if j.upper is None else j.upper for j in JOINTS])
CONTINUOUS = np.array([j.continuous for j in JOINTS])
#: Kinova's Cartesian limits for the tool: m/s and rad/s.
MAX_LINEAR_SPEED = 0.5
MAX_ANGULAR_SPEED = 1.74
#: Kinova's "Home" pose (rad), the default posture and start pose.
HOME = np.deg2rad([0.0, 15.0, 180.0, 230.0 - 360.0, 0.0, 55.0, 90.0])


def rpy_matrix(rpy: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """(3, 3) rotation of URDF roll-pitch-yaw (fixed axes x, y, z): Rz(y) @ Ry(p) @ Rx(r)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def transform(xyz, rpy) -> np.ndarray:
    """(4, 4) homogeneous transform from a translation (m) and URDF rpy (rad)."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


_ORIGINS = np.stack([transform(j.xyz, j.rpy) for j in JOINTS])  # (7, 4, 4)
_T_EE = transform(EE_XYZ, EE_RPY)


def _check_q(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (N_JOINTS,):
        raise DataError(f"Gen3 joint vector must have shape (7,), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise DataError("Gen3 joint angles must be finite")
    return q


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    return T


def link_poses(q, tool: np.ndarray | None = None) -> np.ndarray:
    """Poses in ``base_link`` of every frame for joint angles ``q`` (7,) rad.

    Returns (10, 4, 4): index 0 ``base_link`` (identity), 1..7 the actuator
    links (child of joint i, after the joint turn), 8 ``end_effector_link``,
    9 the tool frame ``T_ee_tool`` (identity when ``tool`` is None).
    """
    q = _check_q(q)
    out = np.empty((10, 4, 4))
    T = np.eye(4)
    out[0] = T
    for i in range(N_JOINTS):
        T = T @ _ORIGINS[i] @ _rot_z(q[i])
        out[i + 1] = T
    out[8] = T @ _T_EE
    out[9] = out[8] if tool is None else out[8] @ tool
    return out


def forward_kinematics(q) -> np.ndarray:
    """(4, 4) pose of ``end_effector_link`` in ``base_link`` for joint angles ``q`` (7,) rad."""
    return link_poses(q)[8]


def jacobian(q, tool: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Geometric Jacobian of the tool point, ``base_link`` frame.

    Returns ``(J, T_tool)``: J (6, 7) maps joint rates (rad/s) to the tool
    twist (v of the tool origin [m/s], w [rad/s]), both in ``base_link``;
    T_tool (4, 4) the tool pose (``end_effector_link`` when ``tool`` is None).
    """
    P = link_poses(q, tool)
    p = P[9, :3, 3]
    z = P[1:8, :3, 2]  # (7, 3) joint axes: local z of each child frame
    o = P[1:8, :3, 3]
    J = np.empty((6, N_JOINTS))
    J[:3] = np.cross(z, p - o).T
    J[3:] = z.T
    return J, P[9]


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's measure sqrt(det(J J^T)) of a (6, 7) Jacobian (0 at a singularity)."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def wrap_continuous(q: np.ndarray) -> np.ndarray:
    """Continuous joints wrapped to (-pi, pi]; bounded joints unchanged."""
    q = np.array(q, dtype=np.float64)
    q[CONTINUOUS] = np.pi - np.mod(np.pi - q[CONTINUOUS], 2 * np.pi)
    return q
