"""The live view: the flight log's topics served over a Foxglove WebSocket server while flying.

``offboard fly/demo --live [[HOST:]PORT]`` starts a ``LiveServer`` (foxglove-sdk's ``start_server``, on its
own ``foxglove.Context`` so nothing else in the process shares its channels) before anything flies, and
hands its ``publish`` to the recorder as its tap (``Recorder.tap``): every message the recorder writes to
the MCAP log, it also gives, as the same JSON bytes on the same topic with the same schema and log time,
to the server. So the live view shows exactly what the log holds, the log is unchanged, and the work is
done on the recorder's writer thread (in the control loop's idle windows when paced), never on the
control thread. foxglove-sdk only serialises a message for clients that subscribed to its channel.

foxglove-sdk is an optional extra (``pip install 'offboard[live]'``); without it ``--live`` is a one-line
error. A port that cannot be bound is one too. ``stop()`` is idempotent and the session calls it in every
case (completed, aborted, Ctrl-C, an exception). How to watch a flight: docs/live.md.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Any

from offboard.errors import OffboardError
from offboard.recording.topics import TOPICS, TopicSpec, generic_spec

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
MISSING_EXTRA = "--live needs the optional extra: pip install 'offboard[live]'"
SERVER_NAME = "offboard"


def parse_live_address(text: str) -> tuple[str, int]:
    """``--live``'s value: ``PORT`` or ``HOST:PORT`` (port 0: any free port). One-line error otherwise."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise OffboardError(f"--live {text}: not a port (give PORT or HOST:PORT, e.g. 8765 or 0.0.0.0:8765)")
    return host, port


class LiveServer:
    """A Foxglove WebSocket server advertising every log topic (Contract 4, docs/architecture.md).

    ``publish(topic, log_time_ns, data)`` takes one JSON-encoded message, as the recorder writes it;
    thread-safe (foxglove-sdk's channels are). A topic not in ``TOPICS`` gets the recorder's generic
    schema, as in the log."""

    def __init__(
        self, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, *, name: str = SERVER_NAME
    ) -> None:
        try:
            import foxglove
        except ImportError:
            raise OffboardError(MISSING_EXTRA) from None
        self._fg: Any = foxglove
        self.host = host
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx)
        except Exception as exc:  # foxglove raises RuntimeError("FoxgloveError: Failed to bind port: ...")
            reason = str(exc).removeprefix("FoxgloveError: ").strip() or type(exc).__name__
            raise OffboardError(f"--live: cannot serve on {host}:{port}: {reason}") from None
        self.port: int = int(self._server.port)
        self.published = 0
        self._channels: dict[str, Any] = {}
        self._stopped = False
        try:
            for spec in TOPICS.values():  # advertised from the start: a client sees every topic at once
                self._channel(spec)
        except Exception:
            self.stop()
            raise

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"ws://{host}:{self.port}"

    def _channel(self, spec: TopicSpec) -> Any:
        schema = self._fg.Schema(name=spec.schema_name, encoding="jsonschema", data=spec.schema_bytes())
        channel = self._fg.Channel(spec.topic, schema=schema, message_encoding="json", context=self._ctx)
        self._channels[spec.topic] = channel
        return channel

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """One message (JSON bytes) on ``topic`` at ``log_time_ns`` (the log's time, wall clock ns)."""
        if self._stopped:
            return
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channel(TOPICS.get(topic) or generic_spec(topic))
        channel.base.log(data, log_time_ns)  # Channel.log without its isinstance checks: bytes in
        self.published += 1

    def stop(self) -> None:
        """Stop the server and close the channels; idempotent, never raises."""
        if self._stopped:
            return
        self._stopped = True
        try:
            self._server.stop()
        except Exception as exc:  # stopping must never stand in the way of the exit path
            log.warning("stopping the live view server failed: %s", exc)
        for channel in self._channels.values():
            with contextlib.suppress(Exception):  # a closed channel: nothing to do
                channel.close()
        self._channels.clear()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
