"""``cchp annotate ...``: derive clips, review them in the browser, export to rerun.

Heavy imports (numpy, mcap, viser, rerun) happen inside the command functions.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import add_out, option_values
from cchp.core.errors import UsageError


def register(tree) -> None:
    """Add the ``annotate`` group's commands to the ``cchp`` command tree."""
    p = tree.command("derive", _derive, group="annotate",
                     help="recordings -> clip data set (box twists, hand keypoints, clips from cues)",
                     example="cchp annotate derive rec/U01.mcap rec/U02.mcap -o data/clips\n"
                             "cchp annotate derive rec/*.mcap -o data/clips --compensate-lag --json")
    p.add_argument("recordings", nargs="+", metavar="REC", help="MCAP recordings")
    add_out(p, "data set folder to write")
    p.add_argument("--rate", type=float, default=30.0, help="clip rate in Hz (default 30)")
    p.add_argument("--margin-before", type=float, default=0.0, help="seconds kept before each cue start (0)")
    p.add_argument("--margin-after", type=float, default=0.0, help="seconds kept after each cue end (0)")
    p.add_argument("--max-gap", type=float, default=0.2, help="hand gaps up to this (s) are interpolated")
    p.add_argument("--compensate-lag", action="store_true",
                   help="shift the twist labels by the handler's estimated lag")
    p.add_argument("--user", default=None, help="user id to use instead of the session metadata's")

    p = tree.command("serve", _serve, group="annotate", json_output=False,
                     help="review app: play a data set or recording, accept/reject/relabel/trim clips",
                     example="cchp annotate serve data/clips\ncchp annotate serve rec/U01.mcap --port 8081")
    p.add_argument("source", metavar="DATASET_OR_REC", help="clip data set folder or MCAP recording")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, local only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.add_argument("--annotations", default=None,
                   help="annotations file (default: annotations.json beside the data)")

    p = tree.command("info", _info, group="datasets",
                     help="what a clip data set holds, and what its review edits changed",
                     example="cchp datasets info data/clips\ncchp datasets info data/clips --json")
    p.add_argument("dataset", metavar="DATASET", help="clip data set folder (with manifest.json)")
    p.add_argument("--quick", action="store_true", help="read the manifest only (default: also load and check "
                   "every clip's arrays)")

    p = tree.command("export-rerun", _export, group="annotate",
                     help="write a rerun .rrd of hand points, box pose, twists and cue labels",
                     example="cchp annotate export-rerun rec/U01.mcap -o U01.rrd\n"
                             "cchp annotate export-rerun data/clips -o clips.rrd --user U01")
    p.add_argument("source", metavar="REC_OR_DATASET", help="MCAP recording or clip data set folder")
    add_out(p, ".rrd file to write")
    p.add_argument("--user", default=None, help="data set: only this user's clips")


def _derive(args: argparse.Namespace) -> int:
    from annotate.clips import ClipConfig
    from annotate.derive import DeriveConfig, derive
    from cchp.core.console import emit, progress

    with option_values():
        cfg = DeriveConfig(clip=ClipConfig(margin_before_s=args.margin_before, margin_after_s=args.margin_after,
                                           rate_hz=args.rate, max_gap_s=args.max_gap),
                           compensate_lag=args.compensate_lag, user=args.user)
    report = derive(args.recordings, args.out, cfg,
                    progress=lambda it, desc, total: progress(it, desc, total, unit="rec"))
    _say_odd_clips(report)
    emit(report, args.json, _derive_text)
    return 0


def _say_odd_clips(r: dict) -> None:
    """One stderr line per clip flagged ``keypoint_glitch`` and per clip left out, with the reason."""
    from cchp.core.console import log

    for cid, why in r["glitched"].items():
        log(f"clip {cid} flagged keypoint_glitch: {why}; check it in `cchp annotate serve {r['dataset']}` "
            "(reject or trim it there if the hand is wrong)")
    for cid, why in r["skipped"].items():
        log(f"clip {cid} left out: {why}")


def _derive_text(r: dict) -> str:
    lines = [f"wrote {r['clips']} clips ({r['flagged']} flagged) to {r['dataset']}"]
    for rec in r["recordings"]:
        lines.append(f"  {Path(rec['recording']).name}: user {rec['user']}, {rec['clips']} clips, "
                     f"handler lag {rec['lag']['lag_s'] * 1000:.0f} ms (corr {rec['lag']['peak']:.2f})")
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    from annotate.dataset import ClipDataset
    from annotate.edits import summarise_edits
    from cchp.core.console import emit, progress

    raw = ClipDataset(args.dataset, reviewed=False)
    ds = ClipDataset(args.dataset)
    if not args.quick:
        for cid in progress(ds.ids, "checking clips", unit="clip"):
            ds.clip(cid)  # every array read and checked (shapes, n, finite values, physical range)
    per_user = {u: {"clips": len(raw.ids_of(u)), "kept": len(ds.ids_of(u))} for u in raw.user_ids()}
    doc = {"dataset": str(ds.root), "rate_hz": ds.rate_hz, "clips": len(raw), "kept": len(ds), "users": per_user,
           "splits": sorted(p.stem for p in (ds.root / "splits").glob("*.json")),
           "vetted": (ds.root / "vetting.json").exists(), "annotations": (ds.root / "annotations.json").exists(),
           "edits": summarise_edits(ds.edits, raw.ids), "checked": not args.quick}

    def text(d: dict) -> str:
        e = d["edits"]
        lines = [f"{d['dataset']}: {d['clips']} clips of {len(d['users'])} users at {d['rate_hz']:g} Hz; "
                 f"{d['kept']} after review",
                 f"review: {len(e['rejected'])} rejected, {len(e['trimmed'])} trimmed, {len(e['relabelled'])} "
                 f"relabelled, {len(e['accepted'])} accepted" + ("" if d["annotations"] else " (no annotations.json)")]
        lines += [f"  {u}: {v['kept']} of {v['clips']} clips kept" for u, v in d["users"].items() if v["kept"] != v["clips"]]
        if e["unknown"]:
            lines.append(f"  {len(e['unknown'])} edits name clips not in the data set, e.g. {e['unknown'][:3]}")
        lines.append(f"splits: {', '.join(d['splits']) or 'none'}; vetted: {'yes' if d['vetted'] else 'no'}; "
                     + ("every clip read and checked" if d["checked"] else "clips not checked (--quick)"))
        return "\n".join(lines)

    emit(doc, args.json, text)
    return 0


def _serve(args: argparse.Namespace) -> int:
    from annotate.review.app import ReviewApp

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be 1..65535, got {args.port}")
    app = ReviewApp.open(args.source, annotations=args.annotations, host=args.host, port=args.port)
    from cchp.core.console import log

    if app.port != args.port:
        log(f"port {args.port} is in use (another review session?); serving on port {app.port} instead")
    log(f"review app on http://{args.host}:{app.port} (Ctrl-C to stop); edits go to {app.store.path} "
        "(other sessions on the same file keep their edits too)")
    try:
        app.run_forever()
    finally:
        app.stop()
    return 0


def _export(args: argparse.Namespace) -> int:
    from annotate.export_rerun import export_rerun
    from cchp.core.console import emit

    if not args.out.endswith(".rrd"):
        raise UsageError(f"the output must be a .rrd file, got {args.out}")
    result = export_rerun(args.source, args.out, user=args.user)
    emit(result, args.json, lambda r: f"wrote {r['out']} ({r['frames']} frames, "
         + (f"{r['clips']} clips)" if r["clips"] else f"{r['cues']} cue events)"))
    return 0
