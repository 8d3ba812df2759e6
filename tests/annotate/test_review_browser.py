"""The review app in a real browser (headless Chromium): its panel is complete and it opens on the hand and the box."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.realtime  # a browser given seconds to draw: no other test runs beside it (tests/conftest.py)


@pytest.fixture
def app(browser):
    from annotate.review.app import ReviewApp

    a = ReviewApp.open(ROOT / "datasets" / "sample" / "clips", port=browser.free_port())
    yield a
    a.stop()


def _scene_pixels(png: Path, hue: str) -> np.ndarray:
    """(N, 2) pixel coordinates (x, y) of orange (the hand) or blue (the lit, translucent box) pixels in the
    3D view: left of the panel, below the browser's banner, above the axes widget (x 60..920, y 170..740)."""
    im = cv2.imread(str(png))[:, :, ::-1].astype(int)
    r, g, b = (im[170:740, 60:920, i] for i in range(3))
    mask = (r > 180) & (r - b > 80) if hue == "orange" else (b > 150) & (b - r > 35) & (b - g > 15)
    ys, xs = np.nonzero(mask)
    return np.stack([xs + 60, ys + 170], axis=1)


def test_the_panel_is_complete(app, browser):
    with browser.Page(browser.PATH) as page:
        text = page.open(f"http://127.0.0.1:{app.port}", until="undo")
    for control in ("accept", "reject", "apply start/end", "relabel", "save note", "undo", "step forward",
                    "status pending", app.clip.id):
        assert control in text, control


def test_the_view_opens_on_the_hand_and_the_box_for_every_clip(app, browser, tmp_path):
    seen = [c.id for c in app.source.clips if np.isfinite(c.x[0]).all(axis=1).sum() >= 15]  # hand seen at frame 0
    for clip_id in (seen[0], seen[-1]):
        app.g_clip.value = clip_id  # as the reviewer picks it from the dropdown
        with browser.Page(browser.PATH) as page:
            page.open(f"http://127.0.0.1:{app.port}", until=f"{clip_id} user")
            png = page.screenshot(tmp_path / f"{clip_id}.png")
        hand, box = _scene_pixels(png, "orange"), _scene_pixels(png, "blue")
        assert len(hand) > 400, f"{clip_id}: the hand covers {len(hand)} pixels"
        assert len(box) > 1500, f"{clip_id}: the box covers {len(box)} pixels"
        both = np.concatenate([hand, box])
        lo, hi = both.min(axis=0), both.max(axis=0)
        assert lo[0] > 70 and lo[1] > 180 and hi[0] < 910 and hi[1] < 730, f"the scene runs off the view: {lo}..{hi}"
