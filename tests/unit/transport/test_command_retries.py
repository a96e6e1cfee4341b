"""The link's commands as MAVSDK sends them (offboard/transport/commands.py): re-sent on timeout with the try
count as ``confirmation``, IN_PROGRESS re-arms the wait, no answer at all is TIMEOUT after every re-send, and
a refusal carries the vehicle's STATUSTEXT. Real UDP on loopback, a pymavlink sender as the vehicle."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.transport.link import MavResult
from offboard.transport.mavlink import MavlinkLink

CMD = 400  # MAV_CMD_COMPONENT_ARM_DISARM
Answer = Callable[[Any, Any], None]  # (vehicle connection, the COMMAND_LONG received)


@contextmanager
def _vehicle(answer: Answer, retries: int = 3) -> Iterator[tuple[MavlinkLink, list[int]]]:
    """A link opened on a pymavlink vehicle whose thread answers every COMMAND_LONG with ``answer``;
    yields the link and the ``confirmation`` of every COMMAND_LONG the vehicle received."""
    link = MavlinkLink("udpin://127.0.0.1:0", command_timeout_s=0.1, command_retries=retries)
    link.bind()
    vehicle = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{link.local_port}", source_system=1, source_component=1
    )
    seen: list[int] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            vehicle.mav.heartbeat_send(2, 12, 1, 0, 3)
            msg = vehicle.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.05)
            if msg is not None and msg.command == CMD:
                seen.append(msg.confirmation)
                answer(vehicle, msg)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        link.open(5.0)
        yield link, seen
    finally:
        stop.set()
        thread.join(2.0)
        vehicle.close()
        link.close()


def _ack(vehicle: Any, result: int) -> None:
    vehicle.mav.command_ack_send(CMD, result, 0, 0, 246, 191)


def test_a_lost_command_is_sent_again_with_the_next_confirmation() -> None:
    def answer(vehicle: Any, msg: Any) -> None:
        if msg.confirmation >= 1:  # the first try is "lost"
            _ack(vehicle, MavResult.ACCEPTED)

    with _vehicle(answer) as (link, seen):
        r = link.command(CMD, [1.0])
    assert r.accepted and r.tries == 2
    assert seen == [0, 1]


def test_in_progress_rearms_the_wait_without_a_resend() -> None:
    def answer(vehicle: Any, msg: Any) -> None:
        _ack(vehicle, MavResult.IN_PROGRESS)
        threading.Timer(0.3, _ack, (vehicle, MavResult.ACCEPTED)).start()  # beyond the 0.1 s timeout

    with _vehicle(answer) as (link, seen):
        r = link.command(CMD, [1.0])
    assert r.accepted and r.tries == 1
    assert seen == [0]


def test_no_answer_is_a_timeout_after_every_resend() -> None:
    with _vehicle(lambda vehicle, msg: None, retries=2) as (link, seen):
        r = link.command(CMD, [1.0])
    assert r.result is MavResult.TIMEOUT and r.tries == 3
    assert seen == [0, 1, 2]


def test_a_refusal_carries_the_vehicles_reason() -> None:
    def answer(vehicle: Any, msg: Any) -> None:
        vehicle.mav.statustext_send(4, b"Arming denied: not in a safe state", 0, 0)
        _ack(vehicle, MavResult.TEMPORARILY_REJECTED)

    with _vehicle(answer) as (link, _seen):
        r = link.command(CMD, [1.0])
    assert r.result is MavResult.TEMPORARILY_REJECTED
    assert "Arming denied: not in a safe state" in r.reason
