"""CPU time of one CCHP training step (loss + backward) against the model code of another git revision.

Loads ``cchp/model.py`` as it is now and as it was at ``--against`` (``git
show REV:cchp/model.py``) side by side, gives both the same weights and the
same batch of the data set, and prints for p_TF 0.9, 0.45 and 0.0 the best
of ``--repeats`` process-time runs of each, their ratio, whether the losses
are equal and how far the gradients are apart (largest relative difference
over the parameters). Same process, same batch: the ratio holds on a noisy
machine, the absolute times do not (``bench/bench_train.py`` gives those).

Only ``cchp/model.py`` comes from ``--against``: for revisions since round 6,
whose model imports ``cchp.recurrence`` and ``cchp.teacher``, both sides run
this tree's versions of those, so the comparison says little; use
``bench/bench_step.py``, which checks out the whole package, for them.

    .venv/bin/python bench/bench_loss_step.py DATASET [--split paper] [--against c2a769f] [--repeats 3]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def old_model_module(rev: str):
    """``cchp/model.py`` at git revision ``rev``, imported as a module of its own."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:cchp/model.py"], check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "model_at_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("model_at_rev", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["model_at_rev"] = mod
    spec.loader.exec_module(mod)
    return mod


def step(net, batch, p_tf: float):
    """(process seconds, loss, gradients) of one loss + backward."""
    import torch

    net.zero_grad(set_to_none=True)
    t0 = time.process_time()
    loss, _ = net.loss(batch, p_tf, torch.Generator().manual_seed(1))
    loss.backward()
    return time.process_time() - t0, loss.detach(), [p.grad.clone() for p in net.parameters()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--against", default="c2a769f", help="git revision of the reference model code")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    import torch

    import cchp.model as new
    from cchp.data import ContextSampler, Normaliser, SamplerConfig, load_split_data

    torch.set_num_threads(1)
    old = old_model_module(args.against)
    data = load_split_data(args.dataset, args.split)
    batch = ContextSampler(data.train, data.train, Normaliser.fit(data.train), SamplerConfig(), seed=0).batch()
    torch.manual_seed(0)
    net_new = new.CCHPNet(new.CCHPConfig())
    net_old = old.CCHPNet(old.CCHPConfig())
    net_old.load_state_dict(net_new.state_dict())
    print(f"batch: {tuple(batch['feat'].shape)} targets, {tuple(batch['pool_feat'].shape)} pool; "
          f"against {args.against}; load average {os.getloadavg()[0]:.1f}")
    for p_tf in (0.9, 0.45, 0.0):
        best = {"old": float("inf"), "new": float("inf")}
        for _ in range(args.repeats):
            t_old, l_old, g_old = step(net_old, batch, p_tf)
            t_new, l_new, g_new = step(net_new, batch, p_tf)
            best["old"], best["new"] = min(best["old"], t_old), min(best["new"], t_new)
        rel = max(float((a - b).abs().max() / a.abs().max().clamp_min(1e-12)) for a, b in zip(g_old, g_new))
        print(f"p_TF {p_tf:4.2f}: {args.against} {best['old']:.3f} s, now {best['new']:.3f} s, "
              f"ratio {best['old'] / best['new']:.2f}; loss equal: {bool(torch.equal(l_old, l_new))}, "
              f"gradients max rel diff {rel:.1e}")


if __name__ == "__main__":
    main()
