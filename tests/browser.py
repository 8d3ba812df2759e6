"""Headless Chromium for the tests that look at a page as a person would (Debian's ``chromium``).

:func:`chromium` returns the browser's path, or None when there is none: the tests never install it
(``make test`` does, with ``make chromium``: Debian's package, as root with apt-get). :class:`Page`
drives one tab over the DevTools protocol (a websocket to 127.0.0.1): open a URL, wait until the page's
text holds what the test looks for (the toolkit's pages fill in over their own websocket, after the
load event), then take the page's text or a screenshot.
"""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path


def chromium() -> str | None:
    """The path of Chromium on PATH (``chromium`` or ``chromium-browser``), or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Page:
    """One headless Chromium with one tab, 1280 x 800, software WebGL. Use as a context manager."""

    def __init__(self, browser: str) -> None:
        self._profile = tempfile.TemporaryDirectory(prefix="cchp-chromium-", ignore_cleanup_errors=True)
        port = free_port()
        self._proc = subprocess.Popen(
            [browser, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--window-size=1280,800", "--hide-scrollbars", f"--remote-debugging-port={port}",
             f"--user-data-dir={self._profile.name}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self._ids = itertools.count(1)
        deadline = time.time() + 60
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    tabs = [t for t in json.load(r) if t.get("type") == "page"]
                if tabs:
                    break
            except OSError:
                pass
            if time.time() > deadline:
                self.close()
                raise RuntimeError("Chromium did not start its DevTools endpoint")
            time.sleep(0.2)
        from websockets.sync.client import connect

        self._ws = connect(tabs[0]["webSocketDebuggerUrl"], max_size=2**26)
        self._call("Emulation.setDeviceMetricsOverride", width=1280, height=800, deviceScaleFactor=1, mobile=False)

    def _call(self, method: str, **params) -> dict:
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=60))
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def open(self, url: str, until: str, timeout: float = 60.0, settle_s: float = 2.0) -> str:
        """Load ``url`` and wait until the page's text contains ``until``; returns the text."""
        self._call("Page.navigate", url=url)
        deadline = time.time() + timeout
        while time.time() < deadline:
            text = self.text()
            if until in text:
                time.sleep(settle_s)  # fade-ins and the first frames of the 3D view
                return self.text()
            time.sleep(0.3)
        raise AssertionError(f"{url} never showed {until!r}; it shows {self.text()[:300]!r}")

    def text(self) -> str:
        r = self._call("Runtime.evaluate", expression="document.body ? document.body.innerText : ''")
        return r.get("result", {}).get("value", "")

    def screenshot(self, out: Path) -> Path:
        out.write_bytes(base64.b64decode(self._call("Page.captureScreenshot", format="png")["data"]))
        return out

    def close(self) -> None:
        try:
            self._ws.close()
        except Exception:  # the browser may already be gone
            pass
        self._proc.kill()
        self._proc.wait(timeout=30)
        self._profile.cleanup()

    def __enter__(self) -> "Page":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
