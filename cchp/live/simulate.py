"""``cchp live --simulate``: the live loop without cameras, in front of a simulated user.

The rig is the one of ``cchp context new-user --live --simulate`` (:func:`collect.simulated_rig`): two
simulated cameras delivering frames in real time (read by their own threads, as cameras and file sources
in ``--realtime`` mode are), a simulated user whose hand each camera sees through the camera sensing model
of ``cchp datasets synth`` (pixel noise, missed keypoints, whole-hand misses, dropped frames, capture
jitter). What the user performs: the 32 cues of the default new-user protocol
(:func:`quality.new_user_protocol`, the protocol a new-user sitting cues), one after the other, each a
box twist the user means (a 1 s countdown, 5 s of the motion, the box brought back during 1.5 s of rest),
told to the user as the capture clock passes each cue event (there is no cue page: the detector tells it,
:class:`CuedDetector`). After the last cue's rest and one more second the cameras end, as a replayed file
ends (about 243 s of capture time at real time); ``--max-seconds`` ends it earlier.

Two things differ from a camera run, both said in docs/live.md: the box is not simulated (blank frames:
box tracking 0 %), and the sensing model's occlusion episodes (0.02 per second per camera, 0.3-1.5 s
long) are off unless asked for (``occlusions=True``): each one hides the hand for longer than the
policy's brake time, a ``hand_lost`` fault that would end a simulated run within a minute or so.

The context: unless one is given, the simulated user's own one, made as ``cchp context new-user
--simulate`` makes it (:func:`simulated_context`: the same user, the same protocol, vetted, redone).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from collect import HandDetector

#: s of capture time before the first cue and after the last one's rest (as the recorder's defaults)
LEAD_IN_S = 1.0
TAIL_S = 1.0
#: the simulated user's id when ``--user`` is not given (as ``cchp context new-user --simulate``)
DEFAULT_USER = "NEW01"
#: the fastest simulated clock against real time (as ``cchp context new-user --live --speed``)
MAX_SPEED = 20.0


def user_spec(seed: int = 0, family: str | None = None, inconsistent: bool = False, user_id: str = DEFAULT_USER):
    """The simulated user of ``--sim-seed``/``--sim-family``/``--sim-inconsistent``, drawn as ``cchp context
    new-user --simulate`` draws it (so a context made there with the same options is this user's)."""
    from collect import sample_users

    spec = sample_users(1, seed=seed, n_inconsistent=1 if inconsistent else 0)[0]
    return replace(spec, id=user_id, family=family or spec.family)


def protocol():
    """What the simulated user performs: the default new-user protocol (32 cues, 240 s)."""
    from quality import new_user_protocol

    return new_user_protocol()


def context_dir(out: str | Path) -> Path:
    """Where the simulated user's own context goes for the recording ``out``: ``OUT-context/`` beside it
    (``live/sim.mcap`` -> ``live/sim-context``)."""
    out = Path(out)
    return out.with_name(f"{out.stem}-context")


def simulated_context(spec, out: str | Path, seed: int = 0, proto=None) -> Path:
    """Write the context data set of the simulated user ``spec`` to ``out`` as ``cchp context new-user
    --simulate`` does (every cue of ``proto`` performed offline through the sensing model, vetted, clips to
    redo redone); returns ``out``."""
    from quality import ContextConfig, SimulatedSource, run_new_user

    run_new_user(SimulatedSource(spec, seed=seed), proto or protocol(), out, ContextConfig())
    return Path(out)


class CuedDetector(HandDetector):
    """The simulated rig's hand detector, which also tells the user each cue event of ``schedule`` (a
    :class:`collect.CueScheduler` of the user's protocol) once the capture clock passes it: the schedule
    starts at the first frame's capture time, and a frame's detection comes after the cues due by then."""

    def __init__(self, detector, user, schedule) -> None:
        self.detector, self.user, self.schedule = detector, user, schedule
        self.name = detector.name

    def detect(self, cam, index, t_ns, image=None):
        self.schedule.start(t_ns)
        for ev in self.schedule.due(t_ns):
            self.user.on_cue(ev)
        return self.detector.detect(cam, index, t_ns, image)

    def close(self) -> None:
        self.detector.close()


def live_rig(spec, speed: float = 1.0, seed: int = 0, occlusions: bool = False, proto=None):
    """The simulated rig (:func:`collect.simulated_rig`, 30 fps, ``speed`` times real time) with ``spec``
    performing ``proto`` (default :func:`protocol`) by itself; its cameras end ``TAIL_S`` after the last
    cue's rest. ``occlusions``: keep the sensing model's occlusion episodes (see the module docstring)."""
    from collect import CueScheduler, SensingSpec, simulated_rig

    proto = proto or protocol()
    sensing = SensingSpec() if occlusions else replace(SensingSpec(), occlusion_rate_hz=0.0)
    rig = simulated_rig(spec, proto, speed=speed, seed=seed, sensing=sensing)
    frames = int(round((LEAD_IN_S + proto.total_s + TAIL_S) * sensing.fps))
    for src in rig.sources:
        src.max_frames = frames
    rig.detector = CuedDetector(rig.detector, rig.user, CueScheduler(proto, LEAD_IN_S))
    return rig
