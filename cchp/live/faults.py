"""The faults of ``cchp live``: each one stops the robot (zero twist, flagged ``stop``) and ends the run.

- ``hand_lost`` (exit 3, flags stop + hand_lost): the hand, once seen, missing past the brake time;
- ``camera_stalled`` (exit 4, flags stop + camera_stalled): no frame pair for the stall timeout, or a
  camera stopped delivering;
- ``policy_error`` (exit 5, flags stop + policy_error): the policy raised, or refused its input;
- ``robot_error`` (exit 6, flag stop): the robot failed (a send raised; the simulated arm hit itself or
  left its workspace).

docs/live.md holds the same list as a table, with what the robot side does.
"""

from __future__ import annotations

from dataclasses import dataclass

from cchp.core.errors import CchpError


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault: its datagram flag (None: only ``stop``), its ``cchp.Health`` kind, its exit code."""

    name: str
    flag: str | None
    health_kind: str
    exit_code: int


FAULTS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("hand_lost", "hand_lost", "tracking_lost", 3),
    FaultKind("camera_stalled", "camera_stalled", "stall", 4),
    FaultKind("policy_error", "policy_error", "other", 5),
    FaultKind("robot_error", None, "other", 6),
)}


@dataclass(frozen=True)
class Fault:
    """A fault that happened: its kind (a key of :data:`FAULTS`), a one-line reason, the capture time (ns) of
    the last pair before it (0: none) and when it was detected (``time.monotonic_ns``)."""

    kind: str
    reason: str
    t_ns: int
    detected_ns: int

    def __post_init__(self) -> None:
        if self.kind not in FAULTS:
            raise ValueError(f"unknown fault kind {self.kind!r}")

    @property
    def flags(self) -> frozenset[str]:
        """The datagram flags of the stop this fault sends."""
        flag = FAULTS[self.kind].flag
        return frozenset({"stop"} | ({flag} if flag else set()))

    @property
    def exit_code(self) -> int:
        return FAULTS[self.kind].exit_code

    def to_dict(self) -> dict:
        return {"kind": self.kind, "reason": self.reason, "t_ns": self.t_ns, "exit_code": self.exit_code}


class LiveFault(CchpError):
    """``cchp live`` ended on a fault (the robot was stopped first): one line, the fault's exit code."""

    def __init__(self, fault: Fault) -> None:
        super().__init__(f"live loop stopped the robot: {fault.kind.replace('_', ' ')}: {fault.reason}")
        self.fault = fault
        self.exit_code = fault.exit_code
