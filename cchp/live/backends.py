"""Where ``cchp live`` sends its twists: a small robot interface and its two implementations.

- :class:`UdpRobot` (``--robot udp://HOST:PORT``): one 64-byte datagram per frame pair
  (:mod:`cchp.robot.datagram`) to a receiver that drives the arm (:class:`cchp.robot.udp.TwistReceiver`
  is the reference one, with its deadman);
- :class:`SimRobot` (``--robot sim``): the simulated Gen3 (PyBullet, :class:`cchp.sim.bullet.Gen3Sim`)
  driven by the resolved-rate controller (:class:`cchp.sim.control.ResolvedRateController`), one control
  step per twist; the arm hitting itself or leaving its workspace raises :class:`RobotError`.

Twists are (6,) vx vy vz [m/s], wx wy wz [rad/s] of the held box in the robot's ``base_link`` frame.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Protocol

import numpy as np

from cchp.core.errors import CchpError

if TYPE_CHECKING:
    from cchp.sim.bullet import Gen3Sim
    from cchp.sim.control import ResolvedRateController

ZERO = np.zeros(6)


class RobotError(CchpError):
    """The robot side cannot go on (the live loop stops it and ends with a ``robot_error`` fault)."""


class RobotBackend(Protocol):
    """What the live loop drives. Use as a context manager (``__exit__`` leaves the arm at zero twist)."""

    name: str

    def send(self, twist_base: np.ndarray, capture_ns: int, flags: frozenset[str]) -> None:
        """Command ``twist_base`` (6,) for the frame pair captured at ``capture_ns`` (ns, Unix epoch)."""
        ...

    def stop(self, flags: frozenset[str]) -> None:
        """Command zero twist now (``flags`` include ``stop`` and why)."""
        ...

    def state_messages(self, t_ns: int) -> list[tuple[str, str, dict]]:
        """``(topic, schema, message)`` of the robot's state after the last command, to record (may be empty)."""
        ...


class UdpRobot:
    """The datagram link: ``max_age_s`` goes into every datagram (the receiver's deadman, s). A host name is
    resolved once, here (OSError when it cannot be), never per datagram."""

    def __init__(self, host: str, port: int, max_age_s: float = 0.1) -> None:
        import socket

        from cchp.robot.udp import TwistSender

        self.name = f"udp://{host}:{port}"
        address = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)[0][4][0]
        self._tx = TwistSender(str(address), port, max_age_s=max_age_s)

    @property
    def seq(self) -> int:
        """The next datagram's sequence number."""
        return self._tx.seq

    def __enter__(self) -> "UdpRobot":
        return self

    def __exit__(self, *exc) -> None:
        self._tx.close()

    def send(self, twist_base, capture_ns: int, flags: frozenset[str]) -> None:
        self._tx.send(twist_base, capture_ns, flags)

    def stop(self, flags: frozenset[str]) -> None:
        """Three zero-twist datagrams flagged ``stop`` and why (``flags``; a datagram may be lost)."""
        now = time.time_ns()
        for _ in range(3):
            self._tx.send(ZERO, now, frozenset(flags) | {"stop"})

    def state_messages(self, t_ns: int) -> list[tuple[str, str, dict]]:
        return []


class SimRobot:
    """The simulated Gen3 holding the box from ``replay``'s start pose (:class:`cchp.sim.replay.ReplayConfig`;
    its controller limits and ``dt``, the camera period, apply). ``commanded``: the last twist commanded
    (6,); ``log``: ``(time.monotonic_ns(), twist)`` of every command, stops included."""

    def __init__(self, replay=None, check_collisions: bool = True) -> None:
        from cchp.sim.replay import ReplayConfig

        self.name = "sim"
        self.config = replay or ReplayConfig()
        self.check_collisions = check_collisions
        self.commanded = ZERO.copy()
        self.log: list[tuple[int, np.ndarray]] = []
        self._sim: Gen3Sim | None = None
        self._ctl: ResolvedRateController | None = None

    def __enter__(self) -> "SimRobot":
        from cchp.sim import gen3
        from cchp.sim.bullet import Gen3Sim
        from cchp.sim.control import ResolvedRateController

        self._tool = self.config.box.tool()
        self.q = self.config.start_q()
        self.qd = np.zeros(gen3.N_JOINTS)
        self._ctl = ResolvedRateController(self.config.controller, tool=self._tool)
        self._sim = Gen3Sim(self.config.box).__enter__()
        self._sim.set_q(self.q)
        return self

    def __exit__(self, *exc) -> None:
        self.stop(frozenset({"stop"}))
        if self._sim is not None:
            self._sim.close()
            self._sim = None

    def box_pose(self) -> np.ndarray:
        """(4, 4) pose of the held box in ``base_link``."""
        from cchp.sim import gen3

        return gen3.link_poses(self.q, self._tool)[9]

    def send(self, twist_base, capture_ns: int, flags: frozenset[str]) -> None:
        from cchp.sim.control import integrate

        assert self._ctl is not None and self._sim is not None, "a SimRobot moves inside its with block"
        tw = np.asarray(twist_base, dtype=np.float64).reshape(6)
        self._command(tw)
        r = self._ctl.step(self.q, tw)
        self.q, self.qd = integrate(self.q, r.qd, self.config.controller.dt), r.qd
        self._sim.set_q(self.q)
        p = self.box_pose()[:3, 3]
        if np.any(p < self.config.workspace_min) or np.any(p > self.config.workspace_max):
            raise RobotError(f"the simulated box left its workspace: at {np.round(p, 3).tolist()} m in base_link")
        if self.check_collisions:
            hits = self._sim.self_collisions()
            if hits:
                names = ", ".join(f"{self._sim.link_name(a)}/{self._sim.link_name(b)}" for a, b in hits)
                raise RobotError(f"the simulated arm hit itself ({names})")

    def stop(self, flags: frozenset[str]) -> None:
        self._command(ZERO.copy())
        if self._ctl is not None:  # the arm holds still: no joint rate to carry into the next step
            self.qd = np.zeros_like(self.qd)
            self._ctl.reset()

    def _command(self, twist: np.ndarray) -> None:
        self.commanded = twist
        self.log.append((time.monotonic_ns(), twist))

    def state_messages(self, t_ns: int) -> list[tuple[str, str, dict]]:
        from cchp.live.messages import JOINT_STATES, SIM_BOX_POSE
        from cchp.sim import gen3
        from cchp.sim.mcap_out import pose_message
        from collect import joint_state_message

        joints = joint_state_message(t_ns, "live", [j.name for j in gen3.JOINTS], self.q, self.qd)
        return [(JOINT_STATES, "cchp.JointState", joints),
                (SIM_BOX_POSE, "foxglove.PoseInFrame", pose_message(t_ns, self.box_pose()))]
