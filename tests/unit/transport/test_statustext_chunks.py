"""PX4 splits a STATUSTEXT longer than 50 characters into chunks (MAVLink 2 ``id`` and ``chunk_seq``, seen
on PX4 v1.16 SITL: "Arming denied: Resolve system health failures first" comes as two): the link gives
the whole text to its hook and to command reasons. Real UDP, a pymavlink sender as the vehicle."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.transport.mavlink import MavlinkLink


def test_chunked_statustexts_are_joined_and_plain_ones_pass() -> None:
    link = MavlinkLink("udpin://127.0.0.1:0")
    texts: list[tuple[int, str]] = []
    link.text_hook = lambda severity, text: texts.append((severity, text))
    link.bind()
    vehicle = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{link.local_port}", source_system=1, source_component=1
    )
    try:
        vehicle.mav.heartbeat_send(2, 12, 1, 0, 3)
        link.open(5.0)
        whole = "Arming denied: Resolve system health failures first"  # 51 characters
        assert len(whole) > 50
        vehicle.mav.statustext_send(4, whole[:50].encode(), 7, 0)
        vehicle.mav.statustext_send(4, b"short and alone", 0, 0)  # id 0: a text of its own, in between
        vehicle.mav.statustext_send(4, whole[50:].encode(), 7, 1)
        exactly = "x" * 50  # a text of exactly 50 characters ends with an empty chunk
        vehicle.mav.statustext_send(6, exactly.encode(), 8, 0)
        vehicle.mav.statustext_send(6, b"", 8, 1)
        deadline = time.monotonic() + 3.0
        while len(texts) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert texts == [(4, "short and alone"), (4, whole), (6, exactly)]
    finally:
        vehicle.close()
        link.close()
