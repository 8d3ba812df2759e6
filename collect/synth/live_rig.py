"""A simulated live rig: a simulated user who performs the cues as they are shown, seen by two cameras in
real time.

For trying a live command without cameras (``cchp context new-user --live --simulate``) and for testing it
end to end. The parts stand in for the real ones, so the recorder's path (reader threads, pairing,
triangulation, one MCAP) is the path taken with cameras:

- :class:`SimulatedCamera`: a frame source marked ``realtime`` (read by its own thread, frames dropped when
  the recorder falls behind) that delivers a blank frame of the calibrated size every ``1 / (fps * speed)``
  s of wall time, with the capture jitter and the dropped frames of the sensing model. Capture times run on
  the nominal clock ``start_ns + k / fps`` (+ jitter): with ``speed`` above 1 the session runs that many
  times faster than real time (the recorder's cues follow the capture clock).
- :class:`LiveUser`: a :class:`~collect.synth.users.SimulatedUser` told each cue event (the recorder's
  ``cue_sink``). At a cue's countdown it plans its performance of that cue (whichever it is, a redo
  included) as the synthetic sessions do: the cue's minimum-jerk twist, the box brought back during the
  rest (:func:`collect.synth.motions.session_timeline`), one clip variant; between cues it stands at rest.
- :class:`SimulatedHandDetector`: the hand detector: the user's hand at a frame's capture time seen by that
  camera through the sensing model (:func:`collect.synth.sensing.sense_hand`: pixel noise, missed
  keypoints, whole-hand misses, occlusion episodes), as ``cchp datasets synth`` sees it.

The box is not simulated: frames are blank, no marker is seen (box tracking 0 %), so clip labels come from
the cue twist. Times: int ns on the capture clock; keypoints m, world frame (:func:`default_rig`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Collection
from dataclasses import dataclass, replace

import numpy as np

from cchp.core.errors import DataError
from collect.cameras import FrameSource
from collect.cue_display import ScheduledCue
from collect.detectors.base import HandDetector, Keypoints2D
from collect.geometry import Calibration
from collect.protocol import CueSpec, Protocol
from collect.synth.motions import session_timeline
from collect.synth.rig import default_rig
from collect.synth.sensing import SensingSpec, sense_hand
from collect.synth.users import SimulatedUser, UserSpec, Variant


class _Mirrored(SimulatedUser):
    """The same user performing a clip the other way round: their own mapping with every axis reversed (an
    improvised clip: the synthetic users improvise with random signed axis permutations, this is one)."""

    def draw_variant(self, rng=None) -> Variant:
        v = super().draw_variant(rng)
        Mt, Mr = self._own
        return Variant(-Mt, -Mr, v.gains, v.lag_s, False, None if self._axes is None else -self._axes)



class SimulatedCamera(FrameSource):
    """Blank ``size`` frames at ``fps`` on the capture clock ``start_ns + k / fps`` (ns), paced at ``speed``
    times real time; frames drop with probability ``sensing.drop_prob`` and capture times jitter by
    ``sensing.jitter_ms`` (kept increasing). Ends (``end_reason`` "end of file") after ``max_frames``."""

    realtime = True

    def __init__(self, name: str, size: tuple[int, int], start_ns: int, fps: float = 30.0, speed: float = 1.0,
                 sensing: SensingSpec = SensingSpec(), seed: int = 0, max_frames: int | None = None) -> None:
        super().__init__(name, fps)
        if not speed > 0:
            raise DataError(f"simulated camera {name}: speed must be > 0, got {speed}")
        self.width, self.height = int(size[0]), int(size[1])
        self.start_ns, self.speed, self.sensing = int(start_ns), float(speed), sensing
        self.max_frames = max_frames
        self._rng = np.random.default_rng([seed, 41, sum(map(ord, name))])
        self._k, self._last_ns, self._t_open = 0, -1, 0.0
        self._image = np.zeros((self.height, self.width, 3), np.uint8)

    def _open(self) -> None:
        self._t_open = time.monotonic()

    def _read(self):
        while True:
            k = self._k
            if self.max_frames is not None and k >= self.max_frames:
                self.end_reason = "end of file"
                return None
            self._k += 1
            wait = self._t_open + k / (self.fps * self.speed) - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if self._rng.random() < self.sensing.drop_prob:
                continue  # the camera dropped this frame
            jitter = int(round(self._rng.normal(0.0, self.sensing.jitter_ms * 1e6)))
            t_ns = max(self.start_ns + int(round(k * 1e9 / self.fps)) + jitter, self._last_ns + 1)
            self._last_ns = t_ns
            return self._image, t_ns


@dataclass(frozen=True, eq=False)
class _Block:
    """A planned stretch of frames ``[k0, k0 + n)``: per camera ``uv`` (C, n, 21, 2) px and ``conf`` (C, n, 21)."""

    k0: int
    uv: np.ndarray
    conf: np.ndarray

    @property
    def k1(self) -> int:
        return self.k0 + self.uv.shape[1]


class LiveUser:
    """A simulated user performing each cue it is shown; what the two cameras of ``calibration`` see of it.

    ``start_ns``: the capture clock's frame 0 (shared with the cameras); ``protocol``: the amplitudes and
    countdown of the cues. ``improvise``: cue indices performed the other way round (the user's own mapping
    with every axis reversed: an inconsistent clip), whatever the user's consistency; other cues draw their
    variant as the synthetic users do (own mapping with probability ``spec.consistency``, else a random
    signed axis permutation). Redo cues have indices of their own, so a redo is performed afresh. Call
    :meth:`on_cue` with every cue event.
    """

    def __init__(self, spec: UserSpec, protocol: Protocol, calibration: Calibration, start_ns: int,
                 fps: float = 30.0, seed: int = 0, sensing: SensingSpec = SensingSpec(),
                 improvise: Collection[int] = ()) -> None:
        self.spec, self.protocol, self.calibration = spec, protocol, calibration
        self.start_ns, self.fps = int(start_ns), float(fps)
        self.sensing = replace(sensing, fps=self.fps)
        self.improvise = frozenset(int(i) for i in improvise)
        self._user = SimulatedUser(spec, seed=seed)
        self._improviser = _Mirrored(spec, seed=seed)
        self._rng = np.random.default_rng([seed, spec.seed, 43])
        self._names = [c.name for c in calibration.cameras]
        self._blocks: list[_Block] = []
        self._lock = threading.Lock()
        self.performed: list[tuple[int, str, bool]] = []  # (cue index, label, improvised) in cue order

    def frame_of(self, t_ns: int) -> int:
        """The frame index nearest capture time ``t_ns``."""
        return int(round((int(t_ns) - self.start_ns) * self.fps / 1e9))

    def on_cue(self, ev: ScheduledCue) -> None:
        """A cue event (the recorder's ``cue_sink``): at a countdown, plan that cue's performance."""
        if ev.event != "countdown":
            return
        k0 = max(self.frame_of(ev.t_ns), 0)
        bad = ev.cue.index in self.improvise
        block = self._perform(ev.cue, k0, (ev.t_ns - self.start_ns) / 1e9, self._improviser if bad else self._user)
        with self._lock:
            self._blocks = [b for b in self._blocks if b.k1 > k0 - 2 * int(self.fps)] + [block]
            self.performed.append((ev.cue.index, ev.cue.label, bad))

    def _perform(self, cue: CueSpec, k0: int, countdown_s: float, user: SimulatedUser) -> _Block:
        """The cue from its countdown (session time ``countdown_s``) to the end of its rest, frames from ``k0``."""
        one = Protocol("one", (cue,), self.protocol.lin_amplitude_m, self.protocol.ang_amplitude_rad,
                       countdown_s=self.protocol.countdown_s)
        tl = session_timeline(one, rate_hz=self.fps, lead_in_s=0.0, tail_s=0.0)
        t = (k0 + np.arange(tl.t.size)) / self.fps  # session time of each frame (s)
        intent = np.stack([np.interp(t - countdown_s, tl.t, tl.intent[:, j], left=0.0, right=0.0)
                           for j in range(6)], axis=1)
        hand = user.perform(t, intent, [(0, t.size)])
        return self._sense(k0, hand.keypoints, hand.R_hand)

    def _rest(self, k0: int) -> _Block:
        """One second at rest (the user's own mapping of a zero intent: tremor, drift) from frame ``k0``."""
        n = int(round(self.fps))
        t = (k0 + np.arange(n)) / self.fps
        hand = self._user.perform(t, np.zeros((n, 6)))
        return self._sense(k0, hand.keypoints, hand.R_hand)

    def _sense(self, k0: int, keypoints: np.ndarray, R_hand: np.ndarray) -> _Block:
        uv, conf = sense_hand(self.calibration.cameras, keypoints, R_hand, self.sensing, self._rng)
        return _Block(k0, uv, conf)

    def detections(self, cam: str, t_ns: int) -> Keypoints2D:
        """What camera ``cam`` detects of the hand at capture time ``t_ns``: (21, 2) px, (21,) confidences."""
        c = self._names.index(cam)
        k = self.frame_of(t_ns)
        if k < 0:
            return Keypoints2D.missing()
        with self._lock:
            block = next((b for b in reversed(self._blocks) if b.k0 <= k < b.k1), None)
            if block is None:
                block = self._rest(k)
                self._blocks.append(block)
        j = k - block.k0
        return Keypoints2D(block.uv[c, j], block.conf[c, j])


class SimulatedHandDetector(HandDetector):
    """The hand detector of the simulated rig: :meth:`LiveUser.detections` of the frame's camera and time."""

    name = "synthetic"

    def __init__(self, user: LiveUser) -> None:
        self.user = user

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        return self.user.detections(cam, t_ns)


@dataclass
class SimulatedRig:
    """What a live command needs from a rig (as :class:`collect.cli_rig.Rig`), plus the user to tell the cues."""

    calibration: Calibration
    box_model: object
    sources: tuple
    detector: HandDetector
    user: LiveUser


def simulated_rig(spec: UserSpec, protocol: Protocol, speed: float = 1.0, seed: int = 0,
                  improvise: Collection[int] = (), sensing: SensingSpec = SensingSpec(),
                  start_ns: int | None = None) -> SimulatedRig:
    """The synthetic data sets' rig (:func:`collect.synth.rig.default_rig`, 30 fps) with ``spec`` in front of
    it; ``speed``: the cameras' clock against real time (1 = real time)."""
    from collect.box import default_box

    calib = default_rig()
    t0 = time.time_ns() if start_ns is None else int(start_ns)
    fps = sensing.fps
    sources = tuple(SimulatedCamera(c.name, (c.width, c.height), t0, fps, speed, sensing, seed + i)
                    for i, c in enumerate(calib.cameras[:2]))
    for s, c in zip(sources, calib.cameras):
        s.serial = c.serial
    user = LiveUser(spec, protocol, calib, t0, fps, seed, sensing, improvise)
    return SimulatedRig(calib, default_box(), sources, SimulatedHandDetector(user), user)
