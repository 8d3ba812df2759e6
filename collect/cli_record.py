"""`cchp collect record`: record one session (heavy imports inside the handler)."""

from __future__ import annotations

import argparse

from cchp.core.commands import CommandTree, add_out
from collect.cli_rig import add_rig_options, open_rig, status_printer, stop_on_signals
from collect.foxglove_live import add_foxglove_options, foxglove_from_args


def _record(args: argparse.Namespace) -> int:
    """Record one session; with ``--json`` stdout is JSON Lines: status and health events, a last summary."""
    from dataclasses import asdict

    from cchp.core.console import emit, json_event, log
    from collect.protocol import Protocol, default_protocol
    from collect.recorder import RecorderConfig, record

    rig = open_rig(args)
    protocol = None if args.protocol == "none" else (default_protocol(args.seed) if args.protocol == "default"
                                                     else Protocol.load(args.protocol))
    # no live detector: keep the frames, for `cchp collect detect` later (--no-save-images leaves them out)
    save_images = args.save_images if args.save_images is not None else args.detector == "none"
    cfg = RecorderConfig(args.user, args.handler, save_images=save_images, jpeg_quality=args.jpeg_quality,
                         max_seconds=args.max_seconds)
    run = (rig.calibration, rig.box_model, rig.detector, protocol, cfg)
    status = status_printer(json_events=args.json)
    try:
        with stop_on_signals() as stop, foxglove_from_args(args) as tap:
            if args.cue_display and protocol is not None:
                from collect.cue_display import CueDisplay

                with CueDisplay(protocol, args.host, args.port) as display:
                    log(f"cue display: {display.url}")
                    summary = record(args.out, rig.sources, *run, status=status, cue_sink=display.on_event,
                                     stop=stop, clock=display.update, tap=tap)
            else:
                summary = record(args.out, rig.sources, *run, status=status, stop=stop, tap=tap)
    finally:
        rig.detector.close()  # a detector process per camera (the built-in detector) ends here
    if args.json:
        json_event("summary", asdict(summary))
    else:
        emit(asdict(summary), False, _record_summary)
    return 0


def _record_summary(r: dict) -> str:
    """The recorder's summary; a box model that does not fit the markers seen gets its own line."""
    health = ", ".join(f"{k} {v}" for k, v in sorted(r["health"].items())) or "clean"
    head = (f"wrote {r['path']}: {r['pairs']} frame pairs, {r['duration_s']:.1f} s, stopped: {r['stop_reason']}; "
            f"box tracked {100 * r['box_valid_fraction']:.0f}%, hand seen {100 * r['hand_seen_fraction']:.0f}%, "
            f"health {health}")
    fit = r.get("box_fit") or {}
    return head if fit.get("fits") is not False else f"{head}\nwarning: {fit['verdict']}"


def register(tree: CommandTree) -> None:
    p = tree.command("record", _record, group="collect",
                     help="record a session: two cameras -> box track + 3D hand + cues -> one MCAP file",
                     example="cchp collect record --cam0 0 --cam1 1 --calibration calib.json --user U01 "
                             "--handler H01 --detector openpose:op/cam0,op/cam1 --cue-display --foxglove -o U01.mcap\n"
                             "cchp collect record --cam0 c0.avi --cam1 c1.avi --calibration calib.json "
                             "--user U01 --handler H01 -o rec.mcap --json")
    add_rig_options(p)
    p.add_argument("--protocol", default="default",
                   help="protocol JSON, 'default' (the paper's 72 clips) or 'none' (no cues)")
    p.add_argument("--seed", type=int, default=0, help="seed of the default protocol's order")
    p.add_argument("--user", required=True, help="user id (metadata)")
    p.add_argument("--handler", required=True, help="handler id (metadata)")
    add_out(p, "MCAP file to create (never overwritten)")
    p.add_argument("--save-images", action=argparse.BooleanOptionalAction, default=None,
                   help="store JPEG frames (foxglove.CompressedImage) for `cchp collect detect` later (default: "
                        "yes when no --detector is named)")
    p.add_argument("--jpeg-quality", type=int, default=85, help="JPEG quality 1-100 (default 85)")
    p.add_argument("--max-seconds", type=float, help="stop after this much capture time")
    p.add_argument("--cue-display", action="store_true", help="serve the cue display web page")
    p.add_argument("--host", default="127.0.0.1", help="cue display address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8090, help="cue display port (default 8090)")
    add_foxglove_options(p)
