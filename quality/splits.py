"""Per-user train/test splits as in the paper's appendix B.

- Users: ``n_in_sample`` in-sample and ``n_out_sample`` out-sample users,
  drawn with a seeded shuffle from the eligible users (users rejected by
  vetting, or whose vetting ended in an error, are not eligible unless
  ``include_rejected``; clips vetting could not compare are left out).
- In-sample users: type 1 and type 2 clips are each split evenly between
  ``train`` and ``test_in_sample``. A motion recorded more than once has its
  copies spread over both sides (one each for the default protocol's 12
  repeated type-2 motions and 12 doubled type-1 motions); motions recorded
  once fill the two sides up to an even split. With the default 72-clip
  protocol, half of the 24 type-2 test clips have a motion that also appears
  in train.
- Out-sample users: all their clips go to ``test_out_sample``. With no
  in-sample user (``n_in_sample=0``) every user is new: ``cchp eval`` scores
  such a split's New-user columns with a model trained on another data set.
- ``stratify``: a field of the manifest's user records (``family`` for the
  synthetic users, or a lab's own, e.g. ``hand``); the out-sample users are
  then drawn in turn from each of its values (seeded), so every value gets a
  new user before any gets a second.

The split's extra fields (saved in the split file beside the clip lists):
``matching`` / ``mis_motion`` (test-in-sample clip ids whose motion does /
does not appear in the same user's train clips), ``per_user`` counts,
``excluded_users`` with reasons, ``excluded_clips`` and the ``config``.
"""

from __future__ import annotations

import random
from collections import defaultdict
from dataclasses import asdict, dataclass

from annotate.dataset import ClipDataset, Split
from cchp.core.errors import DataError
from quality.vetting import EMPTY_REVIEW_SHA256, manifest_hash, read_vetting, review_hash


@dataclass(frozen=True)
class SplitConfig:
    """How to split: sizes of the user groups, the seed, and whether vetting verdicts are honoured."""

    name: str = "paper"
    seed: int = 0
    n_in_sample: int = 10
    n_out_sample: int = 5
    include_rejected: bool = False
    stratify: str | None = None

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name.endswith(".json"):
            raise DataError(f"split name must be a plain name like 'paper', got {self.name!r}")
        if self.n_in_sample < 0 or self.n_out_sample < 0 or self.n_in_sample + self.n_out_sample < 1:
            raise DataError("the user counts must be >= 0 and name at least one user (in-sample 0: a split of new "
                            "users only, to score a model trained elsewhere)")


def _halves(items: list[str], rng: random.Random, first_gets_extra: bool) -> tuple[list[str], list[str]]:
    items = items[:]
    rng.shuffle(items)
    k = (len(items) + (1 if first_gets_extra else 0)) // 2
    return items[:k], items[k:]


def split_user_clips(entries: list[dict], rng: random.Random) -> tuple[list[str], list[str]]:
    """One in-sample user's clip entries (``id``, ``label``, ``type``) -> (train ids, test ids).

    Per type: copies of a motion go alternately to the two sides (an odd
    count leaves the extra copy on the emptier side); single motions then
    even out the two sides.
    """
    train, test = [], []
    for typ in sorted({int(e["type"]) for e in entries}):
        by_label: dict[str, list[str]] = defaultdict(list)
        for e in entries:
            if int(e["type"]) == typ:
                by_label[e["label"]].append(e["id"])
        tr: list[str] = []
        te: list[str] = []
        singles: list[str] = []
        for label in sorted(by_label):
            ids = by_label[label]
            if len(ids) == 1:
                singles.append(ids[0])
                continue
            a, b = _halves(ids, rng, first_gets_extra=len(tr) <= len(te))
            tr += a
            te += b
        n_type = len(tr) + len(te) + len(singles)
        target = n_type // 2 + (rng.random() < 0.5 if n_type % 2 else 0)
        rng.shuffle(singles)
        k = min(max(target - len(tr), 0), len(singles))
        train += tr + singles[:k]
        test += te + singles[k:]
    return train, test


