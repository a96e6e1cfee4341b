"""COMMAND_LONG the way MAVSDK sends it, for the MAVLink link (offboard/transport/mavlink.py): each
command waits for its COMMAND_ACK, is re-sent on timeout with the try count as ``confirmation``, and an
IN_PROGRESS ACK re-arms a 3 s wait (bounded at 30 s in all); STATUSTEXT chunks joined into whole texts,
which are a refused command's reasons (docs/px4.md §4).

The link's reader thread completes a PendingAck; the sending thread waits on it here. No sockets.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future

from offboard.transport.link import CommandResult

STATUSTEXT_LEN = 50  # characters in one STATUSTEXT
IN_PROGRESS_TIMEOUT_S = 3.0  # an IN_PROGRESS ACK re-arms this wait (MAVSDK)
IN_PROGRESS_LIMIT_S = 30.0  # a vehicle stuck IN_PROGRESS never hangs us


class PendingAck:
    """One command waiting for its ACK: the reader thread sets ``result`` (or ``in_progress``) and
    ``event``."""

    def __init__(self, command: int) -> None:
        self.command = command
        self.event = threading.Event()
        self.result: int | None = None
        self.in_progress = False


class FutureCommand:
    """``command_async``'s answer: a command running on the link's executor (the PendingCommand of
    offboard/transport/link.py)."""

    def __init__(self, fut: Future[CommandResult]) -> None:
        self._fut = fut

    def done(self) -> bool:
        return self._fut.done()

    def result(self) -> CommandResult:
        return self._fut.result()


def send_until_acked(
    send_try: Callable[[int], None],
    pend: PendingAck,
    timeout_s: float,
    retries: int,
    stop: threading.Event,
) -> int:
    """Send (``send_try(confirmation)``) and wait for the ACK, re-sending after ``timeout_s`` up to
    ``retries`` times, until the ACK comes or ``stop`` is set; returns how many tries were sent."""
    tries = 0
    while True:
        send_try(tries)
        tries += 1
        timeout = timeout_s
        in_progress_deadline = time.monotonic() + IN_PROGRESS_LIMIT_S
        while not pend.event.wait(timeout):
            if pend.in_progress and time.monotonic() < in_progress_deadline:
                pend.in_progress = False
                timeout = IN_PROGRESS_TIMEOUT_S
                continue
            break
        if pend.event.is_set() or tries > retries or stop.is_set():
            return tries


class StatusTextJoiner:
    """STATUSTEXT chunks (MAVLink 2 ``id`` != 0: PX4 splits texts longer than 50 characters, one
    ``chunk_seq`` each) joined into whole texts. Used by the reader thread only."""

    def __init__(self) -> None:
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> its chunks so far

    def join(self, text_id: int, chunk: str) -> str | None:
        """The whole text, returned with its last chunk (one shorter than 50 characters); None while more
        are to come. ``id`` 0 is a text of its own."""
        if not text_id:
            return chunk
        parts = self._chunks.setdefault(text_id, [])
        parts.append(chunk)
        if len(chunk) >= STATUSTEXT_LEN:
            if len(self._chunks) > 8:  # a text whose last chunk was lost: never kept for ever
                self._chunks.pop(next(iter(self._chunks)))
            return None
        return "".join(self._chunks.pop(text_id))
