"""`cchp collect calibrate`: stereo calibration from board views (registered by
:data:`cchp.cli._STAGE_MODULES`; heavy imports inside the handler).

The summary names the board it used and where it came from, the world view and its level check, and
every view that was not used (no board found, too few corners, rejected as an outlier) by file name.
"""

from __future__ import annotations

import argparse

from cchp.core.commands import CommandTree, add_out
from cchp.core.errors import UsageError
from collect.cli_board import add_board_args, calibration_board

_FIXING = ("fix_principal_point", "zero_tangent", "no_distortion")


def world_view(text: str) -> int | str:
    """``--world-view``: ``first``, ``last`` or a view-pair index counted from 0."""
    t = str(text).strip().lower()
    if t in ("first", "last"):
        return t
    if t.isdigit():
        return int(t)
    raise UsageError(f"--world-view takes N (a view pair, counted from 0), 'first' or 'last'; got {text!r}")


def _read_images(spec: str, name: str, every: int, limit: int) -> tuple[list, list[str]]:
    """Grey images of every ``every``-th frame (at most ``limit``) and their names (file names for folders)."""
    import cv2

    from cchp.core.console import log, progress
    from cchp.core.errors import DataError
    from collect.cameras import DeviceSource, RealSenseSource, open_source

    src = open_source(spec, name, start_ns=0)
    if isinstance(src, (DeviceSource, RealSenseSource)):
        raise UsageError("calibrate reads image folders or video files; record the board views first")
    out, names = [], []
    with src:
        for f in progress(iter(src.read, None), f"reading {name}", unit="frame"):
            if f.index % every == 0:
                out.append(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY))
                names.append(src.frame_name(f.index))
            if len(out) >= limit:
                log(f"{name}: using the first {limit} views (--max-views)")
                break
        if src.end_reason.startswith("unreadable"):
            raise DataError(f"{name}: {src.end_reason} in {spec}; replace or remove it")
    return out, names


def _intrinsics(path: str | None):
    """The two cameras (cam0, cam1 by name, else the first two) whose K and dist ``--intrinsics`` keeps."""
    if path is None:
        return None
    from cchp.core.errors import DataError
    from collect.geometry import Calibration

    cal = Calibration.load(path)
    by_name = {c.name: c for c in cal.cameras}
    cams = (by_name["cam0"], by_name["cam1"]) if {"cam0", "cam1"} <= set(by_name) else cal.cameras[:2]
    if len(cams) < 2:
        raise DataError(f"--intrinsics {path} holds {len(cal.cameras)} camera(s); it needs two (cam0, cam1)")
    return cams


def _config(args: argparse.Namespace):
    from collect.calibrate import CalibrationConfig

    if args.every < 1:
        raise UsageError("--every must be >= 1")
    if args.intrinsics and (any(getattr(args, k) for k in _FIXING) or not args.fix_k3):
        raise UsageError("--intrinsics keeps K and dist as given: leave out --fix-principal-point, --zero-tangent, "
                         "--no-distortion and --no-fix-k3")
    return CalibrationConfig(max_rms_px=args.max_rms, max_epipolar_px=args.max_epipolar,
                             world_view=world_view(args.world_view), fix_k3=args.fix_k3,
                             fix_principal_point=args.fix_principal_point, zero_tangent=args.zero_tangent,
                             no_distortion=args.no_distortion, accept_tilted_world=args.accept_tilted_world)


def calibrate(args: argparse.Namespace) -> int:
    from cchp.core.console import emit, log
    from collect.calibrate import calibrate_stereo, world_problem

    cfg = _config(args)
    spec, source = calibration_board(args)
    fixed = _intrinsics(args.intrinsics)
    imgs0, names0 = _read_images(args.cam0, "cam0", args.every, args.max_views)
    imgs1, names1 = _read_images(args.cam1, "cam1", args.every, args.max_views)
    cal = calibrate_stereo(imgs0, imgs1, spec, cfg, serials=(args.serial0, args.serial1), view_names=(names0, names1),
                           intrinsics=fixed)
    cal.metrics["board_source"] = source
    if fixed is not None:
        cal.metrics["intrinsics_from"] = str(args.intrinsics)
    problem = world_problem(cal.metrics["world_view"])
    if problem:
        log(f"cchp: warning: {problem}; accepted because of --accept-tilted-world")
    cal.save(args.out)
    emit({"output": args.out, **cal.metrics}, args.json, _summary)
    return 0


