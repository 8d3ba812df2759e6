"""What a synthetic data set lets any model reach in Table I's translation cells, from the generator's truth.

A consistent synthetic user still improvises now and then: each clip is
performed with the user's own mapping with probability ``consistency``
(0.9-1.0 for consistent users, ``collect.synth.users``), otherwise with a
random signed axis permutation and other gains, while the handler moves
the box as cued (as in the paper, where the handler knows the cued
motion). On an improvised clip the hand says nothing about which axes the
box moves along, so the best prediction there is about zero twist. This
script re-runs each user's gesture draw (deterministic for the generator
seed, no sensing) to find the improvised clips, then, for each Table I
setting with the contexts ``cchp eval`` uses:

- ``improvised``: target clips performed with an improvised mapping;
- ``floor``: the translational RMSE (cm/s) of a model that is exact on every
  own-mapping clip and predicts zero on the improvised ones;
- ``own error for T``: the RMSE a model would need on the own-mapping clips
  to reach a total of T cm/s (``--target``, default 2.11: half of motion
  cloning's New-user error on the 15-user set of seed 0, docs/model.md);
- ``uncovered``: own-mapping targets with a translation axis (tx, ty, tz in
  the label) that no context clip's label has, so the context cannot show
  this user's map for it.

With ``--checkpoint`` it also splits a trained model's translational RMSE
(cm/s, the Table I metric) over those groups: own-mapping targets whose
axes the context covers, own-mapping targets it does not cover, and the
improvised ones (zero twist's beside each, in brackets); and the error
the covered targets would need for a total of ``--target``, with the other
groups left at the model's errors or at zero twist's.

    .venv/bin/python bench/bench_floor.py data/synth15 --seed 0   # the data set of `cchp datasets synth --seed 0`
    .venv/bin/python bench/bench_floor.py data/synth15 --seed 0 --checkpoint models/cchp.pt
"""

from __future__ import annotations

import argparse
import functools
import re
import sys
from dataclasses import dataclass

import numpy as np

from annotate.dataset import ClipDataset
from cchp.data.split import load_split_data
from cchp.core.errors import DataError, UsageError
from cchp.evaluation.table import SETTINGS, EvalConfig, cases
from collect.synth.generate import GeneratorConfig
from collect.synth.motions import session_timeline
from collect.synth.users import SimulatedUser, sample_users


@dataclass(frozen=True)
class Generator:
    """The `cchp datasets synth` arguments that made a data set's users: ``--seed``, ``--users``,
    ``--inconsistent`` (None: its default) and ``--families`` (None: the default five)."""

    seed: int
    n_users: int = 15
    n_inconsistent: int | None = None
    families: tuple[str, ...] | None = None

    def users(self) -> list:
        return sample_users(self.n_users, self.seed, self.n_inconsistent, self.families)


def add_generator_args(ap: argparse.ArgumentParser, seed_required: bool) -> None:
    """The generator's arguments, as `cchp datasets synth` takes them (a derived data set records only the
    seed's handler delays, which :func:`check_generator` compares)."""
    ap.add_argument("--seed", type=int, required=seed_required, default=None,
                    help="the generator seed the recordings were made with")
    ap.add_argument("--users", type=int, default=15, help="the generator's --users")
    ap.add_argument("--inconsistent", type=int, default=None, help="the generator's --inconsistent (default: its own)")
    ap.add_argument("--families", default=None, help="the generator's --families (default: its own)")


def generator_of(args: argparse.Namespace) -> Generator | None:
    """The :class:`Generator` of parsed :func:`add_generator_args` arguments (None without ``--seed``)."""
    from annotate.cli_synth import parse_families

    if args.seed is None:
        return None
    return Generator(args.seed, args.users, args.inconsistent, parse_families(args.families))


@functools.lru_cache(maxsize=4)
def own_mapping_cues(gen: Generator) -> dict[str, list[bool]]:
    """Per user, per cue: performed with the user's own mapping (True) or improvised (False); kept per
    generator (bench_context asks for it for the new users, the lab's users and the in-sample users)."""
    cfg = GeneratorConfig(gen.n_users, 72, gen.seed)
    tl = session_timeline(cfg.protocol(), rate_hz=cfg.sensing.fps)
    cut = [int(round(w.countdown_s * tl.rate_hz)) for w in tl.cues] + [len(tl.t)]
    out = {}
    for spec in gen.users():
        hand = SimulatedUser(spec, seed=gen.seed).perform(tl.t, tl.intent, list(zip(cut[:-1], cut[1:])))
        out[spec.id] = [bool(v.own) for v in hand.variants]
    return out


