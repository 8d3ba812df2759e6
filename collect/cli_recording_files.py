"""`cchp collect info`, `cchp collect detect` and `cchp collect recover`: look into, re-detect and repair
recording files."""

from __future__ import annotations

import argparse

from cchp.core.commands import CommandTree, add_out
from cchp.core.errors import UsageError
from collect.cli_rig import add_detector_options


def _info(args: argparse.Namespace) -> int:
    from cchp.core.console import emit, progress
    from collect.info import format_info, recording_info

    info = recording_info(args.file, wrap=lambda it, total: progress(it, "reading", total=total, unit="msg"))
    emit(info, args.json, format_info)
    return 0


def _detect(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from cchp.core.console import emit, progress
    from collect.offline_detect import detect_recording

    if args.detector == "none":
        raise UsageError("collect detect needs a detector: --detector mediapipe[:lite|full] or openpose:DIR0,DIR1")
    summary = detect_recording(args.file, args.out, args.detector, hand=args.hand,
                               wrap=lambda it, total: progress(it, "detecting", total=total, unit="frame"),
                               workers=not args.one_process, max_hands=args.max_hands)
    emit(asdict(summary), args.json, _format_detect)
    return 0


def _format_detect(d: dict) -> str:
    cams = ", ".join(f"{c} {d['seen'][c]}/{d['frames'][c]} frames with a hand"
                     + (f", {d['errors'][c]} unreadable" if d["errors"][c] else "")
                     + (f", {d['no_image'][c]} without an image" if d["no_image"][c] else "") for c in d["frames"])
    return (f"wrote {d['path']} ({d['detector']}): {cams}; {d['pairs_seen']}/{d['pairs']} pairs triangulated; "
            f"{d['frames_per_s']:.1f} frames/s")


def _recover(args: argparse.Namespace) -> int:
    from cchp.core.console import emit, log
    from collect.recover import recover

    import sys

    from tqdm import tqdm

    log(f"scanning {args.file} ...")
    with tqdm(desc="recovering", unit="B", unit_scale=True, file=sys.stderr, disable=not sys.stderr.isatty(),
              leave=False, dynamic_ncols=True) as bar:
        def advance(pos: int, total: int) -> None:
            bar.total = total
            bar.update(pos - bar.n)

        report = recover(args.file, args.out, overwrite=args.force, on_progress=advance)
    emit(report.to_dict(), args.json, _format_report)
    return 0


def _format_report(d: dict) -> str:
    lines = [f"wrote {d['output']}: {d['messages_recovered']} messages from {d['chunks_recovered']} intact chunks"
             + (f" (+{d['messages_unverified']} unverified from the cut last chunk)" if d["messages_unverified"]
                else "")]
    for c in d["repaired_chunks"]:
        lines.append(f"chunk at byte {c['offset']} had a damaged header ({', '.join(c['fields'])}); its "
                     f"{c['messages']} messages passed the chunk's CRC check and were kept")
    if d["lossless"]:
        lines.append("nothing lost: the input was complete" if not d["repaired_chunks"] else "nothing lost")
        return "\n".join(lines)
    if not d["had_footer"]:
        lines.append("input had no footer (cut, or left by a killed recorder): the chunk being filled is lost")
    for c in d["lost_chunks"]:
        lines.append(f"lost chunk at byte {c['offset']} ({_lost_numbers(c)}): {c['reason']}")
    if d["lost_chunks"]:
        known = sum(c["messages"] >= 0 for c in d["lost_chunks"])
        lines.append(f"lost {len(d['lost_chunks'])} chunks, {d['messages_lost_known']} messages"
                     + ("" if known == len(d["lost_chunks"]) else " and an unknown number more")
                     + f", {d['lost_seconds']:.2f} s of log time"
                     + (f"; the input's summary lists {d['messages_expected']} messages" if d["index_used"]
                        and d["messages_expected"] is not None else ""))
    if d["cut_chunk_offset"] is not None:
        lines.append(f"chunk at byte {d['cut_chunk_offset']} was cut by the end of the file")
    if d["messages_orphaned"]:
        lines.append(f"{d['messages_orphaned']} messages dropped: their channel definition was lost")
    if d["attachments_lost"]:
        lines.append(f"{d['attachments_lost']} attachments failed their CRC check and were dropped")
    lines.append(f"{d['bytes_unread']} bytes of the input could not be read")
    return "\n".join(lines)


def _lost_numbers(c: dict) -> str:
    n = f"{c['messages']} messages" if c["messages"] >= 0 else "an unknown number of messages"
    if c["seconds"] is None:
        return f"{n}, log time unknown"
    return f"{n}, log time {c['start_ns']}..{c['end_ns']} ns, {c['seconds']:.2f} s, from the {c['span_from']}"


def register(tree: CommandTree) -> None:
    p = tree.command("info", _info, group="collect",
                     help="topics, counts, rates, gaps and drops, metadata and attachments of a recording",
                     example="cchp collect info rec.mcap\ncchp collect info rec.mcap --json")
    p.add_argument("file", metavar="FILE", help="an MCAP recording")
    p = tree.command("detect", _detect, group="collect",
                     help="detect hands on the frames a recording stored (--save-images) or in OpenPose folders: "
                          "a new recording, the raw one untouched",
                     example="cchp collect detect rec.mcap --detector mediapipe -o rec-hands.mcap\n"
                             "cchp collect detect rec.mcap --detector openpose:op/cam0,op/cam1 -o rec-op.mcap --json")
    p.add_argument("file", metavar="FILE", help="a recording (never modified)")
    add_detector_options(p, default="mediapipe")
    add_out(p, "the new MCAP recording (never overwritten)")
    p.add_argument("--one-process", action="store_true",
                   help="detect in this process, camera after camera (default: a process per camera)")
    p = tree.command("recover", _recover, group="collect",
                     help="salvage a cut, killed or corrupt MCAP file into a valid indexed one",
                     example="cchp collect recover crashed.mcap -o fixed.mcap\n"
                             "cchp collect recover crashed.mcap -o fixed.mcap --json")
    p.add_argument("file", metavar="FILE", help="the damaged MCAP file (never modified)")
    add_out(p, "the new, indexed MCAP file")
    p.add_argument("--force", action="store_true", help="replace the -o file if it exists")
