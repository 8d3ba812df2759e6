"""Every claim of the paper beside this run's figure, its 95 % interval and the paper's figure, met or not.

The paper's figures live in :mod:`cchp.demo.paper`. Table I claims read the Table I of the first stage of
:data:`TABLE_SOURCES` that this run has (``eval_release``: the released models; else ``eval``: the models
trained in this run) and, for the released models, the per-target errors of the ``paired`` stage
(:mod:`cchp.demo.paired`), which give each figure its interval (target clips resampled within users)
and the noise criterion at both context sizes with the lab ridge (issue 32, decision 1); the effort
claims read the study of the first of :data:`STUDY_SOURCES`. A stage's summary may carry ``about`` (one
line: which models), shown with the claims. Table I figures are (translational RMSE cm/s, rotational
error deg/s); effort figures are CCHP / MC ratios of the study's means (docs/study.md).

A claim is met when its criterion holds at the figure; ``resolved`` says whether the interval agrees
(it excludes the criterion's boundary), None where the claim has no interval. ``line`` is its one-line
form, the verdict first.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cchp.demo import paired as pd
from cchp.demo.paper import EFFORT, QUOTES, SUBJECTIVE, TABLE_I, TOP_CUMULATIVE_ROTATION_DEG, noise_added

#: stage summaries that hold a Table I (``{"table": table.json}``), the first one present is used
TABLE_SOURCES = ("eval_release", "eval")
#: the stage with the released models' per-target errors (read with ``eval_release`` only)
PAIRED_SOURCE = "paired"
#: stage summaries that hold a study (``study.json``), the first one present is used
STUDY_SOURCES = ("study",)
#: the effort ratio CCHP / MC a claim needs (issue #13: 0.6 x MC's distance and time; rotation: less)
EFFORT_TARGET = {"hand_translation_m": 0.6, "hand_rotation_deg": 1.0, "time_s": 0.6}
#: how the claims name Table I's rows
NAMES = {"mc": "MC", "lstm": "the LSTM", "ranp": "RANP", "cchp": "CCHP", "ridge": "the lab ridge"}
#: seed of the Table I intervals' bootstrap draws
BOOT_SEED = 0
#: significance level of the effort claims (paired t-test over users, two-sided)
ALPHA = 0.05
#: the study size the effort claims need (users, tasks per user)
MIN_STUDY = (8, 3)


@dataclass(frozen=True)
class Claim:
    """One row of the claims table; ``met`` is None where this run has no figure for it."""

    claim: str
    paper: str
    run: str
    criterion: str
    met: bool | None
    source: str
    interval: str = "n/a"
    resolved: bool | None = None
    quote: str = ""  # the paper's words for it

    @property
    def verdict(self) -> str:
        """"met", "not met" (with ", not resolved" where the interval includes the boundary) or "no figure"."""
        if self.met is None:
            return "no figure in this run"
        return ("met" if self.met else "not met") + (", not resolved" if self.resolved is False else "")

    @property
    def line(self) -> str:
        """The claim in one line, its verdict first."""
        return (f"{self.verdict.upper()}: {self.claim}: {self.run}"
                + (f" {self.interval}" if self.interval != "n/a" else "") + f" (paper: {self.paper})")

    def to_dict(self) -> dict:
        return asdict(self) | {"verdict": self.verdict, "line": self.line}


def _first(summaries: dict, names: tuple[str, ...]) -> str | None:
    return next((n for n in names if summaries.get(n)), None)


def _p(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def table_claims(table: dict, source: str, paired: dict | None = None) -> list[Claim]:
    """The Table I claims: context helps (CCHP, RANP), CCHP best in New user (each context size; against MC,
    the LSTM, RANP; the ratio to MC), CCHP the most robust under noise (against MC, the LSTM, RANP and the lab
    ridge, at each size), the top-10 % cumulative rotation error against MC. ``paired``: the ``paired`` stage's
    summary for the same models (intervals, the five-minute noise rows, the lab ridge), or None."""
    rows = [context_claim(table, paired, m, source) for m in ("cchp", "ranp")]
    for label, size, cells in new_user_columns(table):
        rows += [beats(cells, paired, size, label, other, source) for other in ("mc", "lstm", "ranp")]
        rows.append(ratio_claim(cells, paired, size, label, source))
    for size in noise_sizes(table, paired):
        rows += [robust(table, paired, size, other, source) for other in ("mc", "lstm", "ranp", "ridge")]
    return rows + [cumulative_claim(paired, source)]


def _pair(c) -> str:
    return "n/a" if c is None else f"({c[0]:.2f}, {c[1]:.2f})"


def _cell(rows: dict, model: str, setting: str) -> tuple[float, float] | None:
    c = (rows.get(model) or {}).get(setting)
    if not c or c.get("trans_rmse_cm_s") is None or c.get("rot_err_deg_s") is None:
        return None
    return float(c["trans_rmse_cm_s"]), float(c["rot_err_deg_s"])


def new_user_columns(table: dict) -> list[tuple[str, int | None, dict]]:
    """``[(label, context clips, rows)]``: Table I's New-user column, and its five-minute-context twin when the
    table has one (``table["new_user_long"] = {"context_clips", "rows": {model: cell}}``), rows keyed
    ``new_user``."""
    k = (table.get("config") or {}).get("context_clips")
    cols = [(f"New user ({k} context clips)" if k else "New user", k, table.get("rows", {}))]
    long = table.get("new_user_long") or {}
    if long.get("rows"):
        cols.append((f"New user ({long.get('context_clips')} context clips)", long.get("context_clips"),
                     {m: {"new_user": c} for m, c in long["rows"].items()}))
    return cols


def _sums(paired: dict | None, size, setting: str, model: str) -> tuple[np.ndarray, list[str]] | None:
    """A model's per-target error sums (n, 3) and the targets' users at one context size and setting."""
    d = (((paired or {}).get("sizes") or {}).get(str(size)) or {}).get(setting) or {}
    if model not in (d.get("sums") or {}):
        return None
    return np.asarray(d["sums"][model], np.float64), list(d["users"])


def _diff_text(diff: list[dict], who: str) -> str:
    """"CCHP - MC: trans -0.02 [-0.10, 0.06] cm/s; rot +0.18 [-0.05, 0.41] deg/s" (95 % intervals)."""
    return f"{who}: " + "; ".join(f"{m} {d['value']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}] {u}" for m, u, d in
                                  zip(("trans", "rot"), ("cm/s", "deg/s"), diff))


def _resolved(diff: list[dict] | None, met: bool | None, strict: bool = True) -> bool | None:
    """Whether the intervals of a lower-is-better difference agree with the verdict: met, every one below 0
    (at most 0 when not ``strict``); not met, the interval of a metric that failed above 0."""
    if diff is None or met is None:
        return None
    if met:
        return all(d["hi"] < 0 if strict else d["hi"] <= 0 for d in diff)
    return any(d["lo"] > 0 for d in diff if (d["value"] >= 0 if strict else d["value"] > 0))


def beats(rows: dict, paired: dict | None, size, label: str, other: str, source: str) -> Claim:
    """CCHP below ``other`` in both New-user errors at one context size, with the paired interval."""
    a, b = _cell(rows, "cchp", "new_user"), _cell(rows, other, "new_user")
    met = None if a is None or b is None else (a[0] < b[0] and a[1] < b[1])
    sa, sb = _sums(paired, size, "new_user", "cchp"), _sums(paired, size, "new_user", other)
    diff = None if sa is None or sb is None else pd.difference(sa[0], sb[0], pd.resample(sa[1], seed=BOOT_SEED))
    return Claim(f"Table I, {label}: CCHP below {NAMES[other]}",
                 f"{_pair(TABLE_I['cchp']['new_user'])} vs {_pair(TABLE_I[other]['new_user'])}",
                 f"{_pair(a)} vs {_pair(b)}", "both errors lower", met, source,
                 "n/a" if diff is None else _diff_text(diff, f"CCHP - {NAMES[other]}"), _resolved(diff, met),
                 QUOTES["new_user"])


def ratio_claim(rows: dict, paired: dict | None, size, label: str, source: str) -> Claim:
    """CCHP's New-user translational error over MC's at most the paper's 4.1 / 4.4."""
    a, b = _cell(rows, "cchp", "new_user"), _cell(rows, "mc", "new_user")
    paper = TABLE_I["cchp"]["new_user"][0] / TABLE_I["mc"]["new_user"][0]  # type: ignore[index]
    run = None if a is None or b is None or b[0] == 0 else a[0] / b[0]
    met = None if run is None else run <= paper + 1e-9
    sa, sb = _sums(paired, size, "new_user", "cchp"), _sums(paired, size, "new_user", "mc")
    r = None if sa is None or sb is None else pd.ratio(sa[0], sb[0], pd.resample(sa[1], seed=BOOT_SEED))
    resolved = None if r is None or met is None else (r["hi"] <= paper if met else r["lo"] > paper)
    return Claim(f"Table I, {label}: CCHP / MC translational error", f"{paper:.2f} (4.1 / 4.4)",
                 "n/a" if run is None else f"{run:.2f} ({a[0]:.2f} / {b[0]:.2f})",  # type: ignore[index]
                 f"<= {paper:.2f}", met, source, "n/a" if r is None else f"[{r['lo']:.2f}, {r['hi']:.2f}]", resolved,
                 QUOTES["new_user"])


