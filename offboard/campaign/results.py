"""The campaign's results directory (boundary: files): ``runs.jsonl`` gets one line per finished run as it
finishes (flushed and fsynced), so an interrupted campaign resumes where it stopped and a finished one is
not flown again; ``campaign.json`` says which spec and vehicle the directory belongs to; ``runs.csv`` is
the same rows as CSV, rewritten at the end. docs/campaigns.md ("Results directory").
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError

RUNS = "runs.jsonl"
CSV = "runs.csv"
META = "campaign.json"
KEY = ("plan_name", "variant", "run")


def run_key(row: Mapping[str, Any]) -> tuple[str, str, int]:
    return (str(row["plan_name"]), str(row["variant"]), int(row["run"]))


def _usable_row(raw: bytes) -> dict[str, Any] | None:
    try:
        row = json.loads(raw.decode("utf-8"))
        if not isinstance(row, dict):
            return None
        run_key(row)
    except (ValueError, KeyError, TypeError, OverflowError):  # UnicodeDecodeError is a ValueError
        return None
    if not isinstance(row.get("log"), str | None):
        return None
    return row


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class ResultsDir:
    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self._meta_unwritten: str | None = None  # campaign.json, written with the first row

    def open(self, meta: Mapping[str, Any]) -> dict[tuple[str, str, int], dict[str, Any]]:
        """Create the directory (or check it belongs to this campaign: the same spec file contents and
        vehicle) and return the rows already there, by key. A new directory gets its ``campaign.json``
        with the first row (or the CSV), so a campaign that fails before flying anything (a Dask scheduler
        that does not answer, Ctrl-C at the start) claims no directory for its spec."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OffboardError(f"--out {self.out}: cannot create it ({exc.strerror or exc})") from None
        meta_path = self.out / META
        if meta_path.exists():
            try:
                old = json.loads(meta_path.read_text())
            except (OSError, ValueError) as exc:
                raise OffboardError(
                    f"--out {self.out}: {META} is unreadable ({exc}); use another --out"
                ) from None
            for k in ("spec_digest", "vehicle"):
                if old.get(k) != meta.get(k):
                    raise OffboardError(
                        f"--out {self.out}: holds a campaign of another {k.replace('_', ' ')} "
                        f"({old.get(k)} here, {meta.get(k)} now); use another --out"
                    )
        else:
            self._meta_unwritten = json.dumps(dict(meta), indent=2)
        self._end_cut_line()
        return {run_key(r): r for r in self.rows()}

    def _end_cut_line(self) -> None:
        """A run killed mid-write leaves a line without its newline: end it, so the next row starts on a
        line of its own (the cut line is skipped when read)."""
        path = self.out / RUNS
        try:
            with path.open("rb") as f:
                f.seek(0, os.SEEK_END)
                if f.tell() == 0:
                    return
                f.seek(-1, os.SEEK_END)
                last = f.read(1)
        except FileNotFoundError:
            return
        if last != b"\n":
            with path.open("ab") as f:
                f.write(b"\n")

    def rows(self) -> list[dict[str, Any]]:
        """Every complete, usable row of runs.jsonl. A line cut short by a kill, or damaged (not UTF-8,
        not a JSON object, a key that is no plan/variant/run, a log that is no path) is skipped: that
        run flies again."""
        path = self.out / RUNS
        if not path.exists():
            return []
        rows: dict[tuple[str, str, int], dict[str, Any]] = {}
        with path.open("rb") as f:
            for raw in f:
                row = _usable_row(raw)
                if row is not None:
                    rows[run_key(row)] = row  # a re-flown run (a worst-run log) replaces its row
        return list(rows.values())

    def _claim(self) -> None:
        if self._meta_unwritten is not None:
            self._write_atomic(self.out / META, self._meta_unwritten)
            self._meta_unwritten = None

    def append(self, row: Mapping[str, Any]) -> None:
        line = json.dumps({k: _finite(v) for k, v in row.items()}, allow_nan=False)
        try:
            self._claim()
            with (self.out / RUNS).open("a", encoding="utf-8") as f:
                f.write(line + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise OffboardError(
                f"--out {self.out}: cannot append to {RUNS} ({exc.strerror or exc})"
            ) from None

    def write_csv(self, rows: Iterable[Mapping[str, Any]]) -> Path:
        self._claim()
        rows = list(rows)
        cols: list[str] = []
        for r in rows:
            for k in r:
                if k not in cols:
                    cols.append(k)
        path = self.out / CSV
        tmp = path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for r in sorted(rows, key=run_key):
                w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
        tmp.replace(path)
        return path

    @staticmethod
    def _write_atomic(path: Path, text: str) -> None:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