def _world_line(wv: dict) -> str:
    head = f"world view {wv['index']} ({wv['name']})"
    if wv["verdict"] == "level":
        return f"{head}: level, the board lies in one plane with {', '.join(wv['table_views'])}"
    if wv["verdict"] == "table":
        return f"{head}: {wv['tilt_deg']:.1f} deg from the table plane of {', '.join(wv['table_views'])}"
    if wv["verdict"] == "unconfirmed":
        return (f"{head}: level not confirmed (no other view lies on the table; add one with the board lying "
                f"elsewhere on it); board plane {wv['facing_deg']:.0f} deg from facing the cameras")
    tilt = f"tilted {wv['tilt_deg']:.1f} deg" if wv["verdict"] == "tilted" else "faces the cameras"
    return f"{head}: {tilt}, accepted because of --accept-tilted-world"


def _summary(r: dict) -> str:
    b = r["board"]
    lines = [f"wrote {r['output']}: RMS cam0 {r['rms_px']['cam0']:.3f} px, cam1 {r['rms_px']['cam1']:.3f} px, "
             f"stereo {r['stereo_rms_px']:.3f} px, epipolar {r['epipolar_px']:.3f} px, baseline "
             f"{r['baseline_m'] * 1000:.1f} mm",
             f"board {r['board_source']}: {b['squares_x']}x{b['squares_y']} squares of {b['square_m'] * 1000:.1f} mm, "
             f"{b['marker_m'] * 1000:.1f} mm {b['dictionary']} markers",
             _world_line(r["world_view"]),
             f"views used {r['views_used']}, rejected {r['views_rejected']}; fixed terms: "
             f"{', '.join(r['fixed']) or 'none'}"]
    for key, what in (("without_board", "no board found"), ("few_corners", "too few corners"),
                      ("outliers", "rejected as outliers")):
        per_cam = {c: v for c, v in r[f"views_{key}"].items() if v}
        if per_cam:
            lines.append(f"views with {what}: " + "; ".join(f"{c}: {', '.join(v)}" for c, v in per_cam.items()))
    return "\n".join(lines)


def add_calibrate_options(p: argparse.ArgumentParser) -> None:
    """What is estimated and what is held fixed, and the refusal thresholds."""
    p.add_argument("--fix-principal-point", action="store_true", help="hold the principal point at the image centre")
    p.add_argument("--fix-k3", action=argparse.BooleanOptionalAction, default=True,
                   help="hold the sixth-order radial term k3 at 0 (default; --no-fix-k3 estimates it)")
    p.add_argument("--zero-tangent", action="store_true", help="hold the tangential terms p1, p2 at 0")
    p.add_argument("--no-distortion", action="store_true", help="hold every distortion term at 0 (a pinhole model)")
    p.add_argument("--intrinsics", metavar="FILE",
                   help="a calibration JSON whose K and dist (cam0, cam1) are kept fixed; only the poses are solved")
    p.add_argument("--accept-tilted-world", action="store_true",
                   help="write the calibration even when the world view fails the level check (a warning instead)")
    p.add_argument("--every", type=int, default=1, help="use every N-th frame of a video (default 1)")
    p.add_argument("--max-views", type=int, default=200, help="at most this many views per camera")
    p.add_argument("--max-rms", type=float, default=1.0, help="refuse above this RMS error, px (default 1.0)")
    p.add_argument("--max-epipolar", type=float, default=1.5, help="refuse above this epipolar error, px")
    p.add_argument("--serial0", default="", help="serial number of camera 0 (stored in the calibration)")
    p.add_argument("--serial1", default="", help="serial number of camera 1")


def register(tree: CommandTree) -> None:
    p = tree.command("calibrate", calibrate, group="collect",
                     help="stereo calibration from ChArUco views (world frame = the board lying on the table in "
                          "the first view pair)",
                     example="cchp collect calibrate --cam0 views/cam0 --cam1 views/cam1 --board board.json "
                             "-o calib.json\ncchp collect calibrate --cam0 c0.mp4 --cam1 c1.mp4 --board board.json "
                             "--every 10 --world-view 3 -o calib.json --json")
    p.add_argument("--cam0", required=True, help="image folder or video of camera 0")
    p.add_argument("--cam1", required=True, help="image folder or video of camera 1 (same moments)")
    p.add_argument("--board", help="board file from `cchp collect board` (default: board.json in the folder that "
                                   "holds the views; or give all four board options)")
    add_board_args(p, defaults=False)
    add_out(p, "calibration JSON to write")
    p.add_argument("--world-view", default="first", metavar="N|first|last",
                        help="the view pair with the board lying on the table, the world frame: first (default), "
                             "last or N counted from 0 in name order")
    add_calibrate_options(p)