def context_claim(table: dict, paired: dict | None, model: str, source: str) -> Claim:
    """A context model's Matching below its Mis-motion (the target's motion in the context helps)."""
    rows, k = table.get("rows", {}), (table.get("config") or {}).get("context_clips")
    a, b = _cell(rows, model, "matching"), _cell(rows, model, "mis_motion")
    met = None if a is None or b is None else (a[0] < b[0] and a[1] < b[1])
    sa, sb = _sums(paired, k, "matching", model), _sums(paired, k, "mis_motion", model)
    diff = None if sa is None or sb is None else pd.unpaired_difference(*sa, *sb, seed=BOOT_SEED)
    return Claim(f"Table I, Matching below Mis-motion (context helps): {NAMES[model]}",
                 f"{_pair(TABLE_I[model]['matching'])} vs {_pair(TABLE_I[model]['mis_motion'])}",
                 f"{_pair(a)} vs {_pair(b)}", "both errors lower", met, source,
                 "n/a" if diff is None else _diff_text(diff, "Matching - Mis-motion (other targets)"),
                 _resolved(diff, met), QUOTES["context"])


def noise_sizes(table: dict, paired: dict | None) -> list:
    """The context sizes of the noise rows: Table I's, and the five-minute one where ``paired`` has it."""
    k = (table.get("config") or {}).get("context_clips")
    sizes = [int(x) for x in ((paired or {}).get("sizes") or {})]
    return [k] + [x for x in sizes if x != k]


