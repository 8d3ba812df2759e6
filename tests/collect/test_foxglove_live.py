"""`record(tap=...)` served live over Foxglove's WebSocket protocol: a client receives what the MCAP holds."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect import topics
from collect.box import default_box
from collect.cameras import VideoFileSource
from collect.detectors import SyntheticDetector
from collect.foxglove_live import FoxgloveTap, foxglove_server
from collect.recorder import RecorderConfig, record
from collect import open_recording
from collect.render import stereo_rig, write_videos

MODEL = default_box()
CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
START = 1_700_000_000 * 10**9
N = 20
WANTED = (topics.HAND_3D, topics.BOX_TRACK, topics.per_camera(topics.CAMERA_CALIBRATION, "cam0"))


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("fox")
    k = np.arange(N) / N
    R = np.stack([np.eye(3)] * N)
    t = np.stack([0.05 * np.sin(2 * np.pi * k), 0.02 * k, 0.2 + 0 * k], axis=1)
    paths = write_videos(CALIB, MODEL, R, t, d, supersample=1)
    CALIB.save(d / "calib.json")
    return d, paths


def _wait_until(cond, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.005)
    return cond()


def test_a_websocket_client_receives_the_hand_and_box_topics_as_recorded(videos, tmp_path, foxglove_client):
    d, paths = videos
    hand = np.array([-0.15, 0.0, 0.25]) + np.random.default_rng(0).uniform(-0.08, 0.08, (N, 21, 3))
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START))
    out = tmp_path / "live.mcap"
    gate, seen = {}, []

    def wait_for_viewer(p, writer):  # the second pair (both channels exist by then) waits for the client
        seen.append(p.t_ns)
        if len(seen) == 2:
            gate["t_ns"] = p.t_ns
            assert _wait_until(lambda: all(tap.watched(t) for t in WANTED))

    with foxglove_server(port=0) as tap:
        client = foxglove_client.Client(tap.url, WANTED)
        client.start()
        summary = record(out, srcs, CALIB, MODEL, SyntheticDetector(CALIB, hand, noise_px=1.0), None,
                         RecorderConfig("U", "H"), on_pair=wait_for_viewer, tap=tap)
        client.done.set()
        client.join(timeout=20)
    assert client.error is None and not client.is_alive()
    assert client.subprotocol in foxglove_client.SUBPROTOCOLS and summary.pairs == N and tap.failed == 0
    rec = open_recording(out)
    stored = {(t, m.publish_time): m.data for t, _, m in rec.raw_messages(WANTED)}
    for topic, t_ns, payload in client.got:
        assert stored[(topic, t_ns)] == payload, topic  # the same bytes at the same publish time
    for topic in (topics.HAND_3D, topics.BOX_TRACK):
        got = {t for tp, t, _ in client.got if tp == topic}
        after_gate = {t for tp, t in stored if tp == topic and t > gate["t_ns"]}
        assert len(after_gate) == N - 2 and after_gate <= got, topic  # every pair once the viewer watched
    # the camera calibration was written before anyone could subscribe: it is sent again on subscription
    assert any(tp == WANTED[2] for tp, _, _ in client.got)


def test_a_failing_channel_is_counted_and_the_recording_goes_on(capsys):
    class _Broken:
        def log(self, data, log_time=None):
            raise RuntimeError("sink gone")

    tap = FoxgloveTap(context=None)
    tap._channels["/box/track"] = _Broken()
    for i in range(3):
        tap("/box/track", "cchp.BoxTrack", b"{}", i)
    assert tap.failed == 3 and tap.published == 0
    err = capsys.readouterr().err
    assert err.count("foxglove: publishing /box/track failed") == 1 and "sink gone" in err


def test_a_busy_port_is_one_line_before_anything_is_recorded(videos, tmp_path, cli):
    d, paths = videos
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(DataError, match=f"127.0.0.1:{port}: the port is in use"):
            with foxglove_server(port=port):
                pass
        out = tmp_path / "busy.mcap"
        r = cli("collect", "record", "--cam0", paths[0], "--cam1", paths[1], "--calibration", d / "calib.json",
                "--user", "U", "--handler", "H", "--protocol", "none", "--foxglove", "--foxglove-port", port,
                "-o", out)
    assert r.code == 1 and len(r.err_lines) == 1 and "Traceback" not in r.err, r.err
    assert r.err_lines[0].startswith("cchp: error: cannot start the Foxglove server") and "--foxglove-port" in r.err
    assert not out.exists()
