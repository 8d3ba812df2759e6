"""One ``cchp live`` session: camera frames -> 3D hand -> online policy -> safety filter -> robot, in one
process at the camera rate, everything recorded into one MCAP file.

:func:`run_live` runs :func:`collect.record` (cameras, pairing, triangulation, box tracking, the file) with
the :class:`cchp.live.loop.LiveLoop` as its per-pair consumer, the :class:`cchp.live.watchdog.Watchdog`
beside it, and every twist going through one :class:`cchp.live.link.RobotLink`. Whatever ends the session
(the end of a replayed file, ``max_seconds``, Ctrl-C, a fault, an error), the robot is sent a stop and the
recording is finished; a fault is in the summary (and on ``/health``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.live.faults import Fault
from cchp.live.link import RobotLink
from cchp.live.loop import LiveLoop
from cchp.live.status import LiveStatus, live_status
from cchp.live.watchdog import Watchdog

#: the largest stall timeout: with it, the robot side is at zero within 0.25 s of the last twist
MAX_STALL_S = 0.2
#: a source's ``end_reason`` at a normal end (a replayed file or folder), not a fault
SOURCE_ENDS = ("end of file", "end of folder")


@dataclass(frozen=True)
class LiveConfig:
    """Session settings: ids for the recording's metadata; ``stall_timeout_s``: the longest gap between two
    twists (s; also each datagram's ``max_age_s``, the receiver's deadman); ``start_timeout_s``: the longest
    wait for the first frame pair (s); ``world_yaw_deg``: the robot base's yaw against the calibration's
    world (deg, about z); ``max_seconds``: capture time to run (None: until the sources end or Ctrl-C);
    ``synthetic``: the session's ``synthetic`` flag (a simulated user before simulated cameras)."""

    user_id: str = "unknown"
    handler_id: str = "live"
    stall_timeout_s: float = 0.1
    start_timeout_s: float = 10.0
    world_yaw_deg: float = 0.0
    max_seconds: float | None = None
    status_interval_s: float = 0.5
    synthetic: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.stall_timeout_s) and 0 < self.stall_timeout_s <= MAX_STALL_S):
            raise DataError(f"the stall timeout must be in (0, {MAX_STALL_S}] s (the robot stops within 0.25 s of "
                            f"the last twist), got {self.stall_timeout_s}")
        if not (math.isfinite(self.start_timeout_s) and self.start_timeout_s > 0):
            raise DataError("the start timeout must be > 0 s")
        if not math.isfinite(self.world_yaw_deg):
            raise DataError("the world yaw must be finite (deg)")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise DataError("--max-seconds must be > 0")

    @property
    def world_to_base(self) -> np.ndarray:
        """(3, 3) rotation taking world-frame vectors into ``base_link``."""
        a = math.radians(self.world_yaw_deg)
        return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


@dataclass
class LiveSummary:
    """What a session did: the recording, why it ended, the fault (None: none), pairs seen, twists sent,
    capture time (s), latency frame arrival -> sent (ms: p50, p99, max, n), tracking fractions, the robot;
    ``recording``: the recorder's own summary; ``loop``: the :class:`LiveLoop` (its steps, for tests)."""

    path: str
    stop_reason: str
    fault: Fault | None
    pairs: int
    sent: int
    duration_s: float
    latency_ms: dict
    hand_seen_fraction: float
    box_valid_fraction: float
    robot: str
    recording: dict = field(default_factory=dict)
    loop: LiveLoop | None = None

    def to_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if k != "loop"}
        d["fault"] = None if self.fault is None else self.fault.to_dict()
        return d


def latency_figures(latencies_ns: Sequence[int]) -> dict:
    """p50, p99 and max (ms) and the count of frame arrival -> sent latencies (ns)."""
    if not len(latencies_ns):
        return {"p50": None, "p99": None, "max": None, "n": 0}
    ms = np.asarray(latencies_ns, dtype=np.float64) / 1e6
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "n": int(ms.size)}


def _metadata(robot, policy, config: LiveConfig, extra: dict[str, str] | None) -> dict[str, str]:
    """The recording's ``"live"`` metadata record: the robot, the model and its frame rate, the limits (and the
    whole safety filter's settings as JSON, ``safety``), the settings, ``extra``."""
    import json

    return {"robot": robot.name, "model": str(getattr(policy.model, "name", "?")),
            "rate_hz": repr(float(getattr(policy.model, "rate_hz", policy.config.rate_hz))),
            "max_linear_m_s": repr(policy.config.max_linear), "max_angular_rad_s": repr(policy.config.max_angular),
            "safety": json.dumps(policy.config.to_dict(), sort_keys=True),
            "world_yaw_deg": repr(config.world_yaw_deg), "stall_timeout_s": repr(config.stall_timeout_s),
            **(extra or {})}


def run_live(out: str | Path, rig, policy, robot, config: LiveConfig, *,
             status: Callable[[LiveStatus], None] | None = None, on_fault: Callable[[Fault], None] | None = None,
             stop: threading.Event | None = None, views: Sequence = (), keep_steps: bool = False,
             metadata: dict[str, str] | None = None, tap=None) -> LiveSummary:
    """Run one session into the new MCAP file ``out`` (see the module docstring).

    ``rig``: what :func:`collect.open_rig` returns (calibration, box model, two unopened sources,
    detector); ``policy``: an :class:`cchp.policy.OnlinePolicy`; ``robot``: an open
    :class:`cchp.live.backends.RobotBackend`. ``status`` gets a :class:`LiveStatus` about every
    ``config.status_interval_s``; ``on_fault`` the first fault, once; setting ``stop`` ends the session.
    The recording's ``"live"`` metadata record holds ``metadata`` (strings), the robot and the settings.
    """
    from collect import RecorderConfig, record

    stop = stop or threading.Event()
    link = RobotLink(robot, config.stall_timeout_s,
                     ending=lambda: stop.is_set() or any(s.end_reason in SOURCE_ENDS for s in rig.sources))
    rec_cfg = RecorderConfig(config.user_id, config.handler_id, max_seconds=config.max_seconds,
                             status_interval_s=config.status_interval_s, synthetic=config.synthetic)
    with Watchdog(link, config.stall_timeout_s, config.start_timeout_s) as dog:
        loop = LiveLoop(policy, link, config.world_to_base, stop, dog, on_fault, views,
                        camera_rate=lambda: min(s.fps for s in rig.sources), keep_steps=keep_steps,
                        metadata=_metadata(robot, policy, config, metadata), max_seconds=config.max_seconds)

        def tick(rec_status) -> None:
            loop.take_up_fault()
            if status is not None:
                status(live_status(rec_status, loop, config.max_seconds, robot.name))

        try:
            rec = record(out, rig.sources, rig.calibration, rig.box_model, rig.detector, None, rec_cfg,
                         status=tick, stop=stop, on_pair=loop, tap=tap)
            if rec.stop_reason.startswith("camera ") and link.fault is None:  # a camera stopped delivering
                link.stop(Fault("camera_stalled", rec.stop_reason, dog.last_t_ns, time.monotonic_ns()))
        finally:
            link.finish()
    loop.take_up_fault()  # a fault of the last moments: told, though the file is finished
    fault = link.fault
    return LiveSummary(rec.path, fault.reason if fault else rec.stop_reason, fault, loop.pairs, len(loop.latencies_ns),
                       rec.duration_s, latency_figures(loop.latencies_ns), loop.n_hand / max(loop.pairs, 1),
                       loop.n_box / max(loop.pairs, 1), robot.name, asdict(rec), loop)