def _matching_noisy(table: dict, paired: dict | None, size, model: str):
    """(Matching cell, Noisy cell, per-target Matching sums, Noisy sums, users) of a model at one size; the
    sums None without ``paired``, the cells from Table I at its size, else from the sums."""
    m, n = _sums(paired, size, "matching", model), _sums(paired, size, "noisy", model)
    if m is not None and n is not None:
        return pd.cells(m[0].sum(0)), pd.cells(n[0].sum(0)), m[0], n[0], m[1]
    if size != (table.get("config") or {}).get("context_clips"):
        return None
    a, b = _cell(table.get("rows", {}), model, "matching"), _cell(table.get("rows", {}), model, "noisy")
    return None if a is None or b is None else (np.array(a), np.array(b), None, None, None)


def _families_failing(c: tuple, o: tuple, families: dict) -> list[str]:
    """The families (of the targets' users) in which CCHP's added error exceeds the other's in a metric."""
    users = np.asarray(c[4])
    bad = []
    for fam in sorted({families.get(u) or "?" for u in users}):
        sel = np.array([(families.get(u) or "?") == fam for u in users])
        ac, ao = (pd.noise_added(pd.cells(x[2][sel].sum(0)), pd.cells(x[3][sel].sum(0))) for x in (c, o))
        if np.any(ac > ao):
            bad.append(fam)
    return bad


