"""A raw pymavlink ground station on its own UDP socket, for sim_bridge's wire tests
(tests/integration/sim_bridge/: the `bridge` fixture of its conftest.py puts a SimServer behind it)."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import development as mavlink

NAN = math.nan


class Client:
    """A pymavlink GCS (245/190) on its own UDP socket: the sim's remote port points here."""

    def __init__(self, sysid: int = 245, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.server: tuple[str, int] | None = None
        self.raw: list[bytes] = []

    def send(self, msg: Any) -> None:
        assert self.server is not None
        self.sock.sendto(msg.pack(self.mav), self.server)

    def send_raw(self, data: bytes) -> None:
        assert self.server is not None
        self.sock.sendto(data, self.server)

    def recv_until(self, pred: Callable[[Any], bool], timeout_s: float = 3.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg in self.poll():
                if pred(msg):
                    return msg
        return None

    def poll(self) -> list[Any]:
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        self.raw.append(data)
        return [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def collect(self, seconds: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            out.extend(self.poll())
        return out

    def command(
        self, command: int, *params: float, target: tuple[int, int] = (1, 1), timeout_s: float = 2.0
    ) -> Any:
        p = list(params) + [NAN] * (7 - len(params))
        self.send(self.mav.command_long_encode(target[0], target[1], command, 0, *p))
        return self.recv_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s)

    def close(self) -> None:
        self.sock.close()
