"""Reading a flight plan file: the bytes (refusing what is not a regular file of plan size) and its TOML
tables as checked values, every failure a one-line ConfigError naming the file, the table and the key.

`offboard/config.py` holds what a plan is (the sections, their checks) and maps its tables onto them with
the `TableReader` here; a section's ``__post_init__`` raises `FieldError`, which the reader turns into
that one line.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

from offboard.control.envelope import EnvelopeError
from offboard.errors import ConfigError

Vec3 = tuple[float, float, float]


class FieldError(ValueError):
    """Raised inside ``__post_init__``: names the offending key; the loader adds file and table."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


def oneline(text: str, limit: int = 200) -> str:
    """``text`` on one line (control characters escaped) and at most ``limit`` characters."""
    out = text if text.isprintable() else text.encode("unicode_escape").decode("ascii")
    return out if len(out) <= limit else out[: limit - 3] + "..."


def show(v: object, limit: int = 80) -> str:
    """A value as a message shows it: its repr, on one line, cut short."""
    return oneline(repr(v), limit)


def type_name(v: object) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(
        type(v), type(v).__name__
    )


class TableReader:
    """Reads a plan file's TOML tables into checked values; every failure is a ConfigError naming the
    file, the table and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, table: str, key: str | None, message: str) -> ConfigError:
        where = f"[{oneline(table, 60)}]" + (f" {oneline(key, 60)}" if key else "")
        return ConfigError(f"{self.path}: {where}: {oneline(message, 300)}")

    def number(self, table: str, key: str, v: object) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(table, key, f"expected a number, got {type_name(v)} {show(v)}")
        try:
            return float(v)
        except OverflowError:  # an integer beyond the float range
            raise self.fail(table, key, "integer out of the float range") from None

    def integer(self, table: str, key: str, v: object) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(table, key, f"expected an integer, got {type_name(v)} {show(v)}")
        return v

    def string(self, table: str, key: str, v: object) -> str:
        if not isinstance(v, str):
            raise self.fail(table, key, f"expected a string, got {type_name(v)} {show(v)}")
        return v

    def boolean(self, table: str, key: str, v: object) -> bool:
        if not isinstance(v, bool):
            raise self.fail(table, key, f"expected true or false, got {type_name(v)} {show(v)}")
        return v

    def vec3(self, table: str, key: str, v: object, scalar_ok: bool = False) -> Vec3:
        if scalar_ok and not isinstance(v, list):
            x = self.number(table, key, v)
            return (x, x, x)
        if not isinstance(v, list) or len(v) != 3:
            raise self.fail(table, key, f"expected an array of 3 numbers, got {show(v)}")
        a, b, c = (self.number(table, key, x) for x in v)
        return (a, b, c)

    def table(self, table: str, data: object, spec: Mapping[str, str]) -> dict[str, Any]:
        """A TOML table's values, converted; ``spec`` maps each allowed key to its kind."""
        if not isinstance(data, dict):
            raise self.fail(table, None, f"expected a table, got {type_name(data)}")
        kwargs: dict[str, Any] = {}
        for key, v in data.items():
            kind = spec.get(key)
            if kind is None:
                raise self.fail(table, key, f"unknown key (allowed: {', '.join(sorted(spec))})")
            kwargs[key] = self.convert(table, key, kind, v)
        return kwargs

    def section(self, table: str, data: object, cls: type, spec: Mapping[str, str]) -> Any:
        """Build ``cls`` from a TOML table; ``spec`` maps each allowed key to its kind."""
        return self.build(table, cls, self.table(table, data, spec))

    def build(self, table: str, cls: type, kwargs: dict[str, Any]) -> Any:
        for f in fields(cls):
            if f.name not in kwargs and f.default is MISSING and f.default_factory is MISSING:
                raise self.fail(table, f.name, "missing required key")
        try:
            return cls(**kwargs)
        except (FieldError, EnvelopeError) as exc:
            raise self.fail(table, exc.key, exc.message) from None

    def convert(self, table: str, key: str, kind: str, v: object) -> Any:
        if kind == "float":
            return self.number(table, key, v)
        if kind == "int":
            return self.integer(table, key, v)
        if kind == "str":
            return self.string(table, key, v)
        if kind == "bool":
            return self.boolean(table, key, v)
        if kind == "vec3":
            return self.vec3(table, key, v)
        if kind == "vec3s":
            return self.vec3(table, key, v, scalar_ok=True)
        if kind == "points":
            if not isinstance(v, list):
                raise self.fail(table, key, f"expected an array of [x, y, z] points, got {show(v)}")
            return tuple(self.vec3(table, key, p) for p in v)
        if kind == "gains":
            if not isinstance(v, dict):
                raise self.fail(table, key, f"expected a table, got {type_name(v)}")
            out: dict[str, Any] = {}
            for gk, gv in v.items():
                if isinstance(gv, list):
                    out[gk] = tuple(self.number(f"{table}.gains", gk, x) for x in gv)
                else:
                    out[gk] = self.number(f"{table}.gains", gk, gv)
            return out
        raise AssertionError(kind)


MAX_PLAN_BYTES = 1 << 20  # a plan is a few kB; anything this large is not one (and is not read whole)
_FILE_KINDS = {
    stat.S_IFDIR: "a directory",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a device",
    stat.S_IFBLK: "a device",
    stat.S_IFSOCK: "a socket",
}


def read_plan_bytes(p: Path) -> bytes:
    """The file's bytes; a FIFO, directory or device is refused before any blocking read (O_NONBLOCK open,
    then fstat on the open descriptor, so the check and the read are of the same file)."""
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such flight plan") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: not a regular file (a directory)") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            what = _FILE_KINDS.get(stat.S_IFMT(st.st_mode), "not a file")
            raise ConfigError(f"{p}: not a regular file ({what})")
        if st.st_size > MAX_PLAN_BYTES:
            raise ConfigError(
                f"{p}: too large for a flight plan ({st.st_size} bytes, limit {MAX_PLAN_BYTES})"
            )
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=True) as f:
            fd = -1
            raw = f.read(MAX_PLAN_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(raw) > MAX_PLAN_BYTES:
        raise ConfigError(f"{p}: too large for a flight plan (over {MAX_PLAN_BYTES} bytes)")
    return raw
