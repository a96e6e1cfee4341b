"""``offboard export LOG --csv DIR``: one CSV per topic, nested fields flattened.

Columns: ``log_time_ns`` (receive/send wall clock), then the message's fields in order, flattened with
dots: lists by index (``position_ned_m.0``), objects by key (``pose.position.x``). ``null`` (a
non-finite number) is an empty cell; booleans are ``true``/``false``. ``/vehicle/local_position`` is
written to ``vehicle_local_position.csv``.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from offboard.errors import LogError
from offboard.recording.reader import FlightLog, Progress, read_log


def flatten(value: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    out = {} if out is None else out
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            flatten(v, f"{prefix}.{i}" if prefix else str(i), out)
    else:
        out[prefix] = value
    return out


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return v


def csv_name(topic: str) -> str:
    return (topic.strip("/").replace("/", "_") or "root") + ".csv"


def select_topics(log: FlightLog, wanted: Iterable[str] | None) -> list[str]:
    present = sorted(log.topics)
    if not wanted:
        return [t for t in present if log.topics[t].count]
    out = []
    for name in wanted:
        topic = name if name.startswith("/") else "/" + name
        if topic not in log.topics:
            raise LogError(f"{log.path}: no topic {name!r} in this log (it has: {', '.join(present)})")
        out.append(topic)
    return out


def export_csv(
    path: str | Path,
    directory: str | Path,
    topics: Iterable[str] | None = None,
    progress: Progress | None = None,
    warn: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write the CSVs; returns their paths. Only the selected topics are decoded. ``warn`` is told, in
    one line, when the log is truncated or damaged (what is exported is what could be read)."""
    wanted = list(topics) if topics else None
    probe_topics = None if wanted is None else [t if t.startswith("/") else "/" + t for t in wanted]
    log = read_log(path, topics=probe_topics, attachments=False, progress=progress)
    chosen = select_topics(log, wanted)
    if warn is not None and not log.finished:
        warn(f"warning: {log.path}: {log.integrity}; exporting what could be read")
    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out_dir}: cannot create the CSV directory: {exc.strerror or exc}") from None
    written = []
    for topic in chosen:
        data = log.topics[topic]
        rows = [flatten(m) for m in (data.messages or [])]
        columns: dict[str, None] = {}
        for r in rows:
            for k in r:
                columns.setdefault(k, None)
        target = out_dir / csv_name(topic)
        try:
            with open(target, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(["log_time_ns", *columns])
                for t, r in zip(data.log_time_ns.tolist(), rows, strict=True):
                    w.writerow([t, *(_cell(r.get(k)) for k in columns)])
        except OSError as exc:
            raise LogError(f"{target}: cannot write: {exc.strerror or exc}") from None
        written.append(target)
    return written
