"""The demo's stages: each one runs the same `cchp` command a lab types, on the demo's data.

A stage calls :func:`cchp.cli.main` with the command's arguments (so the
demo exercises exactly the command-line code path) and reads back the files
that command wrote. Paths in summaries are relative to the output root.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from cchp.demo.runner import RunContext, Stage
from cchp.core.errors import DataError

SPLIT = "paper"


def cli(*argv: str | Path | int | float) -> None:
    """Run one `cchp` command in-process; a non-zero exit becomes a DataError (its line already printed)."""
    from cchp.cli import main

    args = [str(a) for a in argv]
    code = main(args)
    if code != 0:
        raise DataError(f"`cchp {' '.join(args[:2])}` exited with {code}")


def _rel(ctx: RunContext, path: Path) -> str:
    return str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path)


def _final(ctx: RunContext, work: Path, path: Path) -> str:
    """Where ``path`` (inside the stage's partial folder) will be once the stage is done."""
    return str(Path(work.name.strip(".").removesuffix(".partial")) / path.relative_to(work))


def dataset_dir(ctx: RunContext) -> Path:
    return ctx.path("derive") / "data"


def synth(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    cli("datasets", "synth", "--users", c["users"], "--clips-per-user", c["clips_per_user"], "--seed", c["seed"],
        "--inconsistent", c["inconsistent"], "-o", work / "recordings")
    recs = sorted((work / "recordings").glob("*.mcap"))
    if not recs:
        raise DataError("the synthesiser wrote no recordings")
    from collect import open_recording
    from collect.streams import read_truth_style

    truth = {}
    for p in recs:
        style = read_truth_style(open_recording(p)) or {}
        truth[p.stem] = {k: style.get(k) for k in ("family", "consistent", "lag_s")}
    return {"recordings": [_final(ctx, work, p) for p in recs], "truth": truth}


def derive(ctx: RunContext, work: Path) -> dict:
    recs = [ctx.out / r for r in ctx.summary("synth")["recordings"]]
    cli("annotate", "derive", *recs, "-o", work / "data")
    from annotate.dataset import ClipDataset

    ds = ClipDataset(work / "data")
    return {"clips": len(ds), "users": ds.user_ids(), "dataset": _final(ctx, work, work / "data")}


def vet(ctx: RunContext, work: Path) -> dict:
    data = dataset_dir(ctx)
    cli("quality", "vet", data, "--html", work / "vetting.html")
    doc = json.loads((data / "vetting.json").read_text())
    users = {u: {"status": v.get("status"), "p_value": v.get("p_value"), "redo_clips": v.get("redo_clips", [])}
             for u, v in doc["users"].items()}
    return {"users": users, "accepted": doc.get("accepted_users", []), "rejected": doc.get("rejected_users", []),
            "html": _final(ctx, work, work / "vetting.html")}


def split(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    data = dataset_dir(ctx)
    cli("datasets", "split", data, "--name", SPLIT, "--seed", c["seed"], "--in-sample", c["in_sample"],
        "--out-sample", c["out_sample"])
    doc = json.loads((data / "splits" / f"{SPLIT}.json").read_text())
    return {"in_sample_users": doc["in_sample_users"], "out_sample_users": doc["out_sample_users"],
            "n_train": len(doc["train"]), "n_test_in_sample": len(doc["test_in_sample"]),
            "n_test_out_sample": len(doc["test_out_sample"])}


def train(ctx: RunContext, work: Path) -> dict:
    """The short trainings, ``ctx.workers`` at a time (each in its own process, its output in
    ``models/ROW.log``), the longest first; their validation histories prove that each one learns."""
    c = ctx.config
    models = work / "models"
    models.mkdir()
    runs = [("cchp", ["--model", "cchp"], c["train_steps"]), ("ranp", ["--model", "ranp"], c["train_steps"]),
            ("lstm", ["--model", "lstm"], c["train_steps"]), ("mc", ["--model", "mc"], 0)]
    runs += [(f"cchp_{a}", ["--model", "cchp", "--recipe", a], c["ablation_steps"]) for a in c["ablations"]]
    jobs = []
    for row, extra, steps in runs:
        sizes = ["--steps", steps, "--batch-size", c["batch_size"], "--context-clips", c["context_clips"],
                 "--val-every", c["val_every"]] if steps else []
        jobs.append((row, ["train", dataset_dir(ctx), "--split", SPLIT, *extra, "-o", models / f"{row}.pt",
                           "--seed", c["seed"], "--threads", c["threads"], *sizes], models / f"{row}.log"))
    walls = dict(zip([r for r, _, _ in runs], _map_logged(jobs, ctx.workers, c["threads"])))
    order = ["mc", "lstm", "ranp", "cchp"] + [r for r, _, _ in runs[4:]]  # Table I's row order
    return {"models": _final(ctx, work, models), "rows": order, "wall_s": {r: walls[r] for r in order},
            "validation": {r: _val_history(models / f"{r}.pt") for r in order}}


def _logged_cli(job: tuple) -> float:
    """One `cchp` command with its output in a log file, the log's last line echoed; its wall time (s)."""
    import contextlib

    row, argv, log_path = job
    t0 = time.perf_counter()
    with open(log_path, "w") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        try:
            cli(*argv)
        except DataError as e:
            raise DataError(f"{e} (its output: {log_path})") from None
    lines = Path(log_path).read_text().splitlines()
    from cchp.core.console import log

    log(f"    {lines[-1] if lines else row}")
    return round(time.perf_counter() - t0, 2)


def _map_logged(jobs: list[tuple], workers: int, threads: int | None) -> list[float]:
    """:func:`_logged_cli` of each job, in order: here, or ``workers`` at a time in spawned processes that
    compute with ``threads`` (:func:`cchp.demo.runner.compute_threads`)."""
    if workers <= 1 or len(jobs) < 2:
        return [_logged_cli(j) for j in jobs]
    from cchp.core.workers import spawn_pool
    from cchp.demo.runner import compute_threads

    with spawn_pool(min(workers, len(jobs)), compute_threads, (threads,)) as pool:
        return pool.map(_logged_cli, jobs, chunksize=1)


def _val_history(path: Path) -> list[list[float]]:
    """[[step, validation MSE], ...] of a trained checkpoint (empty for a fitted model)."""
    from cchp.checkpoint import read

    doc = read(path)
    hist = (doc.get("train_state") or {}).get("history") or []
    return [[int(h["step"]), float(h["val_mse"])] for h in hist if h.get("val_mse") is not None]


RELEASED = "released"  # the models shipped with the package (cchp.checkpoint.release)


def evaluate_release(ctx: RunContext, work: Path) -> dict:
    """Table I of the released models on this run's users, whom the release never saw (a new seed)."""
    from cchp import release_index as index

    c = ctx.config
    extra = ["--max-targets", c["release_max_targets"]] if c["release_max_targets"] else []
    cli("eval", dataset_dir(ctx), "--split", SPLIT, "--checkpoint", RELEASED, "--out", work, "--seed", c["seed"],
        "--threads", c["threads"], *extra)
    table = json.loads((work / "table.json").read_text())
    figures = sorted(_final(ctx, work, p) for p in work.glob("*.png"))
    rel = index()
    return {"table": table, "figures": figures, "models": RELEASED,
            "release": {"name": rel.get("release") or "v1", "generator": rel["dataset"]["generator"],
                        "models": {r: {k: m.get(k) for k in ("content_sha256", "steps", "train_wall_s")}
                                   for r, m in rel["models"].items()}}}


def evaluate(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    models = ctx.out / ctx.summary("train")["models"]
    extra = ["--max-targets", c["eval_max_targets"]] if c["eval_max_targets"] else []
    cli("eval", dataset_dir(ctx), "--split", SPLIT, "--checkpoint", models, "--out", work, "--seed", c["seed"],
        "--context-clips", c["context_clips"], "--threads", c["threads"], *extra)
    table = json.loads((work / "table.json").read_text())
    figures = sorted(_final(ctx, work, p) for p in work.glob("*.png"))
    return {"table": table, "figures": figures}


def paired(ctx: RunContext, work: Path) -> dict:
    """The released models on Table I's own targets, clip by clip (:mod:`cchp.demo.paired`): ``cchp eval``'s
    computation (:func:`cchp.run_table`) at Table I's context size with the five-minute New-user column, the
    context models' again at the five-minute size, the lab ridge's Matching and Noisy at Table I's size
    (:mod:`cchp.demo.ridge`), each Matching target's cumulative rotation error: what the claims' intervals and
    the noise criterion read. Summed, the sums are eval_release's Table I cells."""
    from dataclasses import replace

    from cchp import EvalConfig, load_model, load_split_data, release_index, run_table
    from cchp.demo import ridge
    from cchp.demo.paired import per_target

    c = ctx.config
    data = load_split_data(dataset_dir(ctx), SPLIT)
    models = {row: load_model(f"{row}-default") for row in release_index()["models"]}
    cfg = EvalConfig(seed=c["seed"], max_targets=c["release_max_targets"])  # as eval_release's `cchp eval`
    _, cases, preds = run_table(models, data, cfg, str(dataset_dir(ctx)), SPLIT)
    k, k_long = cfg.context_clips, cfg.long_context_clips
    at_k = per_target(cases, preds, ("matching", "mis_motion", "new_user", "noisy"), cumulative=True)
    sizes = {str(k): at_k}
    if k_long:  # Matching and Noisy again, at the five-minute size (only those targets: the same draws)
        only = replace(data, test_in=[t for t in data.test_in if t.id in data.matching], test_out=[])
        with_context = {r: m for r, m in models.items() if m.uses_context}
        long_cfg = replace(cfg, context_clips=k_long, long_context_clips=None)
        _, cases_l, preds_l = run_table(with_context, only, long_cfg, str(dataset_dir(ctx)), SPLIT)
        sizes[str(k_long)] = per_target(cases_l, preds_l, ("matching", "noisy"), cumulative=False)
        sizes[str(k_long)]["new_user"] = per_target(cases, preds, ("new_user_long",), cumulative=False)["new_user_long"]
        for setting, doc in sizes[str(k_long)].items():  # a context-free model reads no context: k's figures
            doc["sums"].update({r: at_k[setting]["sums"][r] for r in models if r not in with_context})
    train = {u: [t for t in data.train if t.user == u] for u in sorted({t.user for t in data.test_in})}
    lams = ridge.strengths(train, k, c["seed"])
    at_k["matching"]["sums"]["ridge"], at_k["noisy"]["sums"]["ridge"] = ridge.score(cases["matching"],
                                                                                    cases["noisy"], lams)
    families = {u: t.get("family") for u, t in ctx.summary("synth")["truth"].items()}
    return {"models": RELEASED, "sizes": sizes, "families": families,
            "ridge": {"lambda_trans": lams[0], "lambda_rot": lams[1], "context_clips": k}}


def validate(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    out = {}
    for row in ("cchp", "mc"):
        cli("validate", dataset_dir(ctx), "--split", SPLIT, "--subset", "test_in_sample", "--checkpoint",
            f"{row}-default", "--limit", c["validate_clips"], "--context-clips", c["release_context_clips"],
            "-o", work / row)
        report = json.loads((work / row / "report.json").read_text())
        out[row] = {"summary": report.get("summary", {}),
                    "figures": sorted(_final(ctx, work, p) for p in (work / row).glob("*.png")),
                    "mcap": _final(ctx, work, work / row / "sim.mcap")}
    return out


def study(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    from cchp.demo.runner import compute_threads

    compute_threads(c["threads"])  # the study has no --threads: its workers take this process's torch threads
    cli("study", "--checkpoint", "cchp-default", "--checkpoint", "baseline=mc-default",
        "--users", c["study_users"], "--tasks", c["study_tasks"], "--timeout", c["study_timeout_s"],
        "--seed", c["seed"], "--context-clips", c["study_context_clips"], "--workers", ctx.workers, "-o", work)
    doc = json.loads((work / "study.json").read_text())
    doc["about"] = (f"released CCHP (cchp-default, {c['study_context_clips']}-clip context) vs released MC "
                    "(mc-default)")
    return doc


def context(ctx: RunContext, work: Path) -> dict:
    c = ctx.config
    t0 = time.perf_counter()
    cli("context", "new-user", "--simulate", "--sim-seed", c["seed"] + 101, "--user", "NEW01",
        "-o", work / "context")
    wall = time.perf_counter() - t0
    vet_doc = json.loads((work / "context" / "vetting.json").read_text())
    from annotate.dataset import ClipDataset

    ds = ClipDataset(work / "context")
    return {"context": _final(ctx, work, work / "context"), "clips": len(ds), "wall_s": round(wall, 2),
            "users": {u: {k: v.get(k) for k in ("status", "p_value", "redo_clips")}
                      for u, v in vet_doc.get("users", {}).items()}}


def run_policy(ctx: RunContext, work: Path) -> dict:
    """The online policy on a replayed out-sample recording, context = that user's other clips."""
    from annotate.dataset import ClipDataset
    from cchp.checkpoint import load_model
    from cchp.policy.assemble import UserContext, build_policy
    from collect.streams import read_hand3d

    user = ctx.summary("split")["out_sample_users"][0]
    rec = next(ctx.out / r for r in ctx.summary("synth")["recordings"] if Path(r).stem == user)
    ds = ClipDataset(dataset_dir(ctx))
    context_clips = [(cl.x, cl.y) for cl in ds.clips(ds.ids_of(user)[:ctx.config["release_context_clips"]])]
    policy = build_policy(load_model("cchp-default"), UserContext(context_clips, ds.rate_hz, user))
    t_ns, xyz, _ = read_hand3d(rec)
    if len(t_ns) == 0:
        raise DataError(f"{rec} has no hand keypoints")
    twists = np.zeros((len(t_ns), 6), np.float32)
    lat = np.zeros(len(t_ns))
    for i, (t, frame) in enumerate(zip(t_ns, xyz)):
        t0 = time.perf_counter()
        twists[i] = policy.step(frame, t_s=int(t) * 1e-9)
        lat[i] = time.perf_counter() - t0
    np.savez_compressed(work / "twists.npz", t_ns=t_ns, twist=twists)
    return {"recording": _rel(ctx, rec), "user": user, "frames": int(len(t_ns)), "checkpoint": "cchp-default",
            "step_ms": {"p50": float(np.percentile(lat, 50) * 1e3), "p99": float(np.percentile(lat, 99) * 1e3),
                        "max": float(lat.max() * 1e3)},
            "max_abs_twist": np.abs(twists).max(axis=0).tolist(),
            "twists": _final(ctx, work, work / "twists.npz")}


def export(ctx: RunContext, work: Path) -> dict:
    rec = ctx.out / ctx.summary("run")["recording"]
    cli("annotate", "export-rerun", rec, "-o", work / f"{rec.stem}.rrd")
    return {"rrd": _final(ctx, work, work / f"{rec.stem}.rrd"), "recording": _rel(ctx, rec)}


#: the stages in priority order: each ``alone`` one right after its inputs (nothing runs beside it), the
#: one-process stages after them, two at a time with two workers
STAGES: list[Stage] = [
    Stage("synth", "simulated users -> MCAP recordings (cchp datasets synth)", synth, alone=True),
    Stage("derive", "recordings -> clip data set (cchp annotate derive)", derive, ("synth",), alone=True),
    Stage("vet", "consistency vetting (cchp quality vet)", vet, ("derive",)),
    Stage("split", "per-user split (cchp datasets split)", split, ("vet",)),
    Stage("train", "short trainings of MC, LSTM, RANP, CCHP that prove the pipeline (cchp train)", train,
          ("split",), alone=True),
    Stage("study", "simulated user study, released CCHP vs MC (cchp study)", study, ("split",), alone=True),
    Stage("eval_release", "Table I of the released models on these new users (cchp eval --checkpoint released)",
          evaluate_release, ("split",)),
    Stage("paired", "the released models and a lab ridge on Table I's targets, clip by clip: the claims' intervals",
          paired, ("split", "synth")),
    Stage("eval", "Table I of the short trainings (cchp eval)", evaluate, ("train",)),
    Stage("validate", "released CCHP and MC replayed on the simulated Gen3 (cchp validate)", validate, ("split",)),
    Stage("context", "five-minute new-user context (cchp context new-user)", context, ()),
    Stage("run", "released CCHP online on a replayed recording (cchp run)", run_policy, ("split", "synth")),
    Stage("export", "rerun export (cchp annotate export-rerun)", export, ("run",)),
]
