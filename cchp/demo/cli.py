"""`cchp demo`: the whole pipeline on simulated users, with a report (what `make demo` runs)."""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    from cchp.core.files import atomic_write_bytes
    from cchp.core.console import emit, log, to_json
    from cchp.demo.config import QUICK, DemoConfig
    from cchp.demo.report import render_html, results
    from cchp.demo.runner import RunContext, run_stages
    from cchp.demo.stages import STAGES

    base = QUICK if args.quick else DemoConfig()
    cfg = replace(base, seed=base.seed if args.seed is None else args.seed)
    out = Path(args.out).resolve()
    if out.exists() and not out.is_dir():
        from cchp.core.errors import UsageError

        raise UsageError(f"-o {out} is a file; give a folder for the demo's outputs")
    if args.restart and out.exists():
        import shutil

        shutil.rmtree(out)
    workers = args.workers if args.workers is not None else 1 if args.quick else DEFAULT_WORKERS
    if workers < 1:
        from cchp.core.errors import UsageError

        raise UsageError("--workers must be >= 1")
    from cchp.demo.runner import compute_threads

    compute_threads(cfg.threads)  # every stage computes with the demo's threads, here as in a worker
    ctx = RunContext(out=out, config=cfg.to_dict() | {"quick": bool(args.quick)}, workers=workers)
    t0 = time.perf_counter()
    run_stages(STAGES, ctx)
    res = results(ctx, time.perf_counter() - t0)
    atomic_write_bytes(out / "results.json", (to_json(res) + "\n").encode())
    atomic_write_bytes(out / "report.html", render_html(ctx, res).encode())
    art = {k: str(out / v) if (out / v).exists() else v for k, v in res["artifacts"].items()}  # a release name stays a name
    how = {"recording": "Foxglove: open the file (File > Open local file)",
           "rerun": f"rerun {art['rerun']}",
           "checkpoint": f"cchp run --checkpoint {art['checkpoint']} {art['recording']} --context "
                         f"{out / 'derive' / 'data'} --user {ctx.summary('run')['user']}",
           "sim_mcap": "Foxglove: open the file (joint states, link transforms, box)",
           "report": f"python3 -m webbrowser file://{art['report']}"}
    from cchp.demo.report import claims_lead

    summary = {"out": str(out), "results": str(out / "results.json"), "artifacts": art, "open_with": how,
               "claims": claims_lead(res["claims"]), "claims_not_met": [c["line"] for c in res["claims"]["claims"]
                                                                         if c["met"] is False],
               "wall_s": res["provenance"]["wall_total_s"], "wall_this_run_s": res["provenance"]["wall_this_run_s"]}

    def text(s: dict) -> str:
        lines = [f"demo finished: pipeline {s['wall_s']:.0f} s (this run {s['wall_this_run_s']:.0f} s); "
                 f"results in {s['results']}", f"  claims: {s['claims']}"]
        lines += [f"  {k:10s} {v}\n             open: {how[k]}" for k, v in s["artifacts"].items()]
        return "\n".join(lines)

    log("")
    emit(summary, args.json, text)
    return 0


#: the demo's default processes: the cores, at most two (its stages pair up, its study and trainings halve)
DEFAULT_WORKERS = max(1, min(2, os.cpu_count() or 1))


def register(tree) -> None:
    from cchp.core.commands import add_out
    from cchp.demo.config import DemoConfig

    p = tree.command("demo", _demo, help="run the whole pipeline on simulated users and write a report",
                     example="cchp demo -o demo-out\ncchp demo --quick -o /tmp/demo-quick --json",
                     description="Simulated users -> MCAP recordings -> annotate derive -> quality vet -> "
                                 "datasets split -> Table I of the released models on these new users -> short "
                                 "trainings of MC, LSTM, RANP, CCHP that prove the pipeline -> their Table I -> "
                                 "released CCHP on the simulated Gen3 + user study -> new-user context -> online run "
                                 "-> rerun export; writes OUT/report.html and OUT/results.json. A killed demo "
                                 "resumes at the first unfinished stage when run again with the same options.")
    add_out(p, "output folder (default demo-out)", required=False, default="demo-out")
    p.add_argument("--quick", action="store_true", help="tiny sizes: the same pipeline in about 2 minutes")
    p.add_argument("--seed", type=int, default=None,
                   help=f"seed of the whole run (default {DemoConfig.seed}: users the released models never saw)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes the demo runs at once (default: this machine's cores, at most 2; with --quick 1, "
                        "its stages being too small to pay for starting workers); the outputs are the same for "
                        "any number")
    p.add_argument("--restart", action="store_true", help="delete the -o folder first instead of resuming")
