"""The demo report as a person sees it (headless Chromium): the claims come first, every figure is readable."""

import importlib.util
import json
import pathlib

from cchp.demo.report import render_html, results

_spec = importlib.util.spec_from_file_location("page_demo_summaries",
                                               pathlib.Path(__file__).with_name("demo_summaries.py"))
_fx = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fx)

#: narrowest a figure may be drawn (px, 1280 px window): a 900 px figure's 10 pt labels stay readable
MIN_FIGURE_PX = 600

_INSPECT = """JSON.stringify({
  firstSection: document.querySelector('h2').id,
  sectionsBeforeClaims: [...document.querySelectorAll('h2')].findIndex(h => h.id === 'claims'),
  claims: [...document.querySelectorAll('table.claims tbody tr')].map(
      r => [r.cells[1].innerText, r.cells[0].innerText]),
  lead: document.querySelector('p.lead').innerText,
  figures: [...document.querySelectorAll('img')].map(
      i => ({src: i.getAttribute('src'), width: i.getBoundingClientRect().width, loaded: i.complete && i.naturalWidth > 0}))
})"""


def _inspect(page) -> dict:
    r = page._call("Runtime.evaluate", expression=_INSPECT, returnByValue=True)  # tests/browser.py's one CDP call
    return json.loads(r["result"]["value"])


def test_report_leads_with_the_claims_and_draws_figures_readably(browser, tmp_path):
    # the released models' table (the paper's cells) and a study where CCHP needs 0.8 x MC's effort: mixed verdicts
    ctx = _fx.fixture_run(tmp_path, study=_fx.study_doc(ratio=0.8))
    html = render_html(ctx, results(ctx, 3.0))
    (tmp_path / "report.html").write_text(html)
    with browser.Page(browser.PATH) as page:
        page.open((tmp_path / "report.html").as_uri(), until="Claims of the paper", settle_s=0.5)
        seen = _inspect(page)
        page.screenshot(tmp_path / "report.png")
    assert seen["firstSection"] == "claims" and seen["sectionsBeforeClaims"] == 0
    verdicts = [v for _, v in seen["claims"]]  # each row's first cell: its verdict
    assert len(verdicts) == 24 and {"met", "not met", "no figure in this run"} <= set(verdicts)
    assert all(v in ("met", "not met", "met, not resolved", "not met, not resolved", "no figure in this run")
               for v in verdicts)
    assert any(c.startswith("User study") for c, _ in seen["claims"])
    assert seen["lead"].startswith(f"{verdicts.count('met') + verdicts.count('met, not resolved')} of 24 claims met")
    assert len(seen["figures"]) == 3
    for f in seen["figures"]:
        assert f["loaded"], f
        assert f["width"] >= MIN_FIGURE_PX, f
    assert (tmp_path / "report.png").stat().st_size > 10_000
