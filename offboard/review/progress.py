"""A one-line progress display on stderr for long log reads (``offboard review`` on a big log).

Only when the stream is a terminal; nothing before the first ``interval_s`` (short reads stay silent),
then one line rewritten in place at most every ``interval_s``, erased when the read is done.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from types import TracebackType
from typing import TextIO


class TerminalProgress:
    """``progress(done_bytes, total_bytes)`` for ``read_log`` / ``salvage``; a context manager."""

    def __init__(self, label: str | Path, stream: TextIO | None = None, interval_s: float = 0.5) -> None:
        self.label = str(label)
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = interval_s
        try:
            self.active = self.stream.isatty()
        except (AttributeError, ValueError):  # closed or not a real stream
            self.active = False
        self._next_s = time.monotonic() + interval_s
        self._width = 0

    def __call__(self, done: int, total: int) -> None:
        if not self.active:
            return
        now = time.monotonic()
        if now < self._next_s:
            return
        self._next_s = now + self.interval_s
        percent = 100.0 * done / total if total > 0 else 0.0
        self._show(f"reading {self.label}: {min(percent, 100.0):3.0f} % of the file")

    def _show(self, text: str) -> None:
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)

    def close(self) -> None:
        """Erase the line (if one was shown) so the command's own output starts clean."""
        if self.active and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def __enter__(self) -> TerminalProgress:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
