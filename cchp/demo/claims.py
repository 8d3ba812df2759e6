"""The paper's claims beside this run's figures, each marked met or not (the head of the demo report).

Table I claims read the Table I of the first stage of :data:`TABLE_SOURCES`
that this run has (``eval_release``: the released models, when the demo
evaluates them; else ``eval``: the models trained in this run); the effort
claims read the study of the first of :data:`STUDY_SOURCES`. A stage's
summary may carry ``about`` (one line: which models), shown with the claims.
Figures are (translational RMSE cm/s, rotational error deg/s) for Table I and
CCHP / MC ratios of the study's effort means (docs/study.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

#: stage summaries that hold a Table I (``{"table": table.json}``), the first one present is used
TABLE_SOURCES = ("eval_release", "eval")
#: stage summaries that hold a study (``study.json``), the first one present is used
STUDY_SOURCES = ("study",)

#: the paper's Table I cells (cm/s, deg/s) the claims compare
PAPER_TABLE_I = {"cchp": {"new_user": (4.1, 6.830), "noisy": (4.4, 8.585)},
                 "mc": {"new_user": (4.4, 8.499), "noisy": (5.9, 12.626)},
                 "lstm": {"new_user": (4.5, 12.328), "noisy": (5.1, 12.411)}}
#: the paper's effort means (Fig. 7: CCHP, MC) and the paired t-tests' p-values
PAPER_EFFORT = {"hand_translation_m": ("distance", "m", 0.652, 1.808, 0.003),
                "hand_rotation_deg": ("rotation", "deg", 378.2, 810.4, 0.006),
                "time_s": ("time", "s", 32.0, 63.9, 0.004)}
#: the effort ratio CCHP / MC a claim needs (issue #13: 0.6 x MC's distance and time; rotation: less)
EFFORT_TARGET = {"hand_translation_m": 0.6, "hand_rotation_deg": 1.0, "time_s": 0.6}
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

    def to_dict(self) -> dict:
        return asdict(self)


def _first(summaries: dict, names: tuple[str, ...]) -> str | None:
    return next((n for n in names if summaries.get(n)), None)


def _pair(c) -> str:
    return "n/a" if not c else f"({c[0]:.2f}, {c[1]:.2f})"


def _cell(rows: dict, model: str, setting: str):
    c = (rows.get(model) or {}).get(setting)
    if not c or c.get("trans_rmse_cm_s") is None or c.get("rot_err_deg_s") is None:
        return None
    return float(c["trans_rmse_cm_s"]), float(c["rot_err_deg_s"])


def new_user_columns(table: dict) -> list[tuple[str, dict]]:
    """``[(label, rows)]``: Table I's New-user column, and its five-minute-context twin when the table has one
    (``table["new_user_long"] = {"context_clips", "rows": {model: cell}}``), rows keyed ``new_user``."""
    k = (table.get("config") or {}).get("context_clips")
    cols = [(f"New user ({k} context clips)" if k else "New user", table.get("rows", {}))]
    long = table.get("new_user_long") or {}
    if long.get("rows"):
        cols.append((f"New user ({long.get('context_clips')} context clips)",
                     {m: {"new_user": c} for m, c in long["rows"].items()}))
    return cols


def _beats(rows: dict, setting: str, label: str, other: str, source: str) -> Claim:
    a, b = _cell(rows, "cchp", setting), _cell(rows, other, setting)
    pa, pb = PAPER_TABLE_I["cchp"][setting], PAPER_TABLE_I[other][setting]
    met = None if a is None or b is None else (a[0] < b[0] and a[1] < b[1])
    return Claim(f"Table I, {label}: CCHP below {other.upper()}", f"{_pair(pa)} vs {_pair(pb)}",
                 f"{_pair(a)} vs {_pair(b)}", "both errors lower", met, source)


def _ratio(rows: dict, label: str, source: str) -> Claim:
    a, b = _cell(rows, "cchp", "new_user"), _cell(rows, "mc", "new_user")
    paper = PAPER_TABLE_I["cchp"]["new_user"][0] / PAPER_TABLE_I["mc"]["new_user"][0]
    run = None if a is None or b is None or b[0] == 0 else a[0] / b[0]
    return Claim(f"Table I, {label}: CCHP / MC translational error", f"{paper:.2f} (4.1 / 4.4)",
                 "n/a" if run is None else f"{run:.2f} ({a[0]:.2f} / {b[0]:.2f})", f"<= {paper:.2f}",
                 None if run is None else run <= paper + 1e-9, source)


def table_claims(table: dict, source: str) -> list[Claim]:
    """The Table I claims: New user (each context size) and Noisy, CCHP against MC and LSTM, the ratio to MC."""
    out = []
    for label, rows in new_user_columns(table):
        out += [_beats(rows, "new_user", label, "mc", source), _beats(rows, "new_user", label, "lstm", source),
                _ratio(rows, label, source)]
    rows = table.get("rows", {})
    return out + [_beats(rows, "noisy", "Noisy", "mc", source), _beats(rows, "noisy", "Noisy", "lstm", source)]


def _p(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _effort(metric: str, r: dict | None, size: tuple[int, int], source: str, finished: str = "") -> Claim:
    name, unit, pa, pb, p_paper = PAPER_EFFORT[metric]
    target = EFFORT_TARGET[metric]
    paper = f"{pa / pb:.2f} ({pa:.3g} / {pb:.3g} {unit}), p = {p_paper}"
    criterion = (f"ratio <= {target:g}" if target < 1 else "ratio < 1") + f", t-test p < {ALPHA:g}, " \
                f">= {MIN_STUDY[0]} users x {MIN_STUDY[1]} tasks"
    claim = f"User study: CCHP {name} effort / MC"
    if not r or r.get("ratio") is None:
        return Claim(claim, paper, "n/a", criterion, None, source)
    lo, hi = r["ci"]
    t, w = r["ttest"], r["wilcoxon"]
    run = (f"{r['ratio']:.2f} [{_p(lo)}, {_p(hi)}] ({r['mean_a']:.3g} / {r['mean_b']:.3g} {unit}), "
           f"t-test p = {_p(t['pvalue'])}, Wilcoxon p = {_p(w['pvalue'])}; {size[0]} x {size[1]}{finished}")
    ok_ratio = r["ratio"] <= target if target < 1 else r["ratio"] < 1
    met = bool(ok_ratio and t["pvalue"] is not None and t["pvalue"] < ALPHA
               and size[0] >= MIN_STUDY[0] and size[1] >= MIN_STUDY[1])
    return Claim(claim, paper, run, criterion, met, source)


def study_claims(study: dict, source: str) -> list[Claim]:
    """The effort claims (distance, rotation, time) from a ``study.json`` document."""
    ratios = (study.get("summary") or {}).get("effort_ratios") or {}
    cfg = study.get("config") or {}
    size = (int(cfg.get("n_users", 0)), int(cfg.get("n_tasks", 0)))
    return [_effort(m, ratios.get(m), size, source, _finished(study)) for m in PAPER_EFFORT]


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


def _study_about(study: dict) -> str | None:
    ck = study.get("checkpoints") or {}
    return f"{ck['test']} against {ck['baseline']}" if ck.get("test") else None


def claims(summaries: dict[str, dict], about: dict[str, str] | None = None) -> dict:
    """``{"claims": [Claim dicts], "sources": {"table": stage, "study": stage}, "about": {stage: line}}``
    from the finished stages' summaries (``{stage: summary}``). Which models a source is about: its
    summary's ``about``, else ``about[stage]``, else (a study) the checkpoints its ``study.json`` names."""
    t_src, s_src = _first(summaries, TABLE_SOURCES), _first(summaries, STUDY_SOURCES)
    rows: list[Claim] = []
    if t_src:
        rows += table_claims(summaries[t_src].get("table") or {}, t_src)
    if s_src:
        rows += study_claims(summaries[s_src], s_src)
    lines = {}
    for src in (t_src, s_src):
        if src:
            lines[src] = (summaries[src].get("about") or (about or {}).get(src)
                          or (_study_about(summaries[src]) if src == s_src else None))
    return {"claims": [c.to_dict() for c in rows], "sources": {"table": t_src, "study": s_src}, "about": lines}
