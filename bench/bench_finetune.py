"""Fine-tuning a released model against the release alone and against a training from scratch, on a lab's users.

On a data set the release did not see (for example users of a context family: the first release saw only
the five default families), it trains CCHP twice with the default recipe, one after the other:

- ``--init`` the release (``default``, or ``--release PATH``) for ``--steps`` steps;
- from scratch for ``--scratch-steps`` steps;

and prints each run's validation history (normalised MSE: each run's own normaliser, so compare each run's
curve with itself, and the runs by Table I) and wall time, then Table I (``cchp eval``'s, default
protocol) of the release alone, the fine-tuned and the scratch model on the split's test clips.
``--json FILE`` keeps all of it.

    .venv/bin/python bench/bench_finetune.py DATASET --split S [--steps 300] [--scratch-steps 1500] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", required=True)
    ap.add_argument("--release", default="default", help="the checkpoint to fine-tune (default: the release)")
    ap.add_argument("--steps", type=int, default=300, help="fine-tuning steps")
    ap.add_argument("--scratch-steps", type=int, default=1500, help="steps of the training from scratch")
    ap.add_argument("--val-every", type=int, default=25)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None, help="folder for the two checkpoints (default: not kept)")
    ap.add_argument("--json", default=None, help="write the histories, times and tables here")
    args = ap.parse_args()

    from cchp.checkpoint import load_model
    from cchp.checkpoint.release import resolve
    from cchp.data.split import load_split_data
    from cchp.evaluation.table import EvalConfig, run_table, table_text
    from cchp.training import train
    from cchp.training.recipe import resolve_config

    data = load_split_data(args.dataset, args.split)
    release = resolve(args.release)
    print(f"{args.threads} threads; load average {os.getloadavg()[0]:.1f}; {len(data.train)} train clips of "
          f"{len({c.user for c in data.train})} users")
    runs, models = {}, {"release": load_model(release)}
    for name, steps, init in (("fine-tuned", args.steps, release), ("scratch", args.scratch_steps, None)):
        flags = {"train": {"max_steps": steps, "val_every": args.val_every, "threads": args.threads},
                 "sampler": {}, "model": {}}
        cfg, row, recipe = resolve_config("cchp", None, None, flags, [])
        out = Path(args.out) / f"{name}.pt" if args.out else None
        t0 = time.monotonic()
        res = train(data, cfg, out, show_progress=False, row=row, recipe=recipe, init=init)
        runs[name] = {"seconds": time.monotonic() - t0, "steps": res.steps, "stopped": res.stopped,
                      "history": [{"step": h["step"], "val_mse": h["val_mse"], "seconds": h["seconds"]}
                                  for h in res.history], "load_after": os.getloadavg()[0]}
        models[name] = res.model
        curve = ", ".join(f"{h['step']}: {h['val_mse']:.3f}" for h in runs[name]["history"])
        print(f"{name}: {res.steps} steps in {runs[name]['seconds']:.0f} s ({res.stopped}; load average "
              f"{runs[name]['load_after']:.1f}); validation MSE {curve}")
    table, _, _ = run_table(models, data, EvalConfig(), args.dataset, args.split)
    print(table_text(table))
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs, "table": table}, indent=1))


if __name__ == "__main__":
    main()
