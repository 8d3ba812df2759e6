"""The status of a running ``cchp live``: one terminal line, and the same fields as a ``--json`` event.

Fields: capture time elapsed and left (``--max-seconds``; None: no limit), frames per second per camera,
dropped frames, pairs, over the last second the box and hand tracking rates and the latency from a
pair's later frame arriving to its twist being sent (median and max, ms), the policy's status, the
speeds commanded (m/s, rad/s) and the robot.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class LiveStatus:
    """One status tick (see the module docstring; rates in [0, 1], latencies in ms, None when unknown)."""

    elapsed_s: float
    time_left_s: float | None
    fps: dict = field(default_factory=dict)
    drops: int = 0
    pairs: int = 0
    box_rate: float = 0.0
    hand_rate: float = 0.0
    latency_ms_p50: float | None = None
    latency_ms_max: float | None = None
    policy_status: str = "ready"
    speed_m_s: float = 0.0
    turn_rad_s: float = 0.0
    robot: str = ""

    def line(self) -> str:
        fps = " ".join(f"{k} {v:4.1f}fps" for k, v in self.fps.items())
        lat = ("lat --" if self.latency_ms_p50 is None
               else f"lat {self.latency_ms_p50:.1f}/{self.latency_ms_max:.1f}ms")
        left = "" if self.time_left_s is None else f"  left {_clock(self.time_left_s)}"
        return (f"{self.elapsed_s:7.1f}s{left}  {fps}  drops {self.drops}  box {100 * self.box_rate:3.0f}%  "
                f"hand {100 * self.hand_rate:3.0f}%  {lat}  {self.policy_status}  "
                f"{self.speed_m_s:.2f}m/s {self.turn_rad_s:.2f}rad/s -> {self.robot}")

    def event(self) -> dict:
        """The ``--json`` ``"status"`` event's fields."""
        return asdict(self)


def _clock(seconds: float) -> str:
    s = max(int(round(seconds)), 0)
    return f"{s // 60}:{s % 60:02d}"


def live_status(rec_status, loop, max_seconds: float | None, robot: str) -> LiveStatus:
    """The status from the recorder's (``collect.recorder.RecordStatus``) and the loop's figures."""
    fig = loop.recent_figures()
    tw = np.asarray(loop.twist, dtype=np.float64)
    elapsed = float(rec_status.elapsed_s)
    return LiveStatus(elapsed_s=elapsed, time_left_s=None if max_seconds is None else max(max_seconds - elapsed, 0.0),
                      fps=dict(rec_status.fps), drops=int(rec_status.drops), pairs=int(rec_status.pairs),
                      box_rate=fig["box_rate"], hand_rate=fig["hand_rate"], latency_ms_p50=fig["latency_ms_p50"],
                      latency_ms_max=fig["latency_ms_max"], policy_status=loop.status,
                      speed_m_s=float(np.linalg.norm(tw[:3])), turn_rad_s=float(np.linalg.norm(tw[3:])), robot=robot)
