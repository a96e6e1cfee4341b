"""A small Foxglove WebSocket client on the `websockets` package: what the Foxglove app does to watch.

The protocol (github.com/foxglove/ws-protocol): the client offers a subprotocol, the server sends
``serverInfo`` and ``advertise`` (JSON text frames: one entry per channel with id, topic, encoding,
schemaName, schema), the client sends ``subscribe`` with its own subscription ids, and the server sends
each message as a binary frame: opcode 0x01, subscription id (uint32 LE), log time (uint64 LE, ns), payload.
foxglove-sdk 0.30 speaks the protocol as ``foxglove.sdk.v1``; ``foxglove.websocket.v1`` is the name older
servers and clients use, so both are offered.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    log_time_ns: int
    payload: bytes

    def json(self) -> Any:
        return json.loads(self.payload)


@dataclass
class LiveClient:
    url: str
    ws: ClientConnection | None = None
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> advertised channel
    server_info: dict[str, Any] = field(default_factory=dict)
    _sub_topic: dict[int, str] = field(default_factory=dict)

    def open(self, timeout_s: float = 10.0) -> LiveClient:
        cm = connect(self.url, subprotocols=SUBPROTOCOLS, open_timeout=timeout_s)  # type: ignore[arg-type]
        self.ws = cm.__enter__()  # (websockets 17: a connection is used as a context manager)
        return self

    def close(self) -> None:
        if self.ws is not None:
            self.ws.__exit__(None, None, None)
            self.ws = None

    @property
    def subprotocol(self) -> str | None:
        return None if self.ws is None else self.ws.subprotocol

    def __enter__(self) -> LiveClient:
        return self.open() if self.ws is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _handle_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch
        elif msg.get("op") == "unadvertise":
            ids = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in ids}

    def wait_advertised(self, topics: list[str], timeout_s: float = 10.0) -> None:
        end = time.monotonic() + timeout_s
        while not all(t in self.channels for t in topics):
            self._recv_one(end - time.monotonic())

    def subscribe(self, topics: list[str]) -> None:
        assert self.ws is not None
        subs = []
        for i, topic in enumerate(topics, start=len(self._sub_topic) + 1):
            self._sub_topic[i] = topic
            subs.append({"id": i, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _recv_one(self, timeout_s: float) -> Received | None:
        assert self.ws is not None
        frame = self.ws.recv(timeout=max(timeout_s, 0.0))
        if isinstance(frame, str):
            self._handle_text(frame)
            return None
        if frame[0] != OP_MESSAGE_DATA:
            return None
        sub_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
        return Received(self._sub_topic.get(sub_id, "?"), log_time_ns, bytes(frame[13:]))

    def receive(self, until: dict[str, int], timeout_s: float) -> dict[str, list[Received]]:
        """Messages until each topic in ``until`` has that many (or the time is up: TimeoutError)."""
        got: dict[str, list[Received]] = {t: [] for t in until}
        end = time.monotonic() + timeout_s
        while any(len(got[t]) < n for t, n in until.items()):
            left = end - time.monotonic()
            if left <= 0:
                counts = {t: len(v) for t, v in got.items()}
                raise TimeoutError(f"live view: only {counts} within {timeout_s:g} s")
            r = self._recv_one(left)
            if r is not None and r.topic in got:
                got[r.topic].append(r)
        return got
