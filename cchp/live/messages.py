"""What ``cchp live`` adds to a recording: its topics and the builders of their messages.

Beside what the recorder writes (``/hand/keypoints``, ``/box/track``, ``/{cam}/aruco``, ``/health``, ...):

- ``/live/twist`` ``cchp.Twist``: the safe twist of every step, world frame (the policy's output);
- ``/live/twist_base`` ``cchp.Twist``: the same twist in the robot's ``base_link`` frame (what is sent);
- ``/live/step`` ``cchp.LiveStep``: the step's policy status, the datagram flags sent and the latency from
  the pair's later frame arriving to the twist being sent (ns; null when nothing was sent);
- ``/sim/joint_states`` ``cchp.JointState`` and ``/sim/box/pose`` ``foxglove.PoseInFrame`` (``base_link``):
  the simulated arm after each step (``--robot sim`` only; the topics of ``cchp validate``'s sim.mcap);
- faults on ``/health`` (``cchp.Health``, source ``live``).

Every message's publish time is the capture time of the pair it answers.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from collect import stamp

TWIST = "/live/twist"
TWIST_BASE = "/live/twist_base"
STEP = "/live/step"
JOINT_STATES = "/sim/joint_states"
SIM_BOX_POSE = "/sim/box/pose"


def twist_message(t_ns: int, twist: Sequence[float], frame_id: str) -> dict:
    """cchp.Twist: ``twist`` (6,) vx vy vz [m/s], wx wy wz [rad/s] in ``frame_id`` (finite: a safe twist)."""
    v = [float(x) for x in twist]
    return {"timestamp": stamp(t_ns), "frame_id": frame_id, "linear": dict(zip("xyz", v[:3])),
            "angular": dict(zip("xyz", v[3:6])), "version": 1}


def step_message(t_ns: int, seq: int, policy_status: str, flags: Iterable[str], latency_ns: int | None) -> dict:
    """cchp.LiveStep: step ``seq`` (from 0; the datagram's seq on ``--robot udp``), the policy's status, the
    flags sent and the frame arrival -> sent latency in ns (None: nothing was sent)."""
    return {"timestamp": stamp(t_ns), "seq": int(seq), "policy_status": str(policy_status),
            "flags": sorted(flags), "latency_ns": None if latency_ns is None else max(int(latency_ns), 0),
            "version": 1}
