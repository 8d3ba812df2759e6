"""The camera rig options shared by every live command (``collect record``, ``context new-user --live``,
``live``): two sources, the calibration, the box model and the hand detector; plus the terminal status
line and the Ctrl-C handling they share. Heavy imports happen inside the functions.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from cchp.core.errors import DataError, UsageError

if TYPE_CHECKING:
    from collect.box_model import BoxModel
    from collect.detectors.base import HandDetector
    from collect.geometry import Calibration


def add_rig_options(p: argparse.ArgumentParser | argparse._ArgumentGroup, cameras_required: bool = True) -> None:
    """--cam0/--cam1, --calibration, --box, --detector and --realtime (the forms of ``cchp collect record``)."""
    p.add_argument("--cam0", required=cameras_required,
                   help="device index, realsense[:SERIAL], video file or image folder")
    p.add_argument("--cam1", required=cameras_required, help="the second camera, same forms")
    p.add_argument("--calibration", required=cameras_required, help="calibration JSON from `cchp collect calibrate`")
    p.add_argument("--box", help="box model JSON (default: the 12 cm cube, DICT_4X4_50 ids 0-5)")
    add_detector_options(p)
    p.add_argument("--realtime", action="store_true", help="replay video files at their frame rate")


DETECTOR_FORMS = "'mediapipe[:lite|full]' (built in), 'openpose:DIR0,DIR1' (OpenPose JSON folders) or 'none'"


def add_detector_options(p: argparse.ArgumentParser | argparse._ArgumentGroup, default: str = "none") -> None:
    """--detector and --hand (the hand detector every command that names one takes)."""
    p.add_argument("--detector", default=default, help=f"{DETECTOR_FORMS} (default {default})")
    p.add_argument("--hand", choices=("right", "left"), default="right",
                   help="the commanding hand a detector that sees both reports (default right, the protocol's)")
    p.add_argument("--max-hands", type=int, choices=(1, 2, 3, 4), default=1,
                   help="hands the built-in detector tracks (default 1: the commanding hand, and a frame in which "
                        "it tracks the other one is searched for both; 2: both hands all the time, about 3x the CPU)")


@dataclass
class Rig:
    """What the rig options open: the calibration, the box model, two (unopened) sources and the detector."""

    calibration: Calibration
    box_model: BoxModel
    sources: tuple
    detector: HandDetector


def check_detector_spec(spec: str) -> str:
    """The kind of a --detector value ('none', 'mediapipe', 'openpose'); UsageError for any other form."""
    kind, _, rest = spec.partition(":")
    if spec == "none":
        return "none"
    if kind == "mediapipe":
        if rest not in ("", "lite", "full"):
            raise UsageError(f"unknown --detector {spec!r}: use 'mediapipe', 'mediapipe:lite' or 'mediapipe:full'")
        return kind
    if kind == "openpose":
        dirs = rest.split(",")
        if len(dirs) != 2 or not all(dirs):
            raise UsageError("--detector openpose:DIR0,DIR1 (one OpenPose --write_json folder per camera)")
        return kind
    raise UsageError(f"unknown --detector {spec!r}: use {DETECTOR_FORMS}")


def detector_from_spec(spec: str, calib, live: bool, hand: str = "right", pool: bool = False,
                       max_hands: int = 1):
    """'none', 'mediapipe[:lite|full]' (the built-in detector, :mod:`collect.detectors.mediapipe`) or
    'openpose:DIR0,DIR1' (one OpenPose --write_json folder per calibrated camera). ``pool``: the built-in
    detector runs in a process per calibrated camera (:class:`collect.detectors.pool.DetectorPool`)."""
    from collect.detectors import NoHandDetector, OpenPoseJsonDetector

    kind, rest = check_detector_spec(spec), spec.partition(":")[2]
    if kind == "none":
        return NoHandDetector()
    if kind == "mediapipe":
        from collect.detectors.mediapipe import MediaPipeDetector

        try:
            if pool:
                from collect.detectors.pool import DetectorPool

                MediaPipeDetector(rest or "lite", hand=hand).close()  # a missing package or model: told here
                return DetectorPool(spec, [c.name for c in calib.cameras[:2]], hand=hand, num_hands=max_hands)
            return MediaPipeDetector(rest or "lite", hand=hand, num_hands=max_hands)
        except DataError as e:  # the package or its models missing, a bad --hand: the options' fault
            raise UsageError(f"--detector {spec}: {e}") from e
    names = [c.name for c in calib.cameras[:2]]
    return OpenPoseJsonDetector(dict(zip(names, rest.split(","))), live=live)


def open_rig(args: argparse.Namespace) -> Rig:
    """The :class:`Rig` the options name; file sources share one time base (pairing never depends on the
    order or speed of opening)."""
    from collect.box import BoxModel, default_box
    from collect.cameras import open_source
    from collect.geometry import Calibration

    check_detector_spec(args.detector)  # a mistyped --detector is told before any file or camera is opened
    calib = Calibration.load(args.calibration)
    if len(calib.cameras) < 2:
        raise UsageError(f"{args.calibration} holds {len(calib.cameras)} camera(s); recording needs two")
    model = BoxModel.load(args.box) if args.box else default_box()
    names = [c.name for c in calib.cameras[:2]]
    t0_ns = time.time_ns()
    sources = tuple(open_source(s, n, start_ns=t0_ns, realtime=args.realtime)
                    for s, n in zip((args.cam0, args.cam1), names))
    for s, c in zip(sources, calib.cameras[:2]):
        s.serial = s.serial or c.serial
    detector = detector_from_spec(args.detector, calib, live=any(s.live for s in sources) or args.realtime,
                                  hand=getattr(args, "hand", "right"), pool=True,
                                  max_hands=getattr(args, "max_hands", 1))
    return Rig(calib, model, sources, detector)


def status_printer(line: Callable[[Any], str] = lambda st: st.line(),
                   json_events: bool = False) -> Callable[[object], None]:
    """A status callback: one rewritten line on a terminal, every tenth status as a log line otherwise.

    With ``json_events`` (a command's ``--json``) it also prints JSON Lines on stdout
    (:func:`cchp.core.console.json_event`): a ``"status"`` event per call (the status dataclass's fields)
    and, before it, a ``"health"`` event for each key of the status's ``health`` totals (``source.kind``)
    the first time it appears (fields ``key``, ``source``, ``kind``, ``count`` so far).
    """
    from cchp.core.console import json_event, log

    tty = sys.stderr.isatty()
    state = {"n": 0}
    health_seen: set[str] = set()

    def show(st) -> None:
        state["n"] += 1
        if tty:
            sys.stderr.write("\r" + line(st)[:160].ljust(160))
            sys.stderr.flush()
        elif state["n"] % 10 == 1:
            log(line(st))
        if json_events:
            for key, count in sorted((getattr(st, "health", None) or {}).items()):
                if key not in health_seen:
                    health_seen.add(key)
                    source, _, kind = key.rpartition(".")
                    json_event("health", {"key": key, "source": source, "kind": kind, "count": count})
            as_dict = dataclasses.is_dataclass(st) and not isinstance(st, type)
            json_event("status", dataclasses.asdict(st) if as_dict else vars(st))
    return show


@contextlib.contextmanager
def stop_on_signals(what: str = "the recording") -> Iterator[threading.Event]:
    """An event set by the first Ctrl-C or SIGTERM (the command finishes cleanly); a second Ctrl-C aborts."""
    from cchp.core.console import log

    stop = threading.Event()

    def on_signal(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log(f"\nstopping: finishing {what} (Ctrl-C again to abort at once)")

    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
        if sys.stderr.isatty():
            sys.stderr.write("\n")
