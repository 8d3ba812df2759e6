"""A Foxglove WebSocket client for the tests that watch a live session as the Foxglove app would.

foxglove-sdk's server (0.30.3) refuses, now and then, a subscription that arrives within a fraction of a
millisecond of the channel's advertisement to an already connected client: it answers with a status
``Unknown channel ID: N`` and never sends that channel. A client on the same machine that subscribes as
soon as it reads the advertisement hits that window (the live Foxglove test's client got no message on
``/hand/keypoints`` in about one run in six); this client sends a refused subscription again, a little
later, as often as it is refused (``refused`` counts them). Channels that exist when a client connects are
never refused.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
import time

_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")

#: the SDK's subprotocol; the same wire format as the older name the Foxglove app also offers
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class Client(threading.Thread):
    """A Foxglove WebSocket client: subscribes to ``wanted`` topics as they are advertised and keeps every
    message frame as ``(topic, timestamp_ns, payload)``; ends once ``done`` is set and 0.5 s pass quietly, or
    ``max_s`` after it connected."""

    def __init__(self, url: str, wanted, max_s: float = 20.0) -> None:
        super().__init__(daemon=True)
        self.url, self.wanted, self.done, self.got, self.error = url, tuple(wanted), threading.Event(), [], None
        self.max_s = max_s
        self.connected = threading.Event()  # set once the WebSocket is open
        self.subprotocol = None
        self.refused = 0  # subscriptions the server refused as an unknown channel (each sent again)
        self.closed_by_server = False  # the server closed the connection cleanly (its command ended)

    def run(self) -> None:
        try:
            asyncio.run(self._run())
        except Exception as e:  # reported by the test
            self.error = e

    async def _run(self) -> None:
        import websockets

        by_sub: dict[int, str] = {}  # subscription id (= channel id) -> topic
        advertised: set[int] = set()  # wanted channels advertised and not withdrawn
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS) as ws:
            self.subprotocol = ws.subprotocol
            self.connected.set()
            deadline = time.monotonic() + self.max_s
            while time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except websockets.ConnectionClosedOK:  # a clean close: the server's command has ended
                    self.closed_by_server = True
                    return
                except TimeoutError:
                    if self.done.is_set():
                        return
                    continue
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "advertise":
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in op["channels"] if c["topic"] in self.wanted]
                        by_sub.update({c["id"]: c["topic"] for c in op["channels"] if c["topic"] in self.wanted})
                        advertised.update(s["id"] for s in subs)
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif op["op"] == "unadvertise":
                        advertised.difference_update(op.get("channelIds", ()))
                    elif op["op"] == "status" and (m := _UNKNOWN_CHANNEL.search(op.get("message", ""))):
                        cid = int(m.group(1))
                        if cid in advertised:  # advertised, not withdrawn: the server's race, not a gone channel
                            self.refused += 1
                            await asyncio.sleep(0.01)
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid}]}))
                elif frame[0] == 1:  # Message Data: opcode, uint32 subscription id, uint64 time, payload
                    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                    self.got.append((by_sub[sub], t_ns, bytes(frame[13:])))
