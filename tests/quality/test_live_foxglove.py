"""`cchp context new-user --live --simulate --foxglove`: a Foxglove WebSocket client watching an accelerated
simulated sitting receives the hand, the box and the cue topics, byte for byte as the session recording holds
them, and the sitting still writes its context."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from collect import open_recording, topics
from collect.protocol import CueSpec, Protocol

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

WANTED = (topics.HAND_3D, topics.BOX_TRACK, "/cue")
LABELS = ["tx+", "ry-", "tz+", "tx+", "ry-", "tz+"]  # each label twice: every clip can be vetted
URL_LINE = "foxglove: watch live at "


def _protocol(path: Path) -> Path:
    Protocol("short-6", tuple(CueSpec(i, lab, 1.5, 0.5) for i, lab in enumerate(LABELS)), countdown_s=0.5).save(path)
    return path


class _Lines(threading.Thread):
    """Reads a pipe line by line (so it never fills); ``url`` is set from the Foxglove log line."""

    def __init__(self, pipe) -> None:
        super().__init__(daemon=True)
        self.pipe, self.lines, self.url, self.found = pipe, [], None, threading.Event()

    def run(self) -> None:
        for line in self.pipe:
            self.lines.append(line)
            if URL_LINE in line and self.url is None:
                self.url = line.split(URL_LINE, 1)[1].split()[0]
                self.found.set()
        self.found.set()  # the command ended (without the line, if it never came)


def test_a_viewer_of_a_simulated_new_user_sitting_receives_the_hand_box_and_cue_topics(tmp_path, foxglove_client):
    out = tmp_path / "NEW01"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cchp.cli", "context", "new-user", "--live", "--simulate", "--sim-seed", "2",
         "--speed", "2.5", "--protocol", str(_protocol(tmp_path / "p.json")), "--no-page", "--foxglove",
         "--foxglove-port", "0", "-o", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    err, stdout = _Lines(proc.stderr), _Lines(proc.stdout)
    err.start()
    stdout.start()
    client = None
    try:
        assert err.found.wait(60) and err.url, "".join(err.lines)
        assert err.url.startswith("ws://127.0.0.1:")  # port 0: a free one, named in the log line
        client = foxglove_client.Client(err.url, WANTED, max_s=120)
        client.start()
        assert client.connected.wait(10)
        assert proc.wait(timeout=120) == 0, "".join(err.lines)
    finally:
        if proc.poll() is None:
            proc.kill()
        if client is not None:
            client.done.set()
            client.join(timeout=20)
    err.join(timeout=5)
    stdout.join(timeout=5)
    summary = json.loads(stdout.lines[-1])
    assert summary["event"] == "summary" and summary["complete"] and summary["clips_kept"] == len(LABELS)
    assert client.error is None and not client.is_alive() and client.closed_by_server  # the command closed it
    assert client.subprotocol in foxglove_client.SUBPROTOCOLS
    stored = {(t, m.publish_time): m.data for t, _, m in open_recording(out / "session.mcap").raw_messages(WANTED)}
    for topic in WANTED:
        got = [(t, payload) for tp, t, payload in client.got if tp == topic]
        n = sum(1 for tp, _ in stored if tp == topic)
        # all but what was sent before the client had connected and subscribed (a fraction of a second)
        assert n > 0 and len(got) >= 0.8 * n, (topic, len(got), n, client.refused)
        assert all(stored[(topic, t)] == payload for t, payload in got), topic
    hand = [json.loads(p) for tp, _, p in client.got if tp == topics.HAND_3D]
    assert any(any(c > 0 for c in m["confidence"]) for m in hand)  # the simulated user's hand, seen live