def check_generator(users: dict, seed: int, n_users: int) -> None:
    """Refuse a ``--seed`` / ``--users`` that did not make this data set's users (``users``: the
    manifest's user facts). Each handler's reaction delay is drawn from the seed: a data set made
    straight from the simulation records it (``handler_delay_s``); a derived one has the annotate
    step's estimate of it (``lag_s``, off by about 0.005 s in the median)."""
    from collect.synth.handler import sample_handler

    truth = {f"U{i + 1:02d}": sample_handler(np.random.default_rng([seed, 29, i])).delay_s for i in range(n_users)}
    diffs = [abs(float(f.get("handler_delay_s", f.get("lag_s"))) - truth[u]) for u, f in users.items()
             if u in truth and f.get("handler_delay_s", f.get("lag_s")) is not None]
    if diffs and float(np.median(diffs)) > 0.015:  # the right seed: about 0.005 s; others 0.035-0.07
        raise DataError(f"the users' handler delays do not match the generator's {n_users} users of seed {seed} "
                        f"(median difference {np.median(diffs):.3f} s): pass the --seed and --users the recordings "
                        f"were made with")


def check_families(users: dict, gen: Generator) -> None:
    """Refuse a generator whose users' families differ from those the manifest's user facts name (a data set
    made straight from the simulation records them; a derived one does not, so there only the flags say)."""
    wrong = [(s.id, s.family, users[s.id]["family"]) for s in gen.users()
             if "family" in users.get(s.id, {}) and users[s.id]["family"] != s.family]
    if wrong:
        u, said, has = wrong[0]
        raise DataError(f"the generator's user {u} is {said} but the data set's is {has} ({len(wrong)} users differ): "
                        f"pass the --families and --inconsistent the recordings were made with")


def generator_truth(ds: ClipDataset, clips: list, gen: Generator) -> tuple[dict, dict]:
    """For ``clips`` of the synthetic data set ``ds``: (own-mapping flags per user and cue, as
    :func:`own_mapping_cues`; cue index per clip id); DataError, one line, where the clips are not
    those of the generator's users."""
    if any(str(ds.users.get(c.user, {}).get("synthetic")).lower() != "true" for c in clips):
        raise DataError(f"{ds.root} holds users that are not synthetic: this needs the generator's truth")
    check_generator(ds.users, gen.seed, gen.n_users)
    check_families(ds.users, gen)
    own = own_mapping_cues(gen)
    missing = sorted({c.user for c in clips} - set(own))
    if missing:
        raise DataError(f"users {missing} are not in the generator's {gen.n_users} users of seed {gen.seed}")
    cue = {c.id: int(ds.entries[c.id].get("source", {}).get("cue_index", -1)) for c in clips}
    if any(not 0 <= cue[c.id] < len(own[c.user]) for c in clips):
        raise DataError("some clips have no cue index within the generator's protocol (not `cchp datasets synth` "
                        "data?)")
    return own, cue


def _axes(label: str) -> set[str]:
    return set(re.findall(r"t[xyz]", label))


def _group(t, ctx, own: dict[str, list[bool]], cue: dict[str, int]) -> str:
    if not own[t.user][cue[t.id]]:
        return "improvised"
    return "covered" if _axes(t.label) <= set().union(*(_axes(c.label) for c in ctx)) else "uncovered"


def model_errors(model, items: list[tuple], own: dict[str, list[bool]], cue: dict[str, int]) -> dict:
    """{group: (model RMSE, zero-twist RMSE, targets, steps)}, RMSE in cm/s, for one setting (groups of
    :func:`_group`)."""
    from cchp.evaluation.table import predict_cases

    acc: dict[str, np.ndarray] = {}
    for (t, _, ctx), p in zip(items, predict_cases(model, items)):
        y = np.asarray(t.y, np.float64)[:, :3]
        a = acc.setdefault(_group(t, ctx, own, cue), np.zeros(4))
        a += [((np.asarray(p, np.float64)[:, :3] - y) ** 2).sum(), (y ** 2).sum(), y.shape[0], 1]
    return {g: (100 * np.sqrt(a[0] / a[2]), 100 * np.sqrt(a[1] / a[2]), int(a[3]), int(a[2]))
            for g, a in acc.items()}


