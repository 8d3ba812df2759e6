"""Commands of the quality stage: ``cchp quality vet``, ``cchp datasets split``, ``cchp context new-user``.

Heavy imports (numpy, dtaidistance, matplotlib) happen inside the handlers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import CommandTree, add_out, option_values
from collect import add_foxglove_options, add_rig_options, foxglove_from_args
from cchp.core.errors import DataError, UsageError

from quality.config import NAN_POLICIES, ORIGINS, FeatureConfig, VetConfig

_VET, _FEATURES = VetConfig(), FeatureConfig()  # the defaults, declared once in quality.config


def _int_list(text: str, what: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as e:
        raise UsageError(f"{what} must be comma-separated integers, e.g. 0,4,8,12,16,20") from e


def _vet_config(args: argparse.Namespace):
    """The vetting settings of the options (a value they refuse: UsageError)."""
    with option_values():
        feats = FeatureConfig(keypoints=_int_list(args.keypoints, "--keypoints"), origin=args.origin,
                              velocity=args.velocity, frame_step=args.frame_step)
        return VetConfig(alpha=args.alpha, features=feats, window=args.window, nan_policy=args.nan_policy,
                         max_nan_fraction=args.max_nan_fraction, redo_ratio=args.redo_ratio)


def add_vet_options(p: argparse.ArgumentParser) -> None:
    """The vetting settings shared by ``quality vet`` and ``context new-user``."""
    p.add_argument("--alpha", type=float, default=_VET.alpha, help=f"accept a user at p < ALPHA (default {_VET.alpha:g})")
    p.add_argument("--keypoints", default=",".join(map(str, _FEATURES.keypoints)),
                   help="keypoint indices compared by DTW (default wrist + fingertips)")
    p.add_argument("--origin", choices=ORIGINS, default=_FEATURES.origin,
                   help="positions relative to: world, the clip's first wrist (default), or each frame's wrist")
    p.add_argument("--velocity", action="store_true", default=_FEATURES.velocity,
                   help="also compare keypoint velocities")
    p.add_argument("--frame-step", type=int, default=_FEATURES.frame_step,
                   help=f"compare every N-th frame (default {_FEATURES.frame_step}: 30 Hz clips at 15 Hz; "
                        "1 = every frame)")
    p.add_argument("--window", type=int, default=_VET.window,
                   help="Sakoe-Chiba band in compared frames (after --frame-step; default: no band)")
    p.add_argument("--nan-policy", choices=NAN_POLICIES, default=_VET.nan_policy,
                   help="missing keypoints: interpolate over time (default) or drop the frames")
    p.add_argument("--max-nan-fraction", type=float, default=_VET.max_nan_fraction,
                   help=f"exclude clips with more missing keypoint values than this (default {_VET.max_nan_fraction})")
    p.add_argument("--redo-ratio", type=float, default=_VET.redo_ratio,
                   help="name a clip for redo when its nearest same-motion clip is this far, relative to the "
                        f"user's median different-motion distance (default {_VET.redo_ratio})")

def _vet(args: argparse.Namespace) -> int:
    from annotate.dataset import ClipDataset
    from cchp.core.console import emit, log, progress
    from quality.report import format_table, write_html
    from quality.vetting import vet_dataset, write_vetting

    cfg = _vet_config(args)
    ds = ClipDataset(args.dataset)
    users = [u for u in args.users.split(",") if u] if args.users else None
    report = vet_dataset(ds, cfg, users=users, wrap=lambda it: progress(it, "vetting", unit="user"))
    if report.verdicts and len(report.users_with("error")) == len(report.verdicts):
        first = next(iter(report.verdicts.values()))
        why = first.messages[-1] if first.messages else "no message"
        why = why if len(why) <= 200 else why[:197] + "..."
        raise DataError(f"no user of {ds.root} could be vetted ({first.user}: {why}); nothing written")
    result = report.to_dict()
    if not args.dry_run:
        result["vetting_file"] = str(write_vetting(ds, report))
    if not args.no_html:
        result["html"] = str(write_html(report, args.html or ds.root / "vetting.html"))
    emit(result, args.json, lambda r: format_table(report) + "".join(
        f"\n{k}: {r[k]}" for k in ("vetting_file", "html") if k in r))
    if not args.json:
        log(f"vetted {len(report.verdicts)} users in {report.elapsed_s:.1f} s")
    return 0


def _split(args: argparse.Namespace) -> int:
    from annotate.dataset import ClipDataset
    from cchp.core.console import emit
    from quality.splits import SplitConfig, make_split

    with option_values():
        cfg = SplitConfig(name=args.name, seed=args.seed, n_in_sample=args.in_sample, n_out_sample=args.out_sample,
                          include_rejected=args.include_rejected, stratify=args.stratify)
    ds = ClipDataset(args.dataset)
    split = make_split(ds, cfg)
    path = None if args.dry_run else ds.save_split(split)
    summary = {"split_file": None if path is None else str(path), "name": split.name, "seed": split.seed,
               "in_sample_users": list(split.in_sample_users), "out_sample_users": list(split.out_sample_users),
               "n_train": len(split.train), "n_test_in_sample": len(split.test_in_sample),
               "n_test_out_sample": len(split.test_out_sample), "n_matching": len(split.extra["matching"]),
               "n_mis_motion": len(split.extra["mis_motion"]), "excluded_users": split.extra["excluded_users"]}

    def text(s: dict) -> str:
        lines = [f"split {s['name']} (seed {s['seed']}): in-sample {', '.join(s['in_sample_users']) or '(none)'}; "
                 f"out-sample {', '.join(s['out_sample_users'])}",
                 f"train {s['n_train']} clips, test in-sample {s['n_test_in_sample']} "
                 f"({s['n_matching']} matching, {s['n_mis_motion']} mis-motion), "
                 f"test out-sample {s['n_test_out_sample']}"]
        lines += [f"excluded {u}: {r}" for u, r in s["excluded_users"].items()]
        lines.append(f"written to {s['split_file']}" if s["split_file"] else "dry run: nothing written")
        return "\n".join(lines)

    emit(summary, args.json, text)
    return 0


def _context_source(args: argparse.Namespace, protocol):
    from quality.context import RecordingSource, SimulatedSource

    if args.recording:
        return RecordingSource(args.recording, user=args.user, labels=args.labels, protocol=protocol)
    from dataclasses import replace

    from collect.synth.users import sample_users

    spec = sample_users(1, seed=args.sim_seed, n_inconsistent=1 if args.sim_inconsistent else 0)[0]
    spec = replace(spec, id=args.user or "NEW01", **({"family": args.sim_family} if args.sim_family else {}))
    return SimulatedSource(spec, seed=args.sim_seed)


def _new_user(args: argparse.Namespace) -> int:
    import time

    from cchp.core.console import emit, log, progress
    from collect.protocol import Protocol
    from quality.context import ContextConfig, new_user_protocol, run_new_user

    t0, started = time.perf_counter(), time.monotonic()
    protocol = Protocol.load(args.protocol) if args.protocol else None
    if args.write_protocol:
        if not args.out:
            raise UsageError("--write-protocol needs -o FILE (where the protocol JSON goes)")
        if Path(args.out).exists():
            raise DataError(f"{args.out} exists; --write-protocol never replaces a file: choose another -o")
        (protocol or new_user_protocol(seed=args.seed)).save(args.out)
        emit({"protocol_file": args.out}, args.json,
             lambda r: f"wrote {r['protocol_file']}; record it with `cchp collect record --protocol "
                       f"{r['protocol_file']} --cue-display ...`, then pass the MCAP with --recording")
        return 0
    if not args.out:
        raise UsageError("-o/--out CONTEXT_DIR is required (where the context data set goes)")
    if args.live:
        return _new_user_live(args, protocol, started)
    if args.speed != 1.0 or args.recording_out:
        raise UsageError("--speed and --recording-out go with --live")
    if bool(args.recording) == bool(args.simulate):
        raise UsageError("choose the source: --simulate (a simulated user) or --recording FILE.mcap")
    source = _context_source(args, protocol)
    protocol = protocol or getattr(source, "protocol", None) or new_user_protocol(seed=args.seed)
    cfg = ContextConfig(budget_s=args.budget_s, max_rounds=0 if args.recording else args.max_rounds,
                        vet=_vet_config(args))
    result = run_new_user(source, protocol, args.out, cfg, log=log if not args.json else (lambda s: None),
                          wrap=lambda cues: progress(cues, "recording", total=len(cues), unit="clip"))
    out = result.to_dict() | {"wall_s": time.perf_counter() - t0}

    def text(r: dict) -> str:
        lines = [f"context of {r['user']}: {r['n_clips']} clips -> {r['context']}",
                 f"vetting {r['status']} (p = {r['p_value']:.3g}); vetting took {r['max_vet_s']:.2f} s at most",
                 f"session time {r['session_s']:.0f} s of the {args.budget_s:.0f} s budget; "
                 f"elapsed {r['wall_s']:.1f} s"]
        lines += [f"redo {m}: {', '.join(ids)}" for m, ids in r["redo_motions"].items()]
        if r["still_to_redo"]:
            lines.append(f"still to redo: {len(r['still_to_redo'])} clip(s), cues in {r['context']}/redo-protocol.json")
        return "\n".join(lines)

    emit(out, args.json, text)
    return 0


def _live_rig(args: argparse.Namespace, protocol):
    """The cameras the rig options name, or the simulated rig (a simulated user before two cameras)."""
    if not args.simulate:
        if args.speed != 1.0:
            raise UsageError("--speed runs the simulated cameras' clock faster: it goes with --simulate")
        missing = [o for o, v in (("--cam0", args.cam0), ("--cam1", args.cam1), ("--calibration", args.calibration))
                   if not v]
        if missing:
            raise UsageError(f"--live needs {', '.join(missing)} (the two cameras and their calibration), "
                             f"or --simulate for a simulated user")
        from collect import open_rig

        return open_rig(args), 1.0
    if args.cam0 or args.cam1 or args.calibration:
        raise UsageError("--simulate uses the simulated rig: drop --cam0/--cam1/--calibration")
    if not 0 < args.speed <= 20:
        raise UsageError(f"--speed must be in (0, 20], got {args.speed:g}")
    from dataclasses import replace

    from collect import sample_users, simulated_rig

    spec = sample_users(1, seed=args.sim_seed, n_inconsistent=1 if args.sim_inconsistent else 0)[0]
    spec = replace(spec, id=args.user or "NEW01", **({"family": args.sim_family} if args.sim_family else {}))
    improvise = _int_list(args.sim_improvise, "--sim-improvise") if args.sim_improvise else ()
    return simulated_rig(spec, protocol, speed=args.speed, seed=args.sim_seed, improvise=improvise), args.speed


def _new_user_live(args: argparse.Namespace, protocol, started: float) -> int:
    """``--live``: one sitting on the cameras (or the simulated rig): cue page, clips vetted as they come,
    redo cues in the same session, one raw MCAP, the context written at the end."""
    import threading

    from cchp.core.console import emit, json_event, log
    from collect import RecorderConfig, status_printer, stop_on_signals
    from quality.context import new_user_protocol
    from quality.live_wiring import SESSION_MCAP, check_live_out, no_context, run_sitting
    from quality.live_vetting import SittingConfig

    if args.recording:
        raise UsageError("--live records the session itself: drop --recording (or drop --live to read one)")
    if args.max_attempts < 1:
        raise UsageError("--max-attempts must be >= 1")
    out = Path(args.out)
    recording = Path(args.recording_out) if args.recording_out else out / SESSION_MCAP
    check_live_out(out, recording)
    protocol = protocol or new_user_protocol(seed=args.seed)
    rig, speed = _live_rig(args, protocol)
    user = args.user or ("NEW01" if args.simulate else None)
    if not user:
        raise UsageError("--live needs --user ID (the new user's id, written into the recording and the context)")
    lock = threading.Lock()

    def event(name: str, fields: dict) -> None:
        if args.json:
            with lock:
                json_event(name, fields)

    printer = status_printer(json_events=args.json)  # the status line (terminal) and status/health events

    def status(st) -> None:
        with lock:  # one writer at a time on stdout: the vetting thread's events come from another thread
            printer(st)

    cfg = SittingConfig(budget_s=args.budget_s, max_attempts=args.max_attempts, vet=_vet_config(args))
    rec_cfg = RecorderConfig(user, args.handler, synthetic=bool(args.simulate))
    with stop_on_signals("the session (the context is written from the clips that passed)") as stop, \
            foxglove_from_args(args) as tap:
        result = run_sitting(rig, protocol, user, out, recording, rec_cfg, cfg, event, status, stop,
                          None if args.no_page else (args.host, args.port), started, speed,
                          log=log if not args.json else (lambda s: None), tap=tap)
    if args.json:
        json_event("summary", result)
    else:
        emit(result, False, _live_text)
    no_context(result, out)
    return 0


def _live_text(r: dict) -> str:
    lines = [f"{r['user']}: {r['clips_kept']} clips kept, {r['clips_redone']} redone, {r['clips_rejected']} rejected"
             + (f", {r['clips_waiting']} waiting for a second clip" if r["clips_waiting"] else "")
             + (f", {r['clips_not_performed']} not performed" if r["clips_not_performed"] else "")
             + f"; {r['total_s']:.0f} s in all ({r['stop_reason']})",
             f"context -> {r['context']} (vetting {r['status']}, p = {r['p_value']:.3g})" if r["context"]
             else "no context written", f"session recording -> {r['recording']}"]
    if r["cut_short"]:
        lines.append(f"cut short (not kept): {', '.join(str(c['session_cue']) for c in r['cut_short'])}")
    return "\n".join(lines)


def _add_new_user(tree: CommandTree) -> None:
    p = tree.command("new-user", _new_user, group="context",
                     help="five-minute context of a new user: short cued protocol, immediate vetting, redo, "
                          "context data set (--live: in one sitting on two cameras, docs/context.md)",
                     example="cchp context new-user --live --cam0 0 --cam1 1 --calibration calib.json "
                             "--user NEW01 -o ctx/NEW01\n"
                             "cchp context new-user --live --simulate --speed 4 -o ctx/SIM01\n"
                             "cchp context new-user --simulate -o ctx/NEW01\n"
                             "cchp context new-user --write-protocol -o new-user.json\n"
                             "cchp context new-user --recording NEW01.mcap --recording redo.mcap -o ctx/NEW01")
    add_out(p, "context folder to write (a clip data set: manifest.json, clips/, vetting.json); with "
               "--write-protocol, the protocol JSON", required=False)
    p.add_argument("--simulate", action="store_true", help="record a simulated user (collect.synth)")
    p.add_argument("--sim-seed", type=int, default=0, help="seed of the simulated user")
    p.add_argument("--sim-family", help="style family of the simulated user (default: drawn)")
    p.add_argument("--sim-inconsistent", action="store_true", help="simulate an inconsistent user")
    p.add_argument("--recording", action="append",
                   help="MCAP of the cued session (`cchp collect record --protocol ...`); repeat for recordings "
                        "of redo cues, which replace earlier clips of the same cues")
    p.add_argument("--labels", choices=("auto", "cue", "box"), default="auto",
                   help="clip labels: the cue's commanded twist, the tracked box's twist, or box when tracked")
    p.add_argument("--user", help="user id (default: the recording's session user, or NEW01)")
    p.add_argument("--protocol", help="protocol JSON (default: the recording's, else the 32-cue new-user one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the default new-user protocol's order")
    p.add_argument("--write-protocol", action="store_true",
                   help="only write the new-user protocol to -o FILE and exit")
    p.add_argument("--budget-s", type=float, default=300.0,
                   help="session time budget in s (default 300; --live: counted from the command's start)")
    p.add_argument("--max-rounds", type=int, default=2, help="redo rounds at most (simulated source)")
    g = p.add_argument_group("live session (--live)")
    g.add_argument("--live", action="store_true",
                   help="one sitting on two cameras (or --simulate): cue page, clips vetted as each cue ends, "
                        "redo cues in the same session, the raw session MCAP kept beside the context")
    add_rig_options(g, cameras_required=False)
    add_foxglove_options(g)
    g.add_argument("--handler", default="none", help="handler id for the recording's metadata (default none)")
    g.add_argument("--recording-out", help=f"the raw session MCAP (default OUT/session.mcap; never overwritten)")
    g.add_argument("--max-attempts", type=int, default=3,
                   help="performances of one cue at most, the first included (default 3)")
    g.add_argument("--host", default="127.0.0.1", help="cue page address (default 127.0.0.1)")
    g.add_argument("--port", type=int, default=8090, help="cue page port (default 8090)")
    g.add_argument("--no-page", action="store_true", help="no cue page (the status line and --json events only)")
    g.add_argument("--speed", type=float, default=1.0,
                   help="with --simulate: the simulated cameras' clock against real time (default 1; e.g. 2 "
                        "runs the sitting in half the time, cues and budget included)")
    g.add_argument("--sim-improvise", metavar="CUES",
                   help="with --simulate: comma-separated cue indices the simulated user performs with an "
                        "improvised mapping (inconsistent clips, to see redos)")
    add_vet_options(p)


def register(tree: CommandTree) -> None:
    """Add ``quality vet``, ``datasets split`` and ``context new-user``."""
    p = tree.command("vet", _vet, group="quality",
                     help="vet each user's consistency (DTW same- vs different-motion distances, Welch t-test)",
                     example="cchp quality vet data/synth15\ncchp quality vet data/synth15 --alpha 1e-6 --json")
    p.add_argument("dataset", metavar="DATASET", help="clip data set folder (with manifest.json)")
    add_vet_options(p)
    p.add_argument("--users", help="comma-separated user ids to vet (default: all)")
    p.add_argument("--html", help="where to write the HTML report (default DATASET/vetting.html)")
    p.add_argument("--no-html", action="store_true", help="skip the HTML report")
    p.add_argument("--dry-run", action="store_true", help="do not write DATASET/vetting.json")

    p = tree.command("split", _split, group="datasets",
                     help="per-user train/test split as in the paper's appendix B (seeded)",
                     example="cchp datasets split data/synth15\n"
                             "cchp datasets split data/synth15 --name s1 --seed 1 --in-sample 8 --out-sample 4\n"
                             "cchp datasets split data/lab --name new --in-sample 0 --out-sample 6")
    p.add_argument("dataset", metavar="DATASET", help="clip data set folder (with manifest.json)")
    p.add_argument("--name", default="paper", help="split name: written to DATASET/splits/NAME.json")
    p.add_argument("--seed", type=int, default=0, help="seed for the user draw and the clip split")
    p.add_argument("--in-sample", type=int, default=10,
                   help="number of in-sample users (default 10; 0: every user new, to score a model trained "
                        "elsewhere with cchp eval)")
    p.add_argument("--out-sample", type=int, default=5, help="number of out-sample users (default 5)")
    p.add_argument("--include-rejected", action="store_true",
                   help="also use users that vetting rejected (default: excluded)")
    p.add_argument("--stratify", default=None, metavar="FIELD",
                   help="draw the out-sample users in turn from each value of this manifest user field "
                        "(e.g. family for the synthetic users), so every value gets a new user")
    p.add_argument("--dry-run", action="store_true", help="print the split without writing it")
    _add_new_user(tree)
