"""Commands of the quality stage: ``cchp quality vet``, ``cchp datasets split``, ``cchp context new-user``.

Heavy imports (numpy, dtaidistance, matplotlib) happen inside the handlers.
"""

from __future__ import annotations

import argparse
import logging

from cchp.cli import CommandTree
from cchp.errors import UsageError

# literal copies of quality.dtw's constants (no numpy import while building the parser; a test keeps them equal)
DEFAULT_KEYPOINTS = (0, 4, 8, 12, 16, 20)
ORIGINS = ("world", "clip_start", "wrist")
NAN_POLICIES = ("interpolate", "drop")


def _int_list(text: str, what: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as e:
        raise UsageError(f"{what} must be comma-separated integers, e.g. 0,4,8,12,16,20") from e


def _vet_config(args: argparse.Namespace):
    from quality.dtw import FeatureConfig
    from quality.vet import VetConfig

    feats = FeatureConfig(keypoints=_int_list(args.keypoints, "--keypoints"), origin=args.origin,
                          velocity=args.velocity, frame_step=args.frame_step)
    return VetConfig(alpha=args.alpha, features=feats, window=args.window, nan_policy=args.nan_policy,
                     max_nan_fraction=args.max_nan_fraction, redo_ratio=args.redo_ratio)


def add_vet_options(p: argparse.ArgumentParser) -> None:
    """The vetting settings shared by ``quality vet`` and ``context new-user``."""
    p.add_argument("--alpha", type=float, default=1e-4, help="accept a user at p < ALPHA (default 1e-4)")
    p.add_argument("--keypoints", default=",".join(map(str, DEFAULT_KEYPOINTS)),
                   help="keypoint indices compared by DTW (default wrist + fingertips)")
    p.add_argument("--origin", choices=ORIGINS, default="clip_start",
                   help="positions relative to: world, the clip's first wrist (default), or each frame's wrist")
    p.add_argument("--velocity", action="store_true", help="also compare keypoint velocities")
    p.add_argument("--frame-step", type=int, default=2,
                   help="compare every N-th frame (default 2: 30 Hz clips at 15 Hz; 1 = every frame)")
    p.add_argument("--window", type=int, default=None, help="Sakoe-Chiba band in frames (default: exact DTW)")
    p.add_argument("--nan-policy", choices=NAN_POLICIES, default="interpolate",
                   help="missing keypoints: interpolate over time (default) or drop the frames")
    p.add_argument("--max-nan-fraction", type=float, default=0.5,
                   help="exclude clips with more missing keypoint values than this (default 0.5)")
    p.add_argument("--redo-ratio", type=float, default=0.75,
                   help="name a clip for redo when its nearest same-motion clip is this far, relative to the "
                        "user's median different-motion distance (default 0.75)")


def _vet(args: argparse.Namespace) -> int:
    from annotate.dataset import ClipDataset
    from cchp.console import emit, log, progress
    from quality.report import format_table, write_html
    from quality.vetting import vet_dataset, write_vetting

    logging.getLogger("be.kuleuven.dtai.distance").setLevel(logging.WARNING)  # its per-call INFO lines
    cfg = _vet_config(args)
    ds = ClipDataset(args.dataset)
    users = [u for u in args.users.split(",") if u] if args.users else None
    report = vet_dataset(ds, cfg, users=users, wrap=lambda it: progress(it, "vetting", unit="user"))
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
    from cchp.console import emit
    from quality.splits import SplitConfig, make_split

    ds = ClipDataset(args.dataset)
    cfg = SplitConfig(name=args.name, seed=args.seed, n_in_sample=args.in_sample, n_out_sample=args.out_sample,
                      include_rejected=args.include_rejected)
    split = make_split(ds, cfg)
    path = None if args.dry_run else ds.save_split(split)
    summary = {"split_file": None if path is None else str(path), "name": split.name, "seed": split.seed,
               "in_sample_users": list(split.in_sample_users), "out_sample_users": list(split.out_sample_users),
               "n_train": len(split.train), "n_test_in_sample": len(split.test_in_sample),
               "n_test_out_sample": len(split.test_out_sample), "n_matching": len(split.extra["matching"]),
               "n_mis_motion": len(split.extra["mis_motion"]), "excluded_users": split.extra["excluded_users"]}

    def text(s: dict) -> str:
        lines = [f"split {s['name']} (seed {s['seed']}): in-sample {', '.join(s['in_sample_users'])}; "
                 f"out-sample {', '.join(s['out_sample_users'])}",
                 f"train {s['n_train']} clips, test in-sample {s['n_test_in_sample']} "
                 f"({s['n_matching']} matching, {s['n_mis_motion']} mis-motion), "
                 f"test out-sample {s['n_test_out_sample']}"]
        lines += [f"excluded {u}: {r}" for u, r in s["excluded_users"].items()]
        lines.append(f"written to {s['split_file']}" if s["split_file"] else "dry run: nothing written")
        return "\n".join(lines)

    emit(summary, args.json, text)
    return 0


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
                             "cchp datasets split data/synth15 --name s1 --seed 1 --in-sample 8 --out-sample 4")
    p.add_argument("dataset", metavar="DATASET", help="clip data set folder (with manifest.json)")
    p.add_argument("--name", default="paper", help="split name: written to DATASET/splits/NAME.json")
    p.add_argument("--seed", type=int, default=0, help="seed for the user draw and the clip split")
    p.add_argument("--in-sample", type=int, default=10, help="number of in-sample users (default 10)")
    p.add_argument("--out-sample", type=int, default=5, help="number of out-sample users (default 5)")
    p.add_argument("--include-rejected", action="store_true",
                   help="also use users that vetting rejected (default: excluded)")
    p.add_argument("--dry-run", action="store_true", help="print the split without writing it")