def robust(table: dict, paired: dict | None, size, other: str, source: str) -> Claim:
    """CCHP's error added by the Noisy perturbation at most ``other``'s, overall and in each family (issue 32,
    decision 1), with the paired interval of the difference."""
    claim = f"Table I, Noisy ({size} context clips): CCHP's added error at most {NAMES[other]}'s"
    paper_o = noise_added(other) if other in TABLE_I else None
    paper = f"{_pair(noise_added('cchp'))} vs " + (_pair(paper_o) if paper_o else "none (issue 32's reference)")
    criterion = "CCHP's <= theirs in both metrics, overall and in each family (issue 32, decision 1)"
    c, o = _matching_noisy(table, paired, size, "cchp"), _matching_noisy(table, paired, size, other)
    if c is None or o is None:
        why = "none: the lab ridge at 32 clips is a bench run (bench/bench_context.py --in-sample)" \
            if other == "ridge" and paired else "n/a"
        return Claim(claim, paper, why, criterion, None, source, quote=QUOTES["noisy"])
    ac, ao = pd.noise_added(c[0], c[1]), pd.noise_added(o[0], o[1])
    bad = _families_failing(c, o, (paired or {}).get("families") or {}) if c[2] is not None else []
    met = bool(np.all(ac <= ao)) and not bad
    run = f"added {_pair(ac)} vs {_pair(ao)}" + (f"; not in families {', '.join(bad)}" if bad else "")
    if c[2] is None:
        return Claim(claim, paper, run, criterion, met, source, quote=QUOTES["noisy"])
    diff = pd.added_difference(c[2], c[3], o[2], o[3], pd.resample(c[4], seed=BOOT_SEED))["diff"]
    return Claim(claim, paper, run, criterion, met, source, _diff_text(diff, f"CCHP - {NAMES[other]}"),
                 _resolved(diff, bool(np.all(ac <= ao)), strict=False), QUOTES["noisy"])


def cumulative_claim(paired: dict | None, source: str) -> Claim:
    """CCHP's top-10 % cumulative rotation error over 5 s (Table I's Matching targets) below MC's."""
    p = TOP_CUMULATIVE_ROTATION_DEG
    claim = "fig:cumulative_error: CCHP's top-10 % cumulative rotation error (5 s) below MC's"
    paper, criterion = f"{p['cchp']:g} vs {p['mc']:g} deg", "CCHP's lower"
    sizes: dict = (paired or {}).get("sizes") or {}
    matching: dict = (sizes[next(iter(sizes))] if sizes else {}).get("matching") or {}  # Table I's size: the first
    cum = matching.get("cum_rot_deg") or {}
    if "cchp" not in cum or "mc" not in cum:
        return Claim(claim, paper, "n/a", criterion, None, source, quote=QUOTES["cumulative"])
    users = matching["users"]
    r = pd.top_difference(cum["cchp"], cum["mc"], pd.resample(users, seed=BOOT_SEED))
    met, d = r["a"] < r["b"], r["diff"]
    return Claim(claim, paper, f"{r['a']:.1f} vs {r['b']:.1f} deg (median of the top 10 % of {len(users)} targets)",
                 criterion, met, source, f"CCHP - MC: {d['value']:+.1f} [{d['lo']:+.1f}, {d['hi']:+.1f}] deg",
                 d["hi"] < 0 if met else d["lo"] > 0, QUOTES["cumulative"])


def _effort(metric: str, r: dict | None, size: tuple[int, int], source: str, finished: str = "") -> Claim:
    name, unit, pa, pb, t_paper, p_paper = EFFORT[metric]
    target = EFFORT_TARGET[metric]
    paper = f"{pa / pb:.2f} ({pa:.3g} / {pb:.3g} {unit}), t(9) = {t_paper}, p = {p_paper}"
    criterion = (f"ratio <= {target:g}" if target < 1 else "ratio < 1") + f", t-test p < {ALPHA:g}, " \
                f">= {MIN_STUDY[0]} users x {MIN_STUDY[1]} tasks"
    claim = f"User study (fig:traj_effort): CCHP {name} effort / MC"
    if not r or r.get("ratio") is None:
        return Claim(claim, paper, "n/a", criterion, None, source, quote=QUOTES["effort"])
    lo, hi = r["ci"]
    t, w = r["ttest"], r["wilcoxon"]
    run = (f"{r['ratio']:.2f} ({r['mean_a']:.3g} / {r['mean_b']:.3g} {unit}), t-test p = {_p(t['pvalue'])}, "
           f"Wilcoxon p = {_p(w['pvalue'])}; {size[0]} x {size[1]}{finished}")
    ok_ratio = r["ratio"] <= target if target < 1 else r["ratio"] < 1
    met = bool(ok_ratio and t["pvalue"] is not None and t["pvalue"] < ALPHA
               and size[0] >= MIN_STUDY[0] and size[1] >= MIN_STUDY[1])
    resolved = None if lo is None or hi is None else bool(hi <= target if ok_ratio else lo > target)
    return Claim(claim, paper, run, criterion, met, source, f"[{_p(lo)}, {_p(hi)}] (cluster bootstrap over users)",
                 resolved, QUOTES["effort"])


