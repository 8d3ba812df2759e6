"""A Foxglove WebSocket client for the tests that watch a live session as the Foxglove app would."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

#: the SDK's subprotocol; the same wire format as the older name the Foxglove app also offers
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class Client(threading.Thread):
    """A Foxglove WebSocket client: subscribes to ``wanted`` topics as they are advertised and keeps every
    message frame as ``(topic, timestamp_ns, payload)``; ends once ``done`` is set and 0.5 s pass quietly."""

    def __init__(self, url: str, wanted) -> None:
        super().__init__(daemon=True)
        self.url, self.wanted, self.done, self.got, self.error = url, tuple(wanted), threading.Event(), [], None
        self.connected = threading.Event()  # set once the WebSocket is open
        self.subprotocol = None

    def run(self) -> None:
        try:
            asyncio.run(self._run())
        except Exception as e:  # reported by the test
            self.error = e

    async def _run(self) -> None:
        import websockets

        by_sub: dict[int, str] = {}
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS) as ws:
            self.subprotocol = ws.subprotocol
            self.connected.set()
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    if self.done.is_set():
                        return
                    continue
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "advertise":
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in op["channels"] if c["topic"] in self.wanted]
                        by_sub.update({c["id"]: c["topic"] for c in op["channels"] if c["topic"] in self.wanted})
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif frame[0] == 1:  # Message Data: opcode, uint32 subscription id, uint64 time, payload
                    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                    self.got.append((by_sub[sub], t_ns, bytes(frame[13:])))
