"""The live loop's step, once per frame pair (the recorder's ``on_pair``): hand -> policy (with its
safety filter) -> robot, stamped and recorded, faults detected.

Per pair (``collect.PairResult``: capture time, arrival time, (21, 3) hand in metres, world frame):

1. the online policy steps on the hand (:class:`cchp.policy.OnlinePolicy`: the model behind the safety
   filter; a missing hand brakes, a hand lost past the brake time stops);
2. the safe twist (world frame) is turned into ``base_link`` (the base is turned ``world_yaw`` about z
   against the calibration's world) and sent through the :class:`cchp.live.link.RobotLink`, with the
   datagram flags; ``time.monotonic_ns()`` right after the send is the step's sent time, and
   sent - arrival its latency;
3. the twist (both frames), the step (status, flags, latency) and the robot's state are written into the
   recording, then the views are updated.

Until the hand is first seen the loop sends zero twists flagged ``hand_lost`` (waiting, not a fault).
Faults (:mod:`cchp.live.faults`): the hand lost again past the brake time, the policy raising or refusing
its input; the link adds a stalled camera and a failing robot, the watchdog a camera that stopped. On the
first one the link sends the stop, and :meth:`LiveLoop.take_up_fault` writes it to ``/health`` and ends
the recording.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from cchp.live.faults import FAULTS, Fault
from cchp.live.link import RobotLink
from cchp.live.messages import STEP, TWIST, TWIST_BASE, step_message, twist_message

ZERO = np.zeros(6)
#: a speed this close to its limit counts as limited by the safety filter
_AT_LIMIT = 1.0 - 1e-6


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One step: capture time (ns, Unix epoch); ``time.monotonic_ns`` of the pair's later frame arriving, of
    the loop being called (the recorder's share of the latency ends there) and right after the send (None
    when nothing was sent); the policy's status, the flags sent and the twist (6,) world frame."""

    t_ns: int
    arrival_ns: int
    entry_ns: int
    sent_ns: int | None
    status: str
    flags: frozenset[str]
    twist: np.ndarray