def study_claims(study: dict, source: str) -> list[Claim]:
    """The effort claims (distance, rotation, time) from a ``study.json`` document."""
    ratios = (study.get("summary") or {}).get("effort_ratios") or {}
    cfg = study.get("config") or {}
    size = (int(cfg.get("n_users", 0)), int(cfg.get("n_tasks", 0)))
    return [_effort(m, ratios.get(m), size, source, _finished(study)) for m in EFFORT]


def _finished(study: dict) -> str:
    """"; finished CCHP 54 %, MC 0 %": an unfinished episode counts at the timeout, so its effort is a lower bound."""
    pol = (study.get("summary") or {}).get("policies") or {}
    rates = [v.get("success_rate") for v in pol.values() if isinstance(v, dict)]
    if len(rates) != 2:
        return ""
    a, b = rates
    if a is None or b is None:
        return ""
    return f"; finished: CCHP {100 * a:.0f} %, MC {100 * b:.0f} % (unfinished: effort up to the timeout)"


def unmeasured_claims() -> list[Claim]:
    """The claims no simulated run measures: the participants' answers (Table II) and the ablations."""
    und, col = SUBJECTIVE["understanding"], SUBJECTIVE["collaboration"]
    return [Claim("Table II: participants find that CCHP understands them and collaborates better",
                  f"understanding {und[0]} -> {und[1]} (W = {und[2]}, p = {und[3]}), collaboration {col[0]} -> "
                  f"{col[1]} (W = {col[2]}, p = {col[3]})", "none: a survey of people; simulated users answer none",
                  "higher scores with CCHP, Wilcoxon p < 0.05", None, "paper only", quote=QUOTES["subjective"]),
            Claim("Table I ablations: only p_TF = 0.9 is far worse; p_M hardly matters",
                  "p_TF 0.9: New user (10.2, 20.161); the others within 0.1 cm/s of CCHP in New user",
                  "none: the demo trains no ablations (DemoConfig.ablations)", "the ablations' Table I rows", None,
                  "paper only", quote=QUOTES["ablations"])]


def _study_about(study: dict) -> str | None:
    ck = study.get("checkpoints") or {}
    return f"{ck['test']} against {ck['baseline']}" if ck.get("test") else None


def claims(summaries: dict[str, dict], about: dict[str, str] | None = None) -> dict:
    """``{"claims": [Claim dicts], "sources": {"table": stage, "paired": stage, "study": stage}, "about": {stage:
    line}}`` from the finished stages' summaries (``{stage: summary}``). Which models a source is about: its
    summary's ``about``, else ``about[stage]``, else (a study) the checkpoints its ``study.json`` names."""
    t_src, s_src = _first(summaries, TABLE_SOURCES), _first(summaries, STUDY_SOURCES)
    p_src = PAIRED_SOURCE if t_src == "eval_release" and summaries.get(PAIRED_SOURCE) else None
    rows: list[Claim] = []
    if t_src:
        rows += table_claims(summaries[t_src].get("table") or {}, t_src, summaries[p_src] if p_src else None)
    if s_src:
        rows += study_claims(summaries[s_src], s_src)
    rows += unmeasured_claims()
    lines = {}
    for src in (t_src, s_src):
        if src:
            lines[src] = (summaries[src].get("about") or (about or {}).get(src)
                          or (_study_about(summaries[src]) if src == s_src else None))
    return {"claims": [c.to_dict() for c in rows], "sources": {"table": t_src, "paired": p_src, "study": s_src},
            "about": lines}
