"""Hostile plan files: whatever the bytes, `load_plan` gives a FlightPlan or a one-line ConfigError naming
the file, and `offboard check` exits 2 with one line, never a traceback, never a hang.

The property-based part mutates the shipped plans (key deletions, type swaps, huge/NaN/inf numbers, deep
nesting, unicode keys and values) and renders them back to TOML with a small writer of its own."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard.config import FlightPlan, load_plan
from offboard.errors import ConfigError
from tests.helpers.paths import ROOT

FLIGHTS = ROOT / "flights"
SHIPPED = {p.stem: tomllib.loads(p.read_text()) for p in sorted(FLIGHTS.glob("*.toml"))}


def run_check(path: Path, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "offboard", "check", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], path: Path) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


# --- defect 6: deep nesting, non-regular files --------------------------------------------------------------


@pytest.mark.parametrize("depth", [1_000, 100_000])
def test_deeply_nested_array_is_a_one_line_error(tmp_path: Path, depth: int) -> None:
    path = tmp_path / "deep.toml"
    path.write_text('[trajectory]\nkind = "hover"\nposition_ned_m = ' + "[" * depth + "]" * depth + "\n")
    with pytest.raises(ConfigError) as info:
        load_plan(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value) and "nest" in str(info.value)
    assert "nest" in assert_one_line_error(run_check(path), path)


def test_fifo_as_plan_is_an_error_not_a_hang(tmp_path: Path) -> None:
    fifo = tmp_path / "plan.toml"
    os.mkfifo(fifo)
    # before the fix `check` blocked forever in open(): the timeout turns that into a failure
    line = assert_one_line_error(run_check(fifo, timeout_s=20.0), fifo)
    assert "not a regular file" in line


@pytest.mark.parametrize("kind", ["directory", "device"])
def test_non_regular_plan_paths_are_one_line_errors(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "dir.toml" if kind == "directory" else Path("/dev/zero")
    if kind == "directory":
        path.mkdir()
    with pytest.raises(ConfigError, match="not a regular file") as info:
        load_plan(path)
    assert str(path) in str(info.value)
    assert "not a regular file" in assert_one_line_error(run_check(path, timeout_s=20.0), path)


def test_oversized_plan_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    with pytest.raises(ConfigError, match="too large"):
        load_plan(path)


@pytest.mark.parametrize(
    "text",
    [
        "[plan]\nduration_s = 1" + "0" * 400 + '\n[trajectory]\nkind = "hover"\n',  # overflows a float
        "[plan]\nduration_s = 1" + "0" * 5000 + '\n[trajectory]\nkind = "hover"\n',  # past int() digits
        '[trajectory]\nkind = "hover"\n[plan]\nduration_s = 5.0\n"a\\nb" = 1.0\n',
        '[trajectory]\nkind = "ho\\nver"\n[plan]\nduration_s = 5.0\n',
    ],
    ids=["huge-int", "too-many-digits", "newline-in-key", "newline-in-value"],
)
def test_odd_values_are_one_line_errors(tmp_path: Path, text: str) -> None:
    path = tmp_path / "odd.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_plan(path)
    msg = str(info.value)
    assert msg.startswith(str(path)) and len(msg.splitlines()) == 1 and len(msg) < 400, msg


# --- property-based: mutated shipped plans ----------------------------------------------------------------


def _key(k: str) -> str:
    return k if k.isidentifier() and k.isascii() else _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F or 0xD800 <= ord(ch) <= 0xDFFF:
            out.append(f"\\u{ord(ch):04x}" if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, Nested):
        return "[" * v.depth + _value(v.value) + "]" * v.depth
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """Top-level scalars first, then each table as inline tables under its header (TOML 1.0)."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{_key(name)}]")
            lines.extend(f"{_key(k)} = {_value(v)}" for k, v in table.items())
    return "\n".join(lines) + "\n"


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, float("nan"), float("inf"), -float("inf"), 10**400]),
    st.text(max_size=12),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)


@dataclass(frozen=True)
class Nested:
    """``value`` inside ``depth`` arrays, rendered as TOML text (a Python list that deep would be too
    deep for hypothesis to print when it reports an example)."""

    value: Any
    depth: int


@st.composite
def mutated_plans(draw: st.DrawFn) -> dict[str, Any]:
    data: dict[str, Any] = {
        k: (dict(v) if isinstance(v, dict) else v)
        for k, v in SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))].items()
    }
    for _ in range(draw(st.integers(1, 6))):
        tables = [k for k, v in data.items() if isinstance(v, dict)]
        op = draw(
            st.sampled_from(["delete", "swap", "number", "nest", "unicode", "add_table", "delete_table"])
        )
        if op == "add_table" or not tables:
            data[draw(st.text(min_size=1, max_size=8))] = draw(st.dictionaries(st.text(max_size=6), values))
            continue
        table = draw(st.sampled_from(tables))
        if op == "delete_table":
            del data[table]
            continue
        tbl = data[table] = dict(data[table])
        keys = sorted(tbl)
        if not keys:
            tbl[draw(st.text(max_size=8))] = draw(values)
            continue
        key = draw(st.sampled_from(keys))
        if op == "delete":
            del tbl[key]
        elif op == "swap":
            tbl[key] = draw(values)
        elif op == "number":
            tbl[key] = draw(
                st.sampled_from([1e308, -1e308, float("nan"), float("inf"), 0, -1, 2**63, 10**30, -(10**400)])
            )
        elif op == "nest":
            tbl[key] = Nested(tbl[key], draw(st.integers(1, 60) | st.sampled_from([990, 3000])))
        else:
            odd = st.sampled_from(["a\nb", "line\u2028sep", "ключ", "nul\x00", "\U0001f681", "tab\tkey"])
            tbl[draw(odd | st.text(min_size=1, max_size=8))] = draw(odd | st.text(max_size=20))
    return data


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_plans())
def test_mutated_plans_load_or_fail_with_one_line(
    tmp_path_factory: pytest.TempPathFactory, data: dict
) -> None:
    path = tmp_path_factory.mktemp("plan") / "mutated.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    try:
        plan = load_plan(path)
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and len(msg.splitlines()) == 1 and len(msg) < 600, msg
    else:
        assert isinstance(plan, FlightPlan)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300) | st.text(max_size=300).map(lambda s: s.encode("utf-8", "surrogatepass")))
def test_arbitrary_bytes_load_or_fail_with_one_line(
    tmp_path_factory: pytest.TempPathFactory, raw: bytes
) -> None:
    path = tmp_path_factory.mktemp("plan") / "bytes.toml"
    path.write_bytes(raw)
    try:
        load_plan(path)
    except ConfigError as exc:
        assert str(exc).startswith(str(path)) and len(str(exc).splitlines()) == 1
