"""`cchp live` with a Foxglove server: a WebSocket client watching the session receives the hand, the box and
the twists sent, byte for byte as the recording holds them."""

from __future__ import annotations

import time

import pytest

from cchp.checkpoint import load_model
from cchp.live import LiveConfig, UdpRobot, run_live
from cchp.policy.online import OnlinePolicy
from cchp.robot.udp import TwistReceiver
from collect import open_recording, topics
from collect.foxglove_live import foxglove_server

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

WANTED = (topics.HAND_3D, topics.BOX_TRACK, "/live/twist")


def test_a_viewer_of_a_live_session_receives_the_hand_box_and_twist_topics(make_rig, mc_checkpoint, tmp_path,
                                                                           foxglove_client):
    out = tmp_path / "live.mcap"
    with foxglove_server(port=0) as tap:
        client = foxglove_client.Client(tap.url, WANTED)
        client.start()
        assert client.connected.wait(10)  # connected before the session starts; each channel is subscribed as
        time.sleep(0.2)                   # it is advertised
        with TwistReceiver(lambda twist, datagram: None) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
            s = run_live(out, make_rig(), OnlinePolicy(load_model(mc_checkpoint)), robot,
                         LiveConfig(stall_timeout_s=0.2), tap=tap)
        client.done.set()
        client.join(timeout=20)
    # the SDK's server refuses now and then a subscription sent right after the advertisement (the client sends
    # it again: tests/foxglove_client.py); before the client did, such a run got no message on that topic
    assert client.error is None and not client.is_alive() and tap.failed == 0 and s.fault is None
    stored = {(t, m.publish_time): m.data for t, _, m in open_recording(out).raw_messages(WANTED)}
    for topic in WANTED:
        got = [(t, payload) for tp, t, payload in client.got if tp == topic]
        n = sum(1 for tp, _ in stored if tp == topic)
        assert n > 0 and len(got) >= 0.8 * n, (topic, len(got), n)  # all but the first while subscribing
        assert all(stored[(topic, t)] == payload for t, payload in got), topic