def covered_needed(errors: dict, target: float, others_at_zero: bool) -> float:
    """The covered targets' RMSE (cm/s) that gives a total of ``target`` cm/s with the uncovered and
    improvised targets at the model's errors (or, ``others_at_zero``, at zero twist's); NaN if even a
    covered error of 0 misses it."""
    steps = sum(e[3] for e in errors.values())
    rest = sum((e[1] if others_at_zero else e[0]) ** 2 * e[3] for g, e in errors.items() if g != "covered")
    left = target ** 2 * steps - rest
    return float(np.sqrt(left / errors["covered"][3])) if left >= 0 and "covered" in errors else float("nan")


def setting_floor(items: list[tuple], own: dict[str, list[bool]], cue: dict[str, int], target: float) -> dict:
    """The figures of the module docstring for one setting's (target, x, context) items."""
    sq_imp, n_steps, n_imp_steps, n_imp, n_unc, sq_all = 0.0, 0, 0, 0, 0, 0.0
    for t, _, ctx in items:
        y2 = float((np.asarray(t.y, np.float64)[:, :3] ** 2).sum())
        n_steps += t.y.shape[0]
        sq_all += y2
        group = _group(t, ctx, own, cue)
        if group == "improvised":
            sq_imp, n_imp, n_imp_steps = sq_imp + y2, n_imp + 1, n_imp_steps + t.y.shape[0]
        n_unc += group == "uncovered"
    floor = np.sqrt(sq_imp / n_steps)
    share = 1.0 - n_imp_steps / n_steps
    need = np.sqrt(max((target / 100) ** 2 - floor ** 2, 0.0) / share) if share > 0 else float("nan")
    return {"targets": len(items), "improvised": n_imp, "floor_cm_s": 100 * floor,
            "own_error_needed_cm_s": 100 * need, "uncovered": n_unc, "zero_cm_s": 100 * np.sqrt(sq_all / n_steps)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="clip data set derived from `cchp datasets synth` recordings")
    ap.add_argument("--split", default="paper")
    add_generator_args(ap, seed_required=True)
    ap.add_argument("--context-clips", type=int, default=6)
    ap.add_argument("--target", type=float, default=2.11, help="total translational RMSE to reach (cm/s)")
    ap.add_argument("--checkpoint", help="also split this model's errors over the groups")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        data = load_split_data(args.dataset, args.split)
        own, cue = generator_truth(ClipDataset(args.dataset), data.train + data.test_in + data.test_out,
                                   generator_of(args))
    except (DataError, UsageError) as e:
        return fail("bench_floor", str(e))
    all_cases = cases(data, EvalConfig(context_clips=args.context_clips))
    print(f"{'setting':<11} {'targets':>7} {'improvised':>10} {'floor':>6} {'own error for':>14} "
          f"{'uncovered':>9} {'zero twist':>10}")
    for s in SETTINGS:
        if not all_cases[s]:
            continue
        f = setting_floor(all_cases[s], own, cue, args.target)
        print(f"{s:<11} {f['targets']:>7} {f['improvised']:>10} {f['floor_cm_s']:>6.2f} "
              f"{f['own_error_needed_cm_s']:>8.2f} ({args.target:.2f}) {f['uncovered']:>9} {f['zero_cm_s']:>10.2f}")
    print("cm/s; floor: exact on own-mapping clips, zero on improvised ones; own error for T: the own-clip "
          "RMSE that gives a total of T")
    if args.checkpoint:
        import torch

        from cchp.checkpoint import load_model

        torch.set_num_threads(args.threads)
        model = load_model(args.checkpoint)
        print(f"\n{args.checkpoint}: translational RMSE (zero twist) [targets], cm/s")
        for s in SETTINGS:
            if not all_cases[s] or (s == "mis_motion" and not model.uses_context):
                continue
            e = model_errors(model, all_cases[s], own, cue)
            cells = [f"{g} {e[g][0]:.2f} ({e[g][1]:.2f}) [{e[g][2]}]" for g in ("covered", "uncovered", "improvised")
                     if g in e]
            print(f"{s:<11} " + "  ".join(cells))
            if "covered" in e and len(e) > 1:
                print(f"{'':<11} covered error for a total of {args.target:.2f}: "
                      f"{covered_needed(e, args.target, False):.2f} with the others at this model's errors, "
                      f"{covered_needed(e, args.target, True):.2f} with them at zero twist's")
    return 0


def fail(script: str, message: str) -> int:
    """One line on stderr for a bad data set or argument; the exit status 2."""
    print(f"{script}: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
