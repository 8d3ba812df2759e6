"""The new-user cue page in a real browser (headless Chromium): the cue, a redo's origin, the time left, the
counts and the verdict table."""

from __future__ import annotations

from collect.cue_display import ScheduledCue
from collect.protocol import CueSpec
from quality.context import new_user_protocol
from quality.cue_page import NewUserPage


def test_the_page_shows_the_redo_the_time_left_and_the_verdicts(browser, tmp_path):
    p = new_user_protocol()
    redo = CueSpec(32, p.cues[20].label, 5.0, 1.5)
    rows = [{"cue": 3, "label": p.cues[3].label, "attempts": 1, "verdict": "kept", "reason": "close"},
            {"cue": 20, "label": p.cues[20].label, "attempts": 1, "verdict": "redo", "reason": "far <b>"},
            {"cue": 21, "label": p.cues[21].label, "attempts": 1, "verdict": "waiting", "reason": ""}]
    with NewUserPage(p, port=browser.free_port(), redo_of={32: 20}.get, n_cues=lambda: 33,
                     time_left=lambda t: 192.4 - t / 1e9) as page:
        page.on_event(ScheduledCue(0, "countdown", redo))
        page.update(0)
        page.show_clips(rows, {"kept": 1, "to_redo": 1, "waiting": 1})
        with browser.Page(browser.PATH) as tab:
            text = tab.open(page.url, until="time left")
            tab.screenshot(tmp_path / "page.png")
    assert f"next: {redo.label}" in text and "redo of cue 21" in text
    assert "time left: 3:12" in text and "to redo 1" in text
    for word in ("kept", "redo", "waiting"):
        assert word in text
    table = NewUserPage.table_html(rows)
    assert "far &lt;b&gt;" in table and "<b>" not in table  # a reason is escaped (it is the row's tooltip)
