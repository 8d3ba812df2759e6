"""`cchp collect board | calibrate | record`: the capture commands (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import sys

from cchp.core.commands import CommandTree, add_out, resolve_out
from cchp.core.errors import UsageError


def _board_spec(args: argparse.Namespace):
    from collect.board import BoardSpec

    try:
        sx, sy = (int(v) for v in args.squares.lower().split("x"))
    except ValueError as e:
        raise UsageError(f"--squares must look like 7x5, got {args.squares!r}") from e
    return BoardSpec(sx, sy, args.square_mm / 1000, args.marker_mm / 1000, args.dictionary)


def _add_board_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--squares", default="7x5", help="squares across x down (default 7x5)")
    p.add_argument("--square-mm", type=float, default=40.0, help="printed square side, mm (default 40)")
    p.add_argument("--marker-mm", type=float, default=30.0, help="printed marker side, mm (default 30)")
    p.add_argument("--dictionary", default="DICT_5X5_100", help="ArUco dictionary (default DICT_5X5_100)")


def _board(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from cchp.core.console import emit
    from cchp.core.files import atomic_write_bytes
    from collect.board import write_printable

    spec = _board_spec(args)
    out = write_printable(spec, resolve_out(args), dpi=args.dpi)
    spec_path = Path(out).with_suffix(".json")
    atomic_write_bytes(spec_path, json.dumps({"format": "cchp.board", "version": 1, **spec.to_dict()}, indent=2).encode())
    w, h = spec.size_m
    emit({"image": str(out), "board": str(spec_path), "dpi": args.dpi, "width_mm": w * 1000, "height_mm": h * 1000},
         args.json, lambda r: f"wrote {r['image']} ({r['width_mm']:.0f} x {r['height_mm']:.0f} mm at {r['dpi']} dpi, "
                              f"print at 100% scale) and {r['board']}")
    return 0


def _load_board(path: str):

    from cchp.core.errors import DataError
    from collect.board import BoardSpec

    from cchp.core.files import read_json

    d = read_json(path, "board")
    if not isinstance(d, dict) or d.get("format") != "cchp.board":
        raise DataError(f"{path} is not a board file (write one with `cchp collect board`)")
    return BoardSpec.from_dict(d)


def _read_images(spec: str, name: str, every: int, limit: int) -> list:
    import cv2

    from cchp.core.console import progress
    from collect.cameras import DeviceSource, RealSenseSource, open_source

    src = open_source(spec, name, start_ns=0)
    if isinstance(src, (DeviceSource, RealSenseSource)):
        raise UsageError("calibrate reads image folders or video files; record the board views first")
    out = []
    with src:
        for i in progress(iter(src.read, None), f"reading {name}", unit="frame"):
            if i.index % every == 0:
                out.append(cv2.cvtColor(i.image, cv2.COLOR_BGR2GRAY))
            if len(out) >= limit:
                break
    return out


def _calibrate(args: argparse.Namespace) -> int:
    from cchp.core.console import emit
    from collect.calibrate import CalibrationConfig, calibrate_stereo

    spec = _load_board(args.board) if args.board else _board_spec(args)
    if args.every < 1:
        raise UsageError("--every must be >= 1")
    imgs0 = _read_images(args.cam0, "cam0", args.every, args.max_views)
    imgs1 = _read_images(args.cam1, "cam1", args.every, args.max_views)
    cfg = CalibrationConfig(max_rms_px=args.max_rms, max_epipolar_px=args.max_epipolar, world_index=args.world_index)
    cal = calibrate_stereo(imgs0, imgs1, spec, cfg, serials=(args.serial0, args.serial1))
    cal.save(args.out)
    m = cal.metrics
    emit({"output": args.out, **m}, args.json,
         lambda r: (f"wrote {r['output']}: RMS cam0 {m['rms_px']['cam0']:.3f} px, cam1 {m['rms_px']['cam1']:.3f} px, "
                    f"stereo {m['stereo_rms_px']:.3f} px, epipolar {m['epipolar_px']:.3f} px, "
                    f"baseline {m['baseline_m'] * 1000:.1f} mm; views used {m['views_used']}, "
                    f"rejected {m['views_rejected']}"))
    return 0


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
    emit(asdict(summary), args.json,
         lambda r: (f"wrote {r['path']}: {r['pairs']} frame pairs, {r['duration_s']:.1f} s, stopped: "
                    f"{r['stop_reason']}; box tracked {100 * r['box_valid_fraction']:.0f}%, hand seen "
                    f"{100 * r['hand_seen_fraction']:.0f}%, health {r['health'] or 'clean'}"))
    return 0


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


def _box(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2

    from cchp.core.console import emit
    from cchp.core.errors import DataError
    from collect.box import default_box, printable_faces

    model = default_box(args.side_mm / 1000, args.marker_mm / 1000)
    out = Path(resolve_out(args))
    if out.suffix.lower() != ".json":
        raise UsageError(f"the box model file must end in .json, got {out.name}")
    model.save(out)
    sheet = out.with_suffix(".png")
    if not cv2.imwrite(str(sheet), printable_faces(model, args.dpi)):
        raise DataError(f"cannot write {sheet}")
    emit({"model": str(out), "sheet": str(sheet), "side_mm": args.side_mm, "marker_mm": args.marker_mm},
         args.json, lambda r: f"wrote {r['model']} and the printable faces {r['sheet']} (print at 100% scale)")
    return 0


def register(tree: CommandTree) -> None:
    p = tree.command("box", _box, group="collect",
                     help="write a cube box model (one DICT_4X4_50 marker per face) and its printable faces",
                     example="cchp collect box -o box.json\ncchp collect box -o box.json --side-mm 100 --marker-mm 75")
    add_out(p, "box model file (.json); the printable sheet goes next to it (.png)", legacy_positional=True)
    p.add_argument("--side-mm", type=float, default=120.0, help="cube edge, mm (default 120)")
    p.add_argument("--marker-mm", type=float, default=90.0, help="printed marker side, mm (default 90)")
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default 300)")

    p = tree.command("board", _board, group="collect", help="write a printable ChArUco calibration board",
                     example="cchp collect board -o board.png\ncchp collect board -o board.png --squares 9x6 --square-mm 30")
    add_out(p, "image to write (.png or .tif); the board file goes next to it", legacy_positional=True)
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default 300)")
    _add_board_args(p)

    p = tree.command("calibrate", _calibrate, group="collect",
                     help="stereo calibration from ChArUco views (world frame = board on the table, view 0)",
                     example="cchp collect calibrate --cam0 views/cam0 --cam1 views/cam1 --board board.json "
                             "-o calib.json\ncchp collect calibrate --cam0 c0.mp4 --cam1 c1.mp4 --every 10 "
                             "-o calib.json --json")
    p.add_argument("--cam0", required=True, help="image folder or video of camera 0")
    p.add_argument("--cam1", required=True, help="image folder or video of camera 1 (same moments)")
    p.add_argument("--board", help="board file from `cchp collect board` (else the --squares ... options)")
    _add_board_args(p)
    add_out(p, "calibration JSON to write")
    p.add_argument("--every", type=int, default=1, help="use every N-th frame of a video (default 1)")
    p.add_argument("--max-views", type=int, default=200, help="at most this many views per camera")
    p.add_argument("--world-index", type=int, default=0,
                   help="index of the view pair with the board lying on the table (default 0)")
    p.add_argument("--max-rms", type=float, default=1.0, help="refuse above this RMS error, px (default 1.0)")
    p.add_argument("--max-epipolar", type=float, default=1.5, help="refuse above this epipolar error, px")
    p.add_argument("--serial0", default="", help="serial number of camera 0 (stored in the calibration)")
    p.add_argument("--serial1", default="", help="serial number of camera 1")
    _add_record(tree)
