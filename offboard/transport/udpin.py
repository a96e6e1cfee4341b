"""The client's ``udpin`` socket (boundary: one UDP socket): pymavlink's ``mavudp`` server side with a
link policy of one peer (docs/signing.md, "Who the client talks to").

pymavlink's udpin keeps a set of every address that ever sent it a datagram and sends each frame to all
of them: any local program that sends one byte then receives the flight's traffic, and a set that grows
while another thread iterates it ends the heartbeat thread ("Set changed size during iteration"). Here:

- before the vehicle is chosen, nothing is sent (PX4 streams first: the client answers its heartbeat);
- ``latch(address)`` (the link calls it on the first PX4 autopilot heartbeat, or it is given at
  construction) fixes the one peer; from then on frames go to it alone and datagrams from any other
  address are counted (``foreign``, ``last_foreign``) and dropped unread;
- no ``SO_REUSEADDR``: a second client on a port already taken fails to bind instead of silently
  taking the vehicle's telemetry from the first (Linux gives a reused UDP port's datagrams to the
  newest socket).
"""

from __future__ import annotations

import contextlib
import errno
import socket
from typing import Any

from pymavlink import mavutil

from offboard.errors import OffboardError

UDP_MAX_DATAGRAM = 65535
Address = tuple[str, int]


class LatchedUdpIn(mavutil.mavudp):
    """A bound UDP socket that talks to one peer. ``recv``/``write`` are pymavlink's interface (the
    reader thread is the only caller of ``recv``; ``write`` is called under the link's send lock)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        source_system: int,
        source_component: int,
        peer: Address | None = None,
    ) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            busy = " (another offboard, ground station or bridge listens there)"
            why = f"{exc.strerror or exc}{busy if exc.errno == errno.EADDRINUSE else ''}"
            raise OffboardError(f"cannot listen on udpin {host}:{port}: {why}") from None
        self.bound: Address = sock.getsockname()  # kept: readable after close
        sock.setblocking(False)
        mavutil.set_close_on_exec(sock.fileno())
        # the attributes mavudp's other methods read
        self.port = sock
        self.udp_server = True
        self.broadcast = False
        self.last_address: Address | None = None
        self.timeout = 0
        self.clients: set[Address] = set()
        self.clients_last_alive: dict[Address, float] = {}
        self.resolved_destination_addr = None
        self.peer: Address | None = peer
        self.last_from: Address | None = None  # the sender of the datagram read last
        self.datagrams_in = 0  # every datagram that arrived, the peer's and the others'
        self.foreign = 0  # datagrams from other addresses once the peer is chosen (dropped)
        self.last_foreign: Address | None = None
        self.unsent = 0  # frames written before there was a peer
        mavutil.mavfile.__init__(
            self,
            sock.fileno(),
            f"{host}:{port}",
            source_system=source_system,
            source_component=source_component,
            input=True,
            use_native=False,
        )

    def latch(self, address: Address | None) -> None:
        """Talk to ``address`` only from now on (the first call wins; None is ignored)."""
        if self.peer is None and address is not None:
            self.peer = address

    def recv(self, n: int | None = None) -> bytes:
        """The next datagram from the peer (before there is one: from anyone), or b"" if none waits."""
        while True:
            try:
                data, addr = self.port.recvfrom(UDP_MAX_DATAGRAM)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return b""
                raise
            self.datagrams_in += 1
            peer = self.peer
            if peer is None or addr == peer:
                self.last_from = addr
                return bytes(data)
            self.foreign += 1
            self.last_foreign = addr

    def write(self, buf: Any) -> None:
        peer = self.peer
        if peer is None:
            self.unsent += 1
            return
        with contextlib.suppress(OSError):  # as pymavlink: a refused or unreachable peer is no error
            self.port.sendto(buf, peer)
