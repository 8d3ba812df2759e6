"""The demo's report: ``results.json`` and a static ``report.html`` (opens from disk, no network).

Every number comes from the stage summaries of this run (``OUT/<stage>/stage.json``);
figures are the PNG files the stages wrote, linked by relative paths.
"""

from __future__ import annotations

import html
import platform
from pathlib import Path

from cchp.demo.runner import RunContext

SETTINGS = ("matching", "mis_motion", "new_user", "noisy")


def _fmt(v, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e-3 and v != 0 else f"{v:.{digits}f}"
    return html.escape(str(v))


def _table(head: list[str], rows: list[list[str]]) -> str:
    th = "".join(f"<th>{h}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _img(path: str, caption: str) -> str:
    return (f'<figure><img src="{html.escape(path)}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def table_one(table: dict) -> str:
    """Table I of ``cchp eval``'s table.json: New user at Table I's context size and, where the eval has it,
    at the second (five-minute) size of ``new_user_long`` (docs/dataset-format.md)."""
    long = table.get("new_user_long") or {}
    heads = {"matching": "Matching", "mis_motion": "Mis-motion",
             "new_user": f"New user ({(table.get('config') or {}).get('context_clips', '?')})",
             **({"new_user_long": f"New user ({long.get('context_clips')})"} if long else {}), "noisy": "Noisy"}
    rows = []
    for model, cells in table.get("rows", {}).items():
        cells = {**cells, "new_user_long": (long.get("rows") or {}).get(model)}
        rows.append([html.escape(model)] + ["n/a" if not cells.get(s) else
                                            f"({_fmt(cells[s].get('trans_rmse_cm_s'), 2)}, "
                                            f"{_fmt(cells[s].get('rot_err_deg_s'), 3)})" for s in heads])
    return _table(["Model", *heads.values()], rows)


def vetting_table(vet: dict, truth: dict) -> str:
    rows = [[html.escape(u), _fmt(v.get("p_value"), 3), html.escape(str(v.get("status"))),
             html.escape(str(truth.get(u, {}).get("family", ""))),
             html.escape(str(truth.get(u, {}).get("consistent", ""))), html.escape(", ".join(v.get("redo_clips") or []))]
            for u, v in vet["users"].items()]
    return _table(["User", "p-value", "Verdict", "True style", "Truly consistent", "Clips to redo"], rows)


def study_table(study: dict) -> str:
    summ = study.get("summary", {})
    rows = []
    for pol, metrics in summ.get("policies", {}).items():
        for m in ("hand_translation_m", "hand_rotation_deg", "time_s"):
            s = metrics.get(m, {})
            rows.append([html.escape(pol), m, _fmt(s.get("mean"), 3), f"[{_fmt(s.get('lo'), 3)}, {_fmt(s.get('hi'), 3)}]",
                         str(s.get("n", ""))])
        rows.append([html.escape(pol), "success rate", _fmt(metrics.get("success_rate"), 2), "", ""])
    tests = [[m, html.escape(f"{t.get('a')} vs {t.get('b')}"), _fmt(t.get("statistic"), 3), _fmt(t.get("pvalue"), 3)]
             for m, t in summ.get("paired_tests", {}).items()]
    return (_table(["Policy", "Effort", "Mean", "95 % CI", "n"], rows)
            + "<p>Paired t-tests (per user):</p>" + _table(["Effort", "Pair", "t", "p"], tests)
            + ratio_table(summ))


def ratio_table(summ: dict) -> str:
    """The study's effort ratios (policy under test / baseline): ratio of means with its bootstrap CI,
    the geometric mean of the pair ratios, the paired t-test and Wilcoxon test over users."""
    ratios = summ.get("effort_ratios") or {}
    if not ratios:
        return ""
    rows = []
    for m, r in ratios.items():
        lo, hi = r.get("ci") or (None, None)
        t, w = r.get("ttest", {}), r.get("wilcoxon", {})
        rows.append([m, _fmt(r.get("ratio"), 2), f"[{_fmt(lo, 2)}, {_fmt(hi, 2)}]", _fmt(r.get("geomean"), 2),
                     f"t({_fmt(t.get('df'), 0)}) = {_fmt(t.get('statistic'), 2)}, p = {_fmt(t.get('pvalue'), 3)}",
                     f"W = {_fmt(w.get('statistic'), 1)}, p = {_fmt(w.get('pvalue'), 3)}"])
    first = next(iter(ratios.values()))
    head = (f"<p>Effort ratios {html.escape(str(first.get('a')))} / {html.escape(str(first.get('b')))} over "
            f"{summ.get('pairs', 'n/a')} (user, task) pairs, {summ.get('pairs_both_succeeded', 'n/a')} of them "
            "finished by both (a timed-out episode counts its effort up to the timeout); 95 % CI: bootstrap "
            "over users (docs/study.md):</p>")
    return head + _table(["Effort", "Ratio of means", "95 % CI", "Geometric mean of pair ratios",
                          "Paired t-test (users)", "Wilcoxon signed-rank (users)"], rows)


def validate_table(val: dict) -> str:
    rows = []
    for model, v in val.items():
        s = v.get("summary", {})
        top = s.get("top_cum_rot_err_deg", {})
        pvl = s.get("prediction_vs_label", {})
        hits = sum((s.get("limit_hit_steps") or {}).values())
        rows.append([html.escape(model), str(s.get("n_clips")), _fmt(pvl.get("trans_rmse_cm_s")),
                     _fmt(pvl.get("rot_err_deg_s")), _fmt(top.get("median")), str(hits),
                     str(s.get("clips_with_self_collision")), str(s.get("clips_with_workspace_exit")),
                     _fmt(s.get("manipulability_min"), 3)])
    return _table(["Model", "Clips", "Trans RMSE (cm/s)", "Rot err (deg/s)", "Top-10 % cum. rot err, median (deg)",
                   "Limit hits (steps)", "Self-collisions", "Workspace exits", "Min manipulability"], rows)


def provenance(ctx: RunContext, wall_this_run_s: float) -> dict:
    """Versions, config and times: ``wall_total_s`` is the whole pipeline's, the sum of every stage's recorded
    wall time (a stage kept from an earlier run counts the time it took then); ``wall_this_run_s`` is this
    invocation's, kept stages costing nothing."""
    from importlib.metadata import PackageNotFoundError, version

    vers: dict[str, str | None] = {}
    for pkg in ("cobot-handling", "numpy", "torch", "opencv-python-headless", "mcap", "pybullet", "dtaidistance",
                "rerun-sdk", "viser"):
        try:
            vers[pkg] = version(pkg)
        except PackageNotFoundError:
            vers[pkg] = None
    from cchp.demo.runner import code_fingerprint, pipeline_wall_s

    return {"python": platform.python_version(), "platform": platform.platform(), "versions": vers,
            "code_fingerprint": code_fingerprint(), "config": ctx.config, "stage_wall_s": {n: r["wall_s"] for n, r in ctx.done.items()},
            "stages_kept_from_earlier_run": [n for n, r in ctx.done.items() if r.get("skipped")],
            "wall_total_s": round(pipeline_wall_s(ctx.done), 2), "wall_this_run_s": round(wall_this_run_s, 2)}


def claim_rows(ctx: RunContext) -> dict:
    """The paper's claims beside this run's figures (:func:`cchp.demo.claims.claims`), with what the demo's
    own trainings are when the claims read them."""
    from cchp.demo.claims import claims

    s = {n: r["summary"] for n, r in ctx.done.items()}
    about = {"eval": f"the short trainings of this run ({ctx.config.get('train_steps')} optimiser steps each, "
                     f"{s.get('train', {}).get('models', 'train/models')})"}
    release = (s.get("eval_release") or {}).get("release") or {}
    if release.get("models"):
        about["eval_release"] = f"the released models ({release.get('name', 'v1')}): " + ", ".join(
            f"{row} ({m.get('steps')} steps)" if m.get("steps") else row for row, m in release["models"].items())
    return claims(s, about)


def results(ctx: RunContext, wall_this_run_s: float) -> dict:
    """``results.json``: the claims, Table I in the eval layout plus everything else the report shows."""
    s = {n: r["summary"] for n, r in ctx.done.items()}
    return {"format": "cchp.demo-results", "version": 1, "claims": claim_rows(ctx), "table1": s["eval"]["table"],
            "table1_release": (s.get("eval_release") or {}).get("table"),
            "vetting": s["vet"], "split": s["split"], "validate": s["validate"], "study": s["study"].get("summary"),
            "context": s["context"], "online_step_ms": s["run"]["step_ms"], "artifacts": artifacts(ctx),
            "provenance": provenance(ctx, wall_this_run_s)}


def artifacts(ctx: RunContext) -> dict:
    s = {n: r["summary"] for n, r in ctx.done.items()}
    return {"recording": s["run"]["recording"], "rerun": s["export"]["rrd"],
            "checkpoint": s["run"].get("checkpoint", f"{s['train']['models']}/cchp.pt"), "sim_mcap": s["validate"]["cchp"]["mcap"],
            "report": "report.html"}


_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}
th{background:#f0f0f0}td:first-child{text-align:left}figure{display:block;margin:1.5em 0}
img{display:block;max-width:100%;height:auto;border:1px solid #ddd}figcaption{font-size:0.95em;color:#444}
code{background:#f4f4f4;padding:1px 4px}table.claims td,table.claims th{text-align:left}
td.met,td.not-met,td.no-figure{white-space:nowrap}td.met{background:#dcf2dc;color:#0a5a0a;font-weight:600}td.not-met{background:#f8dede;color:#8a1010;font-weight:600}
td.no-figure{color:#777}td.unresolved{font-weight:400;font-style:italic}table.claims{font-size:0.9em}
table.claims td:nth-child(3),table.claims td:nth-child(4){font-variant-numeric:tabular-nums}
table.claims{table-layout:fixed;width:100%}table.claims th:nth-child(1){width:6.5em}
table.claims th:nth-child(2){width:24%}table.claims th:nth-child(3){width:17%}table.claims th:nth-child(4){width:21%}
table.claims th:nth-child(5){width:13%}table.claims td:first-child{white-space:normal}div.quote{font-size:0.85em;color:#555;font-style:italic;
margin-top:0.3em}"""

VERDICT_CLASS = {True: "met", False: "not-met", None: "no-figure"}


def claims_lead(doc: dict) -> str:
    """The claims' count line: how many are met, not met, without a figure (the table's first words)."""
    rows = doc["claims"]
    n_met, n_not = sum(c["met"] is True for c in rows), sum(c["met"] is False for c in rows)
    unresolved = sum(c.get("resolved") is False for c in rows)
    return (f"{n_met} of {len(rows)} claims met, {n_not} not met, {len(rows) - n_met - n_not} without a figure in "
            f"this run; {unresolved} of the verdicts are not resolved by their 95 % interval.")


def claims_section(res: dict) -> str:
    """The report's first section: each claim of the paper, verdict first, this run's figure and its interval,
    the paper's figure, the criterion."""
    doc = res["claims"]
    body = ""
    for c in doc["claims"]:
        cls = VERDICT_CLASS[c["met"]] + (" unresolved" if c.get("resolved") is False else "")
        quote = f"<div class='quote'>&ldquo;{html.escape(c['quote'])}&rdquo;</div>" if c.get("quote") else ""
        interval = "<br>".join(html.escape(part) for part in str(c.get("interval", "n/a")).split("; "))
        interval = interval.replace(": trans", ":<br>trans")  # who is compared, then one metric a line
        cells = (f"<td>{html.escape(c['claim'])}{quote}</td><td>{html.escape(c['run'])}</td><td>{interval}</td>"
                 f"<td>{html.escape(c['paper'])}</td><td>{html.escape(c['criterion'])}</td>")
        body += f"<tr><td class='{cls}'>{html.escape(c['verdict'])}</td>{cells}</tr>"
    head = "".join(f"<th>{h}</th>" for h in ("Verdict", "Claim", "This run", "95 % interval", "Paper", "Met when"))
    about = "".join(f"<li>{html.escape(kind)} from stage <code>{html.escape(src)}</code>: "
                    f"{html.escape(doc['about'].get(src) or 'models not named')}</li>"
                    for kind, src in (("Table I", doc["sources"].get("table")),
                                      ("User-study effort", doc["sources"].get("study"))) if src)
    if doc["sources"].get("paired"):
        about += ("<li>Table I intervals from stage <code>paired</code>: the same models on the same targets, "
                  "contexts and noise, clip by clip; target clips resampled within users (2000 draws); the noise "
                  "rows compare sqrt(Noisy<sup>2</sup> - Matching<sup>2</sup>) on the same targets (issue 32, "
                  "decision 1), overall and in each family; a verdict is <em>not resolved</em> where the interval "
                  "includes the criterion's boundary.</li>")
    return ("<h2 id='claims'>Claims of the paper, beside this run</h2>"
            f"<p class='lead'>{html.escape(claims_lead(doc))} Table I cells are (translational RMSE cm/s, "
            "rotational error deg/s), the lower the better; effort ratios are CCHP / MC.</p>"
            f"<ul>{about}</ul><table class='claims'><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")


def _header(ctx: RunContext, prov: dict) -> str:
    kept = prov["stages_kept_from_earlier_run"]
    resumed = (f" ({len(kept)} of {len(prov['stage_wall_s'])} stages kept from an earlier run; this invocation "
               f"{_fmt(prov['wall_this_run_s'], 1)} s)") if kept else ""
    return (f"<p>Seed {ctx.config['seed']}, {ctx.config['users']} simulated users x {ctx.config['clips_per_user']} "
            f"clips; total wall time {_fmt(prov['wall_total_s'], 1)} s, the sum of the stages' recorded times"
            f"{resumed}. All numbers below were computed by this pipeline.</p>")


def _figures(paths: list[str], label: str = "") -> str:
    return "".join(_img(p, f"{label}{Path(p).stem.replace('_', ' ')}") for p in paths)


def table_sections(ctx: RunContext, s: dict) -> list[str]:
    """Table I of the released models (when the run evaluated them) and of this run's short trainings."""
    out = []
    if s.get("eval_release"):
        out += ["<h2>Table I, released models: test errors (translational RMSE cm/s, rotational error deg/s)</h2>",
                table_one(s["eval_release"]["table"]), _figures(s["eval_release"].get("figures", []))]
    out += ["<h2>Table I" + (", short trainings of this run" if s.get("eval_release") else "")
            + ": test errors (translational RMSE cm/s, rotational error deg/s)</h2>",
            f"<p>Trained in this run: LSTM, RANP and CCHP {ctx.config['train_steps']} optimiser steps each, the "
            f"ablations {ctx.config['ablation_steps']} each, motion cloning fitted (the demo's time budget; the "
            f"default training is 1500 steps, see docs/model.md).</p>",
            f"<p>{html.escape(training_proof(s.get('train') or {}))}</p>",
            table_one(s["eval"]["table"]), _figures(s["eval"]["figures"])]
    return out


def training_proof(train: dict) -> str:
    """One sentence: each network's validation MSE at its first validation and its best (the trainer learns)."""
    parts = []
    for row, hist in (train.get("validation") or {}).items():
        if hist:
            best = min(hist, key=lambda h: h[1])
            parts.append(f"{row} {hist[0][1]:.3g} at step {hist[0][0]} -> {best[1]:.3g} at step {best[0]}")
    return ("Validation MSE (normalised twists), first validation -> best: " + "; ".join(parts) + ".") if parts else ""


def render_html(ctx: RunContext, res: dict) -> str:
    s = {n: r["summary"] for n, r in ctx.done.items()}
    vfigs = "".join(_figures(v["figures"], f"{m}: ") for m, v in s["validate"].items())
    lat = s["run"]["step_ms"]
    prov = res["provenance"]
    stage_rows = [[html.escape(n), _fmt(w, 1)] for n, w in prov["stage_wall_s"].items()]
    art = res["artifacts"]
    ctx_users = s["context"].get("users", {})
    parts = [
        "<h1>CCHP toolkit demo report</h1>", _header(ctx, prov), claims_section(res), *table_sections(ctx, s),
        "<h2>Per-user consistency (DTW + one-sided Welch t-test)</h2>", vetting_table(s["vet"], s["synth"]["truth"]),
        f"<p>Split: in-sample {', '.join(s['split']['in_sample_users'])}; out-sample "
        f"{', '.join(s['split']['out_sample_users'])}; {s['split']['n_train']} train clips.</p>",
        "<h2>Simulated Gen3 replay</h2>", validate_table(s["validate"]), vfigs,
        "<h2>Simulated user study: effort, CCHP with context vs motion cloning</h2>", study_table(s["study"]),
        "<h2>Five-minute new-user context</h2>",
        f"<p>{s['context']['clips']} clips recorded from a simulated new user in {_fmt(s['context']['wall_s'], 1)} s "
        f"of compute; verdicts: "
        + html.escape(", ".join(f"{u}: {v.get('status')} (p={_fmt(v.get('p_value'), 3)})" for u, v in ctx_users.items()))
        + "</p>",
        "<h2>Online policy</h2>",
        f"<p>{s['run']['frames']} frames of {html.escape(s['run']['recording'])}: step latency p50 {_fmt(lat['p50'], 3)} ms, "
        f"p99 {_fmt(lat['p99'], 3)} ms, max {_fmt(lat['max'], 3)} ms.</p>",
        "<h2>Artifacts</h2>", _table(["What", "Path"], [[k, f"<code>{html.escape(v)}</code>"] for k, v in art.items()]),
        "<h2>Provenance</h2>", _table(["Stage", "Wall time (s)"], stage_rows + [["all stages", _fmt(prov["wall_total_s"], 1)]]),
        _table(["Package", "Version"], [[k, html.escape(str(v))] for k, v in prov["versions"].items()]
               + [["toolkit source (sha256, 16 digits)", f"<code>{html.escape(prov['code_fingerprint'])}</code>"]]),
    ]
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>CCHP demo report</title>"
            f"<style>{_CSS}</style></head><body>{''.join(parts)}</body></html>")
