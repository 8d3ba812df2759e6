"""``cchp datasets synth``: the synthetic benchmark recordings (collect.synth) and, optionally, its clip data set.

The command lives in annotate because the clip data set is annotate's format:
collect's generator hands over its truth clips and :mod:`annotate.truth`
writes them.
"""

from __future__ import annotations

import argparse

from cchp.core.commands import CommandTree


def _synth(args: argparse.Namespace) -> int:
    from cchp.core.console import emit, log
    from cchp.core.errors import UsageError
    from annotate.truth import write_truth_dataset
    from collect.synth.generate import generate

    if args.processes is not None and args.processes < 1:
        raise UsageError("--processes must be at least 1")
    _check_sizes(args)
    res = generate(args.out, n_users=args.users, clips_per_user=args.clips_per_user, seed=args.seed,
                   families=parse_families(args.families),
                   keep_truth=args.clips_out is not None, processes=args.processes,
                   viewer_topics=not args.no_viewer_topics, n_inconsistent=args.inconsistent, overwrite=args.overwrite)
    dataset = None if args.clips_out is None else write_truth_dataset(res, args.clips_out)
    if not args.json:
        log(f"wrote {len(res.recordings)} recordings to {args.out} in {res.seconds:.1f} s")

    def text(r: dict) -> str:
        lines = [f"{u['user']}  {u['family']:<10}  {'consistent' if u['consistent'] else 'INCONSISTENT'}  "
                 f"lag {u['lag']:+.2f} s" for u in r["users"]]
        if r["dataset"]:
            lines.append(f"clip data set: {r['dataset']}")
        return "\n".join(lines)

    emit({**res.to_dict(), "dataset": None if dataset is None else str(dataset)}, args.json, text)
    return 0


def _check_sizes(args: argparse.Namespace) -> None:
    """The generator's refusal of --users, --clips-per-user or --seed, worded as the flag (exit 2)."""
    from cchp.core.errors import DataError, UsageError
    from collect import GeneratorConfig

    given = {"--users": {"n_users": args.users}, "--clips-per-user": {"clips_per_user": args.clips_per_user},
             "--seed": {"seed": args.seed}}
    for flag, field in given.items():
        try:
            GeneratorConfig(**field)
        except DataError as e:
            raise UsageError(f"{flag}: {e}") from None


def parse_families(text: str | None) -> tuple[str, ...] | None:
    """``--families``: names, comma-separated, or ``default`` / ``context`` / ``all`` -> a tuple (None: default)."""
    from cchp.core.errors import UsageError
    from collect import ALL_FAMILIES, CONTEXT_FAMILIES

    if text is None or text == "default":
        return None
    names = {"context": CONTEXT_FAMILIES, "all": ALL_FAMILIES}.get(text) or tuple(t.strip() for t in text.split(","))
    bad = [n for n in names if n not in ALL_FAMILIES]
    if bad or len(set(names)) != len(names):
        raise UsageError(f"--families takes distinct names of {', '.join(ALL_FAMILIES)} (or default, context, all), "
                         f"got {text!r}")
    return names


def register(tree: CommandTree) -> None:
    """Add ``datasets synth``."""
    p = tree.command(
        "synth", _synth, group="datasets",
        help="generate simulated users' recordings (MCAP, as the recorder writes them) and, optionally, clips",
        example="cchp datasets synth --users 15 --clips-per-user 72 --seed 0 -o data/synth-rec "
                "--clips-out data/synth15\n"
                "cchp datasets synth --users 3 --clips-per-user 6 -o /tmp/synth --json",
        description="Simulate users with distinct gesture styles (mimic, mirror, wrist-only, pointing, rate "
                    "control), a human handler moving the ArUco box, and two cameras with realistic detection "
                    "noise; write one MCAP recording per user with ground truth on /truth/*. The default is "
                    "the paper's layout: 15 users x 72 clips (24 type 1, 48 type 2), 3 users inconsistent. "
                    "The same seed gives byte-identical files. See datasets/synth/README.md.")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="folder for the recordings (<user>.mcap)")
    p.add_argument("--users", type=int, default=15, help="number of simulated users (default 15)")
    p.add_argument("--clips-per-user", type=int, default=72,
                   help="cues per user: the default protocol's first N (default all 72)")
    p.add_argument("--seed", type=int, default=0, help="seed of everything (default 0)")
    p.add_argument("--clips-out", metavar="DATASET", default=None,
                   help="also write the clip data set straight from the simulation (x: sensed 3D keypoints, "
                        "y: the handler's true box twist)")
    p.add_argument("--inconsistent", type=int, default=None, metavar="K",
                   help="number of inconsistent users (default: users / 5)")
    p.add_argument("--families", default=None, metavar="LIST",
                   help="style families the users cycle over, comma-separated; 'context' = remap, cross, "
                        "remap_rate, fingers (maps only the user's own clips reveal), 'all' = the default five and those "
                        "(default: mimic, mirror, wrist_only, pointing, rate)")
    p.add_argument("--processes", type=int, default=None, help="worker processes (default: CPU count)")
    p.add_argument("--no-viewer-topics", action="store_true",
                   help="leave out /hand/scene, /box/pose and box /tf (viewer-only topics; faster, smaller)")
    p.add_argument("--overwrite", action="store_true", help="replace recordings already in DIR")
