"""The raw MAVLink frames of a log, decoded with pymavlink's own parser, and ``offboard export --mavlink``.

``/mavlink/in`` holds every frame the vehicle sent, byte for byte (base64, Contract 4 in
docs/architecture.md). Decoding uses pymavlink's ``development`` dialect (what PX4 builds with, as the
link), so every message PX4 sends has its fields. A frame that does not decode (a damaged log, an unknown
message id) is counted, never fatal.

The export writes one CSV per message type, ``<MESSAGE_NAME>.csv``: ``log_time_ns`` (receive wall clock),
``t_s`` (flight time), ``sysid``, ``compid``, ``seq``, then the message's fields in pymavlink's order,
array fields flattened by index (``q.0`` ... ``q.3``) and character arrays as text (docs/vehicle.md).
"""

from __future__ import annotations

import base64
import csv
import os
from collections.abc import Callable, Container, Iterator
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as dialect

from offboard.errors import LogError
from offboard.recording.reader import FlightLog, Progress, read_log

MAVLINK_TOPIC = "/mavlink/in"
ENUMS: dict[str, dict[int, Any]] = dialect.enums


class Decoded:
    """One decoded frame: where it was in the log and pymavlink's message."""

    __slots__ = ("log_time_ns", "msg", "t_s")

    def __init__(self, log_time_ns: int, t_s: Any, msg: Any) -> None:
        self.log_time_ns = log_time_ns
        self.t_s = t_s
        self.msg = msg


class FrameDecoder:
    """pymavlink's parser over logged frames; ``failed`` counts the frames it could not decode."""

    def __init__(self) -> None:
        self._mav = dialect.MAVLink(None)
        self._mav.robust_parsing = True
        self.failed = 0

    def decode(self, record: dict[str, Any]) -> Any | None:
        data = record.get("data_b64")
        if not isinstance(data, str):
            self.failed += 1
            return None
        try:
            msg = self._mav.decode(bytearray(base64.b64decode(data, validate=True)))
        except Exception:  # bad base64, CRC, length or an unknown id: pymavlink raises many kinds
            self.failed += 1
            return None
        return msg


def decoded_frames(
    log: FlightLog, msgids: Container[int] | None = None, decoder: FrameDecoder | None = None
) -> Iterator[Decoded]:
    """The log's ``/mavlink/in`` frames decoded, in log order; only those with ``msgids`` when given
    (filtered on the logged msgid before decoding: fast)."""
    data = log.topics.get(MAVLINK_TOPIC)
    if data is None or not data.messages:
        return
    dec = decoder or FrameDecoder()
    for ns, record in zip(data.log_time_ns.tolist(), data.messages, strict=True):
        if msgids is not None and record.get("msgid") not in msgids:
            continue
        msg = dec.decode(record)
        if msg is not None:
            yield Decoded(int(ns), record.get("t_s"), msg)


def fields(msg: Any) -> dict[str, Any]:
    """A message's fields flattened: arrays by index, character arrays as text, bytes as hex."""
    out: dict[str, Any] = {}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, bytes | bytearray):
            text = bytes(value).split(b"\0", 1)[0]
            out[name] = text.decode("utf-8", "replace")
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                out[f"{name}.{i}"] = v
        else:
            out[name] = value
    return out


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def export_mavlink(
    path: str | Path,
    directory: str | Path,
    progress: Progress | None = None,
    warn: Callable[[str], None] | None = None,
) -> list[Path]:
    """Decode the log's ``/mavlink/in`` into ``directory/<MESSAGE>.csv`` files; returns their paths.
    A log without raw frames is an error naming it (it was flown with raw recording off)."""
    log = read_log(path, topics=[MAVLINK_TOPIC], attachments=False, progress=progress)
    if warn is not None and not log.finished:
        warn(f"warning: {log.path}: {log.integrity}; exporting what could be read")
    data = log.topics.get(MAVLINK_TOPIC)
    if data is None or not data.count:
        raise LogError(f"{log.path}: no raw MAVLink frames ({MAVLINK_TOPIC}) in this log to decode")
    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out_dir}: cannot create the CSV directory: {exc.strerror or exc}") from None
    decoder = FrameDecoder()
    rows: dict[str, list[tuple[Decoded, dict[str, Any]]]] = {}
    for d in decoded_frames(log, decoder=decoder):
        rows.setdefault(d.msg.get_type(), []).append((d, fields(d.msg)))
    written = []
    for name in sorted(rows):
        columns: dict[str, None] = {}
        for _, f in rows[name]:
            for k in f:
                columns.setdefault(k, None)
        target = out_dir / f"{name}.csv"
        try:
            with open(target, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(["log_time_ns", "t_s", "sysid", "compid", "seq", *columns])
                for d, f in rows[name]:
                    m = d.msg
                    w.writerow(
                        [
                            d.log_time_ns,
                            _cell(d.t_s),
                            m.get_srcSystem(),
                            m.get_srcComponent(),
                            m.get_seq(),
                            *(_cell(f.get(k)) for k in columns),
                        ]
                    )
        except OSError as exc:
            raise LogError(f"{target}: cannot write: {exc.strerror or exc}") from None
        written.append(target)
    if warn is not None and decoder.failed:
        warn(f"warning: {log.path}: {decoder.failed} frames on {MAVLINK_TOPIC} did not decode; skipped")
    return written
