"""The parameter read's decoding and its retry logic (offboard/transport/params.py), against a vehicle
written here that answers synchronously and loses what it is told to; the same logic over real UDP is in
tests/integration/recording/test_vehicle_parameters.py."""

from __future__ import annotations

import struct

from offboard.transport.params import ParamCollector, decode_value, read_all

REAL32, INT32, UINT8, INT16 = 9, 6, 1, 4


def test_integers_decode_bytewise_and_floats_as_floats() -> None:
    assert decode_value(struct.pack("<i", -123456), INT32) == -123456
    assert decode_value(struct.pack("<i", 0x7F800001), INT32) == 0x7F800001  # a NaN pattern as a float
    assert decode_value(bytes((200, 0, 0, 0)), UINT8) == 200
    assert decode_value(struct.pack("<h", -2) + b"\0\0", INT16) == -2
    assert decode_value(struct.pack("<f", 0.95), REAL32) == struct.unpack("<f", struct.pack("<f", 0.95))[0]
    assert decode_value(b"\x01", INT32) == 1  # a truncated field is zero-padded


class Vehicle:
    """Answers PARAM_REQUEST_LIST with every parameter but those in ``lose`` (lost ``times`` times each)."""

    def __init__(self, collector: ParamCollector, n: int, lose: set[int], times: int = 1) -> None:
        self.c, self.n, self.lose = collector, n, {i: times for i in lose}

    def _send(self, i: int) -> None:
        if self.lose.get(i, 0) > 0:
            self.lose[i] -= 1
            return
        self.c.feed(f"P{i}", struct.pack("<i", i), INT32, self.n, i)

    def send_list(self) -> None:
        for i in range(self.n):
            self._send(i)


def test_missing_indices_are_read_again_until_they_come() -> None:
    c = ParamCollector()
    v = Vehicle(c, 20, {2, 9}, times=2)
    got = read_all(c, v.send_list, v._send, idle_s=0.01)
    assert got.complete and got.values == {f"P{i}": i for i in range(20)}
    assert got.requests == 1 + 2 + 2  # the list, then two rounds for the two lost twice


def test_a_silent_vehicle_is_asked_twice_then_left() -> None:
    c = ParamCollector()
    sent: list[str] = []
    got = read_all(c, lambda: sent.append("list"), lambda i: sent.append(f"read {i}"), first_s=0.02)
    assert sent == ["list", "list"] and not got.answered and got.count == -1 and got.values == {}
    assert "did not answer" in got.describe()


def test_cancel_stops_the_read_at_once() -> None:
    c = ParamCollector()
    got = read_all(c, lambda: None, lambda i: None, first_s=5.0, cancel=lambda: True)
    assert got.requests == 1 and not got.answered


def test_px4s_hash_check_is_no_parameter() -> None:
    c = ParamCollector()
    c.feed("MPC_XY_P", struct.pack("<f", 0.95), REAL32, 1, 0)
    c.feed("_HASH_CHECK", struct.pack("<i", 12345), INT32, 1, 65535)
    assert list(c.values()) == ["MPC_XY_P"] and c.missing() == [] and c.count == 1
