"""CLI behaviour every command shares: --help, no traceback when the reader of stdout goes away."""

from __future__ import annotations

import subprocess
import sys

import pytest

from offboard.cli import _build_parser


def test_every_command_has_help() -> None:
    parser = _build_parser()
    names = sorted(parser._subparsers._group_actions[0].choices)  # type: ignore[union-attr]
    assert {"demo", "fly", "check", "paper", "review", "compare", "export", "recover"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as exc:
            _build_parser().parse_args([name, "--help"])
        assert exc.value.code == 0


def test_closed_stdout_is_not_a_traceback() -> None:
    # `offboard paper ex1 | head -1`: the reader is gone before the table is printed.
    proc = subprocess.Popen(
        [sys.executable, "-m", "offboard", "paper", "ex1", "--controllers", "ppc"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert proc.returncode == 141
