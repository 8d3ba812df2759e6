"""`cchp collect box | board | calibrate | record`: the capture commands (heavy imports inside the handlers).

``box`` lives in :mod:`collect.cli_box`, ``board`` in :mod:`collect.cli_board`, ``calibrate`` in
:mod:`collect.cli_calibrate`; this module registers them and holds ``record``.
"""

from __future__ import annotations

import argparse
import sys

from cchp.core.commands import CommandTree, add_out
from cchp.core.errors import UsageError
from collect.cli_board import add_board_command
from collect.cli_box import add_box_command
from collect.cli_calibrate import add_calibrate_command


def _detector(spec: str, calib, live: bool):
    from collect.detectors import NoHandDetector, OpenPoseJsonDetector

    if spec == "none":
        return NoHandDetector()
    kind, _, rest = spec.partition(":")
    if kind == "openpose":
        dirs = rest.split(",")
        if len(dirs) != 2 or not all(dirs):
            raise UsageError("--detector openpose:DIR0,DIR1 (one OpenPose --write_json folder per camera)")
        names = [c.name for c in calib.cameras[:2]]
        return OpenPoseJsonDetector(dict(zip(names, dirs)), live=live)
    raise UsageError(f"unknown --detector {spec!r}: use 'openpose:DIR0,DIR1' or 'none'")


def _status_printer():
    from cchp.core.console import log

    tty = sys.stderr.isatty()
    state = {"n": 0}

    def show(st) -> None:
        state["n"] += 1
        if tty:
            sys.stderr.write("\r" + st.line()[:160].ljust(160))
            sys.stderr.flush()
        elif state["n"] % 10 == 1:
            log(st.line())
    return show


def _record(args: argparse.Namespace) -> int:
    import signal
    import threading
    from dataclasses import asdict

    from cchp.core.console import emit, log
    from collect.box import BoxModel, default_box
    from collect.cameras import open_source
    from collect.geometry import Calibration
    from collect.protocol import Protocol, default_protocol
    from collect.recorder import RecorderConfig, record

    calib = Calibration.load(args.calibration)
    if len(calib.cameras) < 2:
        raise UsageError(f"{args.calibration} holds {len(calib.cameras)} camera(s); recording needs two")
    model = BoxModel.load(args.box) if args.box else default_box()
    protocol = None if args.protocol == "none" else (default_protocol(args.seed) if args.protocol == "default"
                                                     else Protocol.load(args.protocol))
    names = [c.name for c in calib.cameras[:2]]
    import time

    t0_ns = time.time_ns()  # one time base for file sources, so pairing never depends on opening order/speed
    sources = tuple(open_source(s, n, start_ns=t0_ns, realtime=args.realtime)
                    for s, n in zip((args.cam0, args.cam1), names))
    for s, c in zip(sources, calib.cameras[:2]):
        s.serial = s.serial or c.serial
    detector = _detector(args.detector, calib, live=any(s.live for s in sources) or args.realtime)
    cfg = RecorderConfig(args.user, args.handler, save_images=args.save_images, jpeg_quality=args.jpeg_quality,
                         max_seconds=args.max_seconds)
    stop = threading.Event()

    def on_signal(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log("\nstopping: finishing the recording (Ctrl-C again to abort at once)")

    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    try:
        if args.cue_display and protocol is not None:
            from collect.cue_display import CueDisplay

            with CueDisplay(protocol, args.host, args.port) as display:
                log(f"cue display: {display.url}")
                summary = record(args.out, sources, calib, model, detector, protocol, cfg,
                                 status=_status_printer(), cue_sink=display.on_event, stop=stop,
                                 clock=display.update)
        else:
            summary = record(args.out, sources, calib, model, detector, protocol, cfg, status=_status_printer(),
                             stop=stop)
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    emit(asdict(summary), args.json, _record_summary)
    return 0


def _record_summary(r: dict) -> str:
    """The recorder's summary; a box model that does not fit the markers seen gets its own line."""
    health = ", ".join(f"{k} {v}" for k, v in sorted(r["health"].items())) or "clean"
    head = (f"wrote {r['path']}: {r['pairs']} frame pairs, {r['duration_s']:.1f} s, stopped: {r['stop_reason']}; "
            f"box tracked {100 * r['box_valid_fraction']:.0f}%, hand seen {100 * r['hand_seen_fraction']:.0f}%, "
            f"health {health}")
    fit = r.get("box_fit") or {}
    return head if fit.get("fits") is not False else f"{head}\nwarning: {fit['verdict']}"


def _add_record(tree: CommandTree) -> None:
    p = tree.command("record", _record, group="collect",
                     help="record a session: two cameras -> box track + 3D hand + cues -> one MCAP file",
                     example="cchp collect record --cam0 0 --cam1 1 --calibration calib.json --user U01 "
                             "--handler H01 --detector openpose:op/cam0,op/cam1 --cue-display -o U01.mcap\n"
                             "cchp collect record --cam0 c0.avi --cam1 c1.avi --calibration calib.json "
                             "--user U01 --handler H01 -o rec.mcap --json")
    p.add_argument("--cam0", required=True, help="device index, realsense[:SERIAL], video file or image folder")
    p.add_argument("--cam1", required=True, help="the second camera, same forms")
    p.add_argument("--calibration", required=True, help="calibration JSON from `cchp collect calibrate`")
    p.add_argument("--box", help="box model JSON (default: the 12 cm cube, DICT_4X4_50 ids 0-5)")
    p.add_argument("--detector", default="none", help="'openpose:DIR0,DIR1' (OpenPose JSON folders) or 'none'")
    p.add_argument("--protocol", default="default",
                   help="protocol JSON, 'default' (the paper's 72 clips) or 'none' (no cues)")
    p.add_argument("--seed", type=int, default=0, help="seed of the default protocol's order")
    p.add_argument("--user", required=True, help="user id (metadata)")
    p.add_argument("--handler", required=True, help="handler id (metadata)")
    add_out(p, "MCAP file to create (never overwritten)")
    p.add_argument("--save-images", action="store_true", help="also store JPEG frames (foxglove.CompressedImage)")
    p.add_argument("--jpeg-quality", type=int, default=85, help="JPEG quality 1-100 (default 85)")
    p.add_argument("--max-seconds", type=float, help="stop after this much capture time")
    p.add_argument("--realtime", action="store_true", help="replay video files at their frame rate")
    p.add_argument("--cue-display", action="store_true", help="serve the cue display web page")
    p.add_argument("--host", default="127.0.0.1", help="cue display address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8090, help="cue display port (default 8090)")


def register(tree: CommandTree) -> None:
    add_box_command(tree)
    add_board_command(tree)
    add_calibrate_command(tree)
    _add_record(tree)
