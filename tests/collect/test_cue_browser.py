"""The cue display in a real browser (headless Chromium): the cue text and the box fill the view."""

from __future__ import annotations

import importlib.util
import socket
from pathlib import Path

import cv2
import numpy as np
import pytest

from collect.cue_display import CueDisplay, cue_schedule
from collect.protocol import default_protocol

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("cchp_tests_browser_cue", ROOT / "tests" / "browser.py")
browser = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(browser)


@pytest.fixture(scope="module")
def chromium():
    path = browser.chromium()
    if path is None:
        pytest.skip("no Chromium and it could not be installed (Debian's chromium package, as root)")
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_cue_page_shows_the_cue_and_the_box(chromium, tmp_path):
    proto = default_protocol(seed=0)
    with CueDisplay(proto, port=_free_port()) as disp:
        first = cue_schedule(proto, 0)[0]
        disp.on_event(first)
        with browser.Page(chromium) as page:
            text = page.open(disp.url, until=first.cue.label)
            png = page.screenshot(tmp_path / "cue.png")
    assert "next" in text and f"type {first.cue.motion.type}" in text
    im = cv2.imread(str(png))[:, :, ::-1].astype(int)
    r, g, b = (im[170:740, 60:920, i] for i in range(3))
    box = np.argwhere((r > 150) & (r - b > 60) & (g > 80))  # the orange cue box, lit
    assert len(box) > 1500, f"the box covers {len(box)} pixels"  # some 3000 framed; a speck from viser's default camera
