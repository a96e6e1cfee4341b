"""Connection URL parsing: MAVSDK and pymavlink forms, one-line errors naming the URL."""

from __future__ import annotations

import pytest

from offboard.errors import ConnectionUrlError
from offboard.transport.url import parse_url


@pytest.mark.parametrize(
    ("url", "kind", "mavutil"),
    [
        ("udpin://0.0.0.0:14540", "udpin", "udpin:0.0.0.0:14540"),
        ("udpin://:14540", "udpin", "udpin:0.0.0.0:14540"),
        ("udpin://127.0.0.1:0", "udpin", "udpin:127.0.0.1:0"),
        ("udp://0.0.0.0:14540", "udpin", "udpin:0.0.0.0:14540"),
        ("udpout://192.168.1.5:14580", "udpout", "udpout:192.168.1.5:14580"),
        ("tcp://localhost:5760", "tcp", "tcp:localhost:5760"),
        ("udpin:0.0.0.0:14540", "udpin", "udpin:0.0.0.0:14540"),
        ("udpout:127.0.0.1:14580", "udpout", "udpout:127.0.0.1:14580"),
        ("tcp:127.0.0.1:5760", "tcp", "tcp:127.0.0.1:5760"),
        ("serial:///dev/ttyACM0:921600", "serial", "/dev/ttyACM0"),
        ("/dev/ttyUSB0", "serial", "/dev/ttyUSB0"),
    ],
)
def test_good_urls(url: str, kind: str, mavutil: str) -> None:
    spec = parse_url(url)
    assert spec.kind == kind
    assert spec.mavutil == mavutil
    assert str(spec) == url


def test_serial_baud() -> None:
    assert parse_url("serial:///dev/ttyACM0:921600").baud == 921600
    assert parse_url("serial:///dev/ttyACM0").baud == 57600


@pytest.mark.parametrize(
    ("url", "expect"),
    [
        ("", "empty connection URL"),
        ("udpin://0.0.0.0", "expected udpin://HOST:PORT"),
        ("udpin://0.0.0.0:99999", "port 99999 out of range"),
        ("udpout://127.0.0.1:0", "port 0 out of range"),
        ("udpout://:14540", "udpout needs a host"),
        ("http://localhost:80", "unknown scheme 'http'"),
        ("bogus", "bad connection URL 'bogus'"),
        ("serial://ttyACM0:57600", "expected serial:///dev/ttyX:BAUD"),
        ("serial:///dev/ttyACM0:7", "baud 7 out of range"),
        ("udpin:0.0.0.0:port", "expected udpin://HOST:PORT"),
        ("udpin://[::1]:14540", "IPv6 addresses are not supported"),
    ],
)
def test_bad_urls_are_one_line_errors_naming_the_url(url: str, expect: str) -> None:
    with pytest.raises(ConnectionUrlError) as info:
        parse_url(url)
    msg = str(info.value)
    assert expect in msg and "\n" not in msg
    if url:
        assert repr(url) in msg
