"""Connection URLs: MAVSDK style (``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcp://HOST:PORT``,
``serial:///dev/ttyX:BAUD``) and pymavlink's (``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``udp:HOST:PORT``,
``tcp:HOST:PORT``, ``/dev/ttyX[:BAUD]``). A bad URL is one ConnectionUrlError line naming it."""

from __future__ import annotations

import re
from dataclasses import dataclass

from offboard.errors import ConnectionUrlError

DEFAULT_BAUD = 57600
_FORMS = "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyX:BAUD or udpin:HOST:PORT"


@dataclass(frozen=True)
class ConnectionSpec:
    kind: str  # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    url: str = ""

    @property
    def mavutil(self) -> str:
        """The string pymavlink's ``mavutil.mavlink_connection`` takes."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.url


def _host_port(url: str, rest: str, kind: str, allow_zero: bool) -> tuple[str, int]:
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]*):(\d{1,5})", rest)
    if not m:
        raise ConnectionUrlError(f"bad connection URL {url!r}: expected {kind}://HOST:PORT (forms: {_FORMS})")
    if m.group(1).startswith("["):
        raise ConnectionUrlError(f"bad connection URL {url!r}: IPv6 addresses are not supported (use IPv4)")
    host, port = m.group(1), int(m.group(2))
    if port > 65535 or (port == 0 and not allow_zero):
        raise ConnectionUrlError(f"bad connection URL {url!r}: port {port} out of range 1..65535")
    if not host:
        if kind == "udpin":
            host = "0.0.0.0"
        else:
            raise ConnectionUrlError(f"bad connection URL {url!r}: {kind} needs a host")
    return host, port


def _serial(url: str, rest: str) -> ConnectionSpec:
    m = re.fullmatch(r"(/[^:]+)(?::(\d+))?", rest)
    if not m:
        raise ConnectionUrlError(f"bad connection URL {url!r}: expected serial:///dev/ttyX:BAUD")
    baud = int(m.group(2)) if m.group(2) else DEFAULT_BAUD
    if not 50 <= baud <= 20_000_000:
        raise ConnectionUrlError(f"bad connection URL {url!r}: baud {baud} out of range")
    return ConnectionSpec("serial", device=m.group(1), baud=baud, url=url)


def parse_url(url: str) -> ConnectionSpec:
    """Parse a connection URL. Port 0 is allowed for ``udpin`` (bind an ephemeral port)."""
    text = url.strip()
    if not text:
        raise ConnectionUrlError(f"empty connection URL (forms: {_FORMS})")
    m = re.fullmatch(r"([a-z]+)://(.*)", text)
    if m:
        scheme, rest = m.group(1), m.group(2)
        if scheme == "serial":
            return _serial(url, rest)
        kind = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp"}.get(scheme)
        if kind is None:
            raise ConnectionUrlError(
                f"bad connection URL {url!r}: unknown scheme {scheme!r} (forms: {_FORMS})"
            )
        host, port = _host_port(url, rest, kind, allow_zero=kind == "udpin")
        return ConnectionSpec(kind, host=host, port=port, url=url)
    if text.startswith("/dev/") or text.startswith("COM"):
        return _serial(url, text)
    m = re.fullmatch(r"([a-z]+):(.*)", text)
    if m:
        kind = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp"}.get(m.group(1))
        if kind is None:
            raise ConnectionUrlError(
                f"bad connection URL {url!r}: unknown scheme {m.group(1)!r} (forms: {_FORMS})"
            )
        host, port = _host_port(url, m.group(2), kind, allow_zero=kind == "udpin")
        return ConnectionSpec(kind, host=host, port=port, url=url)
    raise ConnectionUrlError(f"bad connection URL {url!r} (forms: {_FORMS})")
