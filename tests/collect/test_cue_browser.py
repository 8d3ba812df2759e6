"""The cue display in a real browser (headless Chromium): the cue text and the box fill the view."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from collect.cue_display import CueDisplay, cue_schedule
from collect.protocol import default_protocol

pytestmark = pytest.mark.realtime  # a browser given seconds to draw: no other test runs beside it (tests/conftest.py)


def test_the_cue_page_shows_the_cue_and_the_box(browser, tmp_path):
    proto = default_protocol(seed=0)
    with CueDisplay(proto, port=browser.free_port()) as disp:
        first = cue_schedule(proto, 0)[0]
        disp.on_event(first)
        with browser.Page(browser.PATH) as page:
            text = page.open(disp.url, until=first.cue.label)
            # viser frames the box with a camera message that can come after the text (under load, seconds
            # later): look again for up to 10 s before calling the box missing
            deadline = time.monotonic() + 10.0
            while True:
                box = _cue_box(page.screenshot(tmp_path / "cue.png"))
                if len(box) > 1500 or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
    assert "next" in text and f"type {first.cue.motion.type}" in text
    assert len(box) > 1500, f"the box covers {len(box)} pixels"  # some 3000 framed; a speck from viser's default camera


def _cue_box(png) -> np.ndarray:
    """The pixels (k, 2) of the orange cue box, lit, in the view's middle."""
    im = cv2.imread(str(png))[:, :, ::-1].astype(int)
    r, g, b = (im[170:740, 60:920, i] for i in range(3))
    return np.argwhere((r > 150) & (r - b > 60) & (g > 80))
