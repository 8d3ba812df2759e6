"""``cchp study``: the paper's user study with simulated users, CCHP-with-context vs motion cloning."""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import CommandTree, add_checkpoint, add_out
from cchp.core.errors import UsageError

EXAMPLE = """\
cchp study --checkpoint models/cchp.pt --users 10 --tasks 4 -o study-out
cchp study --checkpoint models/cchp.pt --checkpoint baseline=models/mc.pt -o study-out
cchp study --checkpoint mc-context --users 4 --tasks 2 --timeout 20 --json
cchp study --write-population -o pop-data   # then: cchp train pop-data --split population -o cchp.pt"""

#: ``--checkpoint mc-context`` (when no file of that name exists): motion cloning fitted on each user's own context
PER_USER_MC = "mc-context"


def register(tree: CommandTree) -> None:
    from cchp.model.contract import CONTEXT_CLIPS

    p = tree.command("study", _study, help="simulated user study: effort with a context policy vs motion cloning "
                     "(effort ratios with bootstrap CIs, paired t and Wilcoxon tests)", example=EXAMPLE)
    p.add_argument("--write-population", action="store_true",
                   help="only write the simulated population (the users MC is fitted on) to -o DIR as a clip data "
                        "set with split 'population', to train CCHP on, and exit")
    add_checkpoint(p, "PATH: the context policy under test (a CCHP/RANP checkpoint, or 'mc-context': motion "
                      "cloning fitted on each user's own context); baseline=PATH: the context-free baseline "
                      "(default: motion cloning fitted on other simulated users' cued clips)", repeat=True)
    p.add_argument("--users", type=int, default=10, help="simulated users (>= 2; the paper's claim needs >= 8)")
    p.add_argument("--tasks", type=int, default=4, help="target poses per user")
    p.add_argument("--seed", type=int, default=0, help="seed of the users, their tasks and their contexts")
    p.add_argument("--timeout", type=float, default=40.0, help="episode timeout (s)")
    p.add_argument("--context-clips", type=int, default=CONTEXT_CLIPS,
                   help=f"cued context clips per user (default {CONTEXT_CLIPS}, as everywhere; a five-minute "
                        "context has 32)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes that run the episodes (the result is the same for any number)")
    p.add_argument("--population-users", type=int, default=12, help="users in the population (72 cued clips each)")
    add_out(p, "output folder for study.json (default study-out); with --write-population, the data set folder",
            required=False, default="study-out")


def _checkpoints(args) -> tuple[str, str | None]:
    """(the policy under test, the baseline or None) from the ``--checkpoint`` entries."""
    test, baseline = [], []
    for entry in args.checkpoint or []:
        name, sep, path = entry.partition("=")
        if sep and name == "baseline":
            baseline.append(path)
        elif sep and name not in ("test",):
            raise UsageError(f"--checkpoint {entry}: the study takes PATH (the policy under test) or baseline=PATH")
        else:
            test.append(path if sep else entry)
    if len(test) != 1 or len(baseline) > 1:
        raise UsageError("the study takes one --checkpoint under test (a file or 'mc-context') and at most one "
                         "--checkpoint baseline=PATH")
    return test[0], (baseline[0] if baseline else None)


def _policies(args, cfg):
    from cchp.model import MotionCloning
    from cchp.checkpoint import load_model
    from cchp.sim.study import PerUserMotionCloning, population_clips

    test, baseline = _checkpoints(args)
    if test != PER_USER_MC or Path(test).exists():
        a = load_model(test)
        if not getattr(a, "uses_context", False):
            raise UsageError(f"{test} holds {a.name!r}, which uses no context; the study's policy under "
                             "test is a context model (cchp or ranp)")
    else:
        a = PerUserMotionCloning(cfg.rate_hz)
    b = load_model(baseline) if baseline else \
        MotionCloning.fit(population_clips(cfg, args.population_users), rate_hz=cfg.rate_hz)
    return {f"{a.name} (context)": (a, True), b.name: (b, False)}


def _text(doc: dict) -> str:
    from cchp.sim.study import METRICS

    s = doc["summary"]
    lines = [f"simulated user study: {doc['config']['n_users']} users x {doc['config']['n_tasks']} tasks "
             "(mean per user, 95% CI)"]
    for name, m in s["policies"].items():
        parts = [f"{k} {m[k]['mean']:.2f} [{m[k]['lo']:.2f}, {m[k]['hi']:.2f}]" for k in METRICS]
        parts.append(f"final error {m['final_err_cm']['mean']:.1f} cm / {m['final_err_deg']['mean']:.1f} deg")
        lines.append(f"  {name:>16}: " + ", ".join(parts) + f", success {100 * m['success_rate']:.0f}%")
    for k, t in s["paired_tests"].items():
        lines.append(f"  paired t-test {k}: t({t['df']:.0f}) = {t['statistic']:.2f}, p = {t['pvalue']:.3g}")
    lines += _ratio_lines(s)
    lines.append(f"  written: {doc['outputs']['study']}")
    return "\n".join(lines)


def _num(v, spec: str = ".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def _ratio_lines(s: dict) -> list[str]:
    """The effort ratios of the policy under test to the baseline, one line a metric (see docs/study.md)."""
    ratios = s.get("effort_ratios", {})
    if not ratios:
        return []
    first = next(iter(ratios.values()))
    lines = [f"  effort ratio {first['a']} / {first['b']} (ratio of means [95% CI, bootstrap over users]; "
             f"geometric mean of the pair ratios; paired tests over users), {s['pairs_both_succeeded']} of "
             f"{s['pairs']} pairs both succeeded:"]
    for k, r in ratios.items():
        t, w = r["ttest"], r["wilcoxon"]
        lo, hi = r["ci"]
        lines.append(f"    {k:>18}: {_num(r['ratio'])} [{_num(lo)}, {_num(hi)}], geometric mean {_num(r['geomean'])}; "
                     f"t({t['df']:.0f}) = {_num(t['statistic'])}, p = {_num(t['pvalue'], '.3g')}; "
                     f"Wilcoxon W = {_num(w['statistic'], '.1f')}, p = {_num(w['pvalue'], '.3g')}")
    return lines


def _study(args: argparse.Namespace) -> int:
    import json

    from cchp.core.files import atomic_write_json
    from cchp.core.console import emit, progress, to_json
    from cchp.sim.study import StudyConfig, run_study, write_population

    cfg = StudyConfig(n_users=args.users, n_tasks=args.tasks, seed=args.seed, timeout_s=args.timeout,
                      n_context=args.context_clips)
    if args.population_users < 1 or args.workers < 1:
        raise UsageError("--population-users and --workers must be >= 1")
    if args.write_population:
        path = write_population(args.out, cfg, args.population_users)
        emit({"dataset": str(path), "split": "population"}, args.json,
             lambda d: f"wrote {d['dataset']} (split '{d['split']}'); train with: cchp train {d['dataset']} "
                       "--split population --model cchp -o cchp.pt")
        return 0
    doc = run_study(_policies(args, cfg), cfg, progress=progress, workers=args.workers)
    test, baseline = _checkpoints(args)
    doc["checkpoints"] = {"test": test, "baseline": baseline or f"motion cloning fitted on {args.population_users} "
                                                                  "population users' cued clips"}
    out = Path(args.out)
    doc["outputs"] = {"study": str(out / "study.json")}
    atomic_write_json(out / "study.json", json.loads(to_json(doc)))
    emit(doc, args.json, _text)
    return 0