def _eligible(ds: ClipDataset, cfg: SplitConfig) -> tuple[list[str], dict[str, str], set[str]]:
    users = ds.user_ids()
    vet = None if cfg.include_rejected else read_vetting(ds.root)
    if vet is None:
        return users, {}, set()
    if vet.get("manifest_sha256") != manifest_hash(ds):
        raise DataError(f"{ds.root}/vetting.json was made for another version of the data set; run "
                        f"`cchp quality vet {ds.root}` again (or split with --include-rejected)")
    if (vet.get("review_sha256") or EMPTY_REVIEW_SHA256) != review_hash(ds):
        raise DataError(f"{ds.root}/vetting.json was made before the review edits in annotations.json (clips "
                        f"rejected, trimmed or relabelled since); run `cchp quality vet {ds.root}` again")
    verdicts = vet.get("users", {})
    excluded = {u: f"{verdicts[u]['status']} by vetting" for u in users
                if u in verdicts and verdicts[u].get("status") != "accepted"}
    excluded |= {u: "not vetted" for u in users if u not in verdicts}
    bad_clips = set(vet.get("rejected_clips", []))
    return [u for u in users if u not in excluded], excluded, bad_clips


def _stratified_out(order: list[str], ds: ClipDataset, cfg: SplitConfig) -> list[str]:
    """The out-sample users of a stratified split: from the shuffled ``order``, one user of each value of
    the user field ``cfg.stratify`` in turn (values in order of first appearance) until there are enough."""
    missing = [u for u in order if cfg.stratify not in ds.users.get(u, {})]
    if missing:
        raise DataError(f"--stratify {cfg.stratify}: user {missing[0]} has no {cfg.stratify!r} in the manifest "
                        f"(and {len(missing) - 1} more)")
    groups: dict[str, list[str]] = {}
    for u in order:
        groups.setdefault(str(ds.users[u][cfg.stratify]), []).append(u)
    out: list[str] = []
    while len(out) < cfg.n_out_sample:
        for g in groups.values():
            if g and len(out) < cfg.n_out_sample:
                out.append(g.pop(0))
    return out


def _choose_users(eligible: list[str], excluded: dict[str, str], cfg: SplitConfig,
                  ds: ClipDataset) -> tuple[list[str], list[str]]:
    need = cfg.n_in_sample + cfg.n_out_sample
    if len(eligible) < need:
        why = f" ({len(excluded)} excluded: {', '.join(f'{u} {r}' for u, r in list(excluded.items())[:5])})" \
            if excluded else ""
        raise DataError(f"the split needs {need} users ({cfg.n_in_sample} in-sample + {cfg.n_out_sample} "
                        f"out-sample) but only {len(eligible)} are eligible{why}; pass smaller --in-sample/"
                        f"--out-sample or --include-rejected")
    order = sorted(eligible)
    random.Random(cfg.seed).shuffle(order)
    if cfg.stratify is None:
        return sorted(order[:cfg.n_in_sample]), sorted(order[cfg.n_in_sample:need])
    out = _stratified_out(order, ds, cfg)
    rest = [u for u in order if u not in out]
    return sorted(rest[:cfg.n_in_sample]), sorted(out)


def make_split(ds: ClipDataset, cfg: SplitConfig = SplitConfig()) -> Split:
    """Build the appendix-B split of ``ds`` (see the module docstring); does not save it."""
    eligible, excluded, bad_clips = _eligible(ds, cfg)
    in_users, out_users = _choose_users(eligible, excluded, cfg, ds)
    rng = random.Random(f"{cfg.seed}:clips")
    train, test_in, test_out, matching, mis, per_user = [], [], [], [], [], {}
    for user in in_users:
        entries = [ds.entries[i] for i in ds.ids_of(user) if i not in bad_clips]
        tr, te = split_user_clips(entries, rng)
        train_labels = {ds.entries[i]["label"] for i in tr}
        m = [i for i in te if ds.entries[i]["label"] in train_labels]
        matching += m
        mis += [i for i in te if ds.entries[i]["label"] not in train_labels]
        t2 = [i for i in te if int(ds.entries[i]["type"]) == 2]
        per_user[user] = {"train": len(tr), "test_in_sample": len(te), "type2_test": len(t2),
                          "type2_test_matching": sum(i in set(m) for i in t2)}
        train += tr
        test_in += te
    for user in out_users:
        ids = [i for i in ds.ids_of(user) if i not in bad_clips]
        test_out += ids
        per_user[user] = {"test_out_sample": len(ids)}
    extra = {"format": "cchp.split", "version": 1, "matching": matching, "mis_motion": mis,
             "per_user": per_user, "excluded_users": excluded,
             "excluded_clips": sorted(bad_clips & set(ds.entries)),
             "config": {k: v for k, v in asdict(cfg).items() if k != "stratify" or v is not None}}
    return Split(cfg.name, cfg.seed, tuple(in_users), tuple(out_users), tuple(train), tuple(test_in),
                 tuple(test_out), extra=extra)
