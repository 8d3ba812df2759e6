"""The new-user cue page: the cue, a redo's origin, the time left, the progress, the counts and the verdict
table, in the page's elements and (slow) in a real browser (headless Chromium)."""

from __future__ import annotations

import socket

import pytest

from collect.cue_display import ScheduledCue
from collect.protocol import CueSpec
from quality.context import new_user_protocol
from quality.cue_page import NewUserPage

P = new_user_protocol()
REDO = CueSpec(32, P.cues[20].label, 5.0, 1.5)
ROWS = [{"cue": 3, "label": P.cues[3].label, "attempts": 1, "verdict": "kept", "reason": "close"},
        {"cue": 20, "label": P.cues[20].label, "attempts": 1, "verdict": "redo", "reason": "far <b>"},
        {"cue": 21, "label": P.cues[21].label, "attempts": 1, "verdict": "waiting", "reason": ""}]


def _page(port: int) -> NewUserPage:
    return NewUserPage(P, port=port, redo_of={32: 20}.get, n_cues=lambda: 33, time_left=lambda t: 192.4 - t / 1e9)


def _fill(page: NewUserPage) -> None:
    for k in range(4):  # four cues done
        page.on_event(ScheduledCue(0, "end", P.cues[k]))
    page.on_event(ScheduledCue(0, "countdown", REDO))
    page.update(0)
    page.show_clips(ROWS, {"kept": 1, "to_redo": 1, "waiting": 1})


def test_the_page_elements_say_the_redo_the_time_left_the_progress_and_the_verdicts():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with _page(port) as page:
        _fill(page)
        assert f"next: `{REDO.label}`" in page._label.content and "redo of cue 21" in page._label.content
        assert page._left.content == "**time left:** 3:12"
        assert page._progress.value == pytest.approx(100 * 4 / 33)
        assert "**to redo** 1" in page._counts.content
        table = page._table.content
        assert table.count("<tr title=") == 3 and ">kept<" in table and ">redo<" in table and ">waiting<" in table
        assert "far &lt;b&gt;" in table and "<b>" not in table  # a reason (the row's tooltip) is escaped
        page.update(int(60e9))
        assert page._left.content == "**time left:** 2:12"


@pytest.mark.slow
def test_the_page_in_a_browser(browser, tmp_path):
    with _page(browser.free_port()) as page:
        _fill(page)
        with browser.Page(browser.PATH) as tab:
            text = tab.open(page.url, until="time left")
            tab.screenshot(tmp_path / "page.png")
    assert f"next: {REDO.label}" in text and "redo of cue 21" in text
    assert "time left: 3:12" in text and "to redo 1" in text
    for word in ("kept", "redo", "waiting"):
        assert word in text