class LiveLoop:
    """The ``on_pair`` consumer of :func:`collect.record` (see the module docstring).

    ``world_to_base`` (3, 3) rotation; ``stop``: set to end the recording on a fault; ``on_fault(fault)``
    is told once; ``views``: ``view(pair, twist_world (6,), status)`` after each step; ``camera_rate``:
    the cameras' frame rate (Hz), checked against the model's at the first pair; ``keep_steps``: keep a
    :class:`StepRecord` per step in ``steps`` (tests, the bench); ``metadata``: the recording's ``"live"``
    metadata record (the model, the robot, the limits), written at the first pair; ``max_seconds``: the
    pair this much capture time after the first is the last (the robot is stopped right after its twist).
    """

    def __init__(self, policy, link: RobotLink, world_to_base: np.ndarray, stop: threading.Event,
                 watchdog=None, on_fault: Callable[[Fault], None] | None = None, views: Sequence = (),
                 camera_rate: Callable[[], float] | None = None, keep_steps: bool = False,
                 metadata: dict[str, str] | None = None, max_seconds: float | None = None) -> None:
        self.policy, self.link, self.R = policy, link, np.asarray(world_to_base, dtype=np.float64)
        self.stop, self.watchdog, self.on_fault, self.views = stop, watchdog, on_fault, list(views)
        self.camera_rate, self.keep_steps, self.metadata = camera_rate, keep_steps, dict(metadata or {})
        self.max_ns = None if max_seconds is None else int(max_seconds * 1e9)
        self.first_t_ns: int | None = None
        lim = policy.config
        self._lin, self._ang = lim.max_linear * _AT_LIMIT, lim.max_angular * _AT_LIMIT
        self.writer = None
        self.steps: list[StepRecord] = []
        self.latencies_ns: list[int] = []
        self.recent: deque = deque(maxlen=30)  # (box valid, hand seen, latency ns | None) of the last second
        self.pairs = self.n_box = self.n_hand = self.seq = 0
        self.hand_seen_once = False
        self.status, self.twist = "ready", ZERO
        self.fault_taken_up = False

    # -- the step ---------------------------------------------------------------------------------
    def __call__(self, pair, writer) -> None:
        entry_ns = time.monotonic_ns()
        if self.writer is None:
            self._check_rate()
            writer.add_metadata("live", self.metadata)
            self.first_t_ns = pair.t_ns
        self.writer = writer
        if self.watchdog is not None:
            self.watchdog.last_t_ns = pair.t_ns
        self.pairs += 1
        seen = bool(np.any(pair.conf > 0))
        self.n_box += bool(pair.box.valid)
        self.n_hand += seen
        latency = self._step(pair, writer, entry_ns) if self.link.fault is None else None
        self.recent.append((bool(pair.box.valid), seen, latency))
        if self.max_ns is not None and pair.t_ns - self.first_t_ns >= self.max_ns:
            self.link.finish()  # the recorder ends after this pair: stop now, not after the file is finished
        self.take_up_fault()

    def _step(self, pair, writer, entry_ns: int) -> int | None:
        twist, status, fault = self._policy(pair)
        flags = self._flags(status, twist)
        base = np.concatenate([self.R @ twist[:3], self.R @ twist[3:]])
        if fault is None:
            sent = self.link.send(base, pair.t_ns, flags)
        else:
            sent = self.link.stop(fault)
        if self.link.fault is not None:  # this step stopped the robot (or a fault elsewhere came first)
            twist, base, flags = ZERO, ZERO, self.link.fault.flags
        elif sent is None:  # the session ended (the link is finished): the robot is stopped
            twist, base, flags = ZERO, ZERO, frozenset({"stop"})
        latency = None if sent is None else sent - pair.arrival_ns
        self.status, self.twist = status, twist
        self._record(writer, pair.t_ns, twist, base, status, flags, latency)
        if latency is not None:  # a twist was sent
            self.latencies_ns.append(latency)
        if self.keep_steps:
            self.steps.append(StepRecord(pair.t_ns, pair.arrival_ns, entry_ns, sent, status, frozenset(flags), twist))
        for view in self.views:
            view(pair, twist, status)
        return latency

    def _record(self, writer, t_ns: int, twist, base, status: str, flags, latency: int | None) -> None:
        """The step's messages (and, when a twist was sent, the robot's state) into the recording."""
        now, seq = time.time_ns(), self.seq
        self.seq += 1
        writer.write(TWIST, "cchp.Twist", twist_message(t_ns, twist, "world"), t_ns, now)
        writer.write(TWIST_BASE, "cchp.Twist", twist_message(t_ns, base, "base_link"), t_ns, now)
        writer.write(STEP, "cchp.LiveStep", step_message(t_ns, seq, status, flags, latency), t_ns, now)
        if latency is not None:
            for topic, schema, msg in self.link.robot.state_messages(t_ns):
                writer.write(topic, schema, msg, t_ns, now)

    def _policy(self, pair) -> tuple[np.ndarray, str, Fault | None]:
        """(safe twist (6,) world, policy status, the fault this step found or None)."""
        try:
            twist = np.asarray(self.policy.step(pair.xyz, t_s=pair.t_ns * 1e-9), dtype=np.float64).reshape(6)
        except Exception as e:  # any failure of the policy is a fault: stop, never guess a twist
            return ZERO, "raised", self._fault("policy_error", f"the policy raised {type(e).__name__}: {e}", pair)
        status = self.policy.status
        if not all(map(math.isfinite, twist.tolist())):  # the safety filter forbids it: a bug if ever seen
            return ZERO, status, self._fault("policy_error", "the policy returned a non-finite twist", pair)
        if status == "ok":
            self.hand_seen_once = True
        elif status == "hand-lost" and self.hand_seen_once:
            return ZERO, status, self._fault("hand_lost", f"no hand for more than the brake time "
                                                          f"({self.policy.config.hand_timeout_s:g} s)", pair)
        elif status == "malformed":
            return ZERO, status, self._fault("policy_error", "the policy refused the hand keypoints (non-finite, "
                                                             "too far from the world origin, or out of order)", pair)
        elif status == "model-error":
            return ZERO, status, self._fault("policy_error", "the model failed on a frame", pair)
        return twist, status, None

    def _flags(self, status: str, twist: np.ndarray) -> frozenset[str]:
        """The datagram flags of a step (docs/robot-link.md)."""
        if not self.hand_seen_once:
            return frozenset({"hand_lost"})
        if status == "hand-missing":
            return frozenset({"braking"})
        v, w = twist[:3], twist[3:]
        limited = float(v @ v) >= self._lin ** 2 or float(w @ w) >= self._ang ** 2
        return frozenset({"limited"}) if limited else frozenset()

    @staticmethod
    def _fault(kind: str, reason: str, pair) -> Fault:
        return Fault(kind, reason, int(pair.t_ns), time.monotonic_ns())

    def _check_rate(self) -> None:
        """The cameras must run at the model's rate (its features and history are per frame)."""
        if self.camera_rate is None:
            return
        cam, model = float(self.camera_rate()), float(self.policy.model.rate_hz)
        if abs(cam - model) > 0.05 * model:
            raise DataError(f"the cameras deliver {cam:g} frames/s but the model was trained at {model:g} Hz: "
                            f"run the cameras at {model:g} fps")

    # -- faults -----------------------------------------------------------------------------------
    def take_up_fault(self) -> None:
        """On the first fault (any thread's): write it to ``/health``, tell ``on_fault``, end the recording.
        Runs on the recording's thread (each pair, each status tick)."""
        fault = self.link.fault
        if fault is None or self.fault_taken_up:
            return
        self.fault_taken_up = True
        if self.watchdog is not None:
            self.watchdog.acknowledge()
        if self.writer is not None:
            from collect import RecordingError, health_message, topics

            t = fault.t_ns or 0
            try:
                self.writer.write(topics.HEALTH, "cchp.Health",
                                  health_message(t, "live", FAULTS[fault.kind].health_kind, 1,
                                                 f"{fault.kind}: {fault.reason}"[:200]), t, time.time_ns())
            except RecordingError:  # the recorder's last status call comes after its file is finished
                pass
        if self.on_fault is not None:
            self.on_fault(fault)
        self.stop.set()

    # -- figures ----------------------------------------------------------------------------------
    def recent_figures(self) -> dict:
        """Over the last second of pairs: box and hand tracking rates (0..1), latency p50 and max (ms)."""
        rows = list(self.recent)
        lat = [r[2] / 1e6 for r in rows if r[2] is not None]
        n = max(len(rows), 1)
        return {"box_rate": sum(r[0] for r in rows) / n, "hand_rate": sum(r[1] for r in rows) / n,
                "latency_ms_p50": float(np.median(lat)) if lat else None,
                "latency_ms_max": max(lat) if lat else None}
