"""scipy is optional (the ``paper`` extra): everything but ``paper.ex2_common_cost_lower_bound`` runs
without it, and that says in one line how to get it. "Without scipy" is a child interpreter in which
``import scipy`` fails (``sys.modules["scipy"] = None``), so this holds whatever is installed here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.paths import ROOT

BLOCK = "import sys; sys.modules['scipy'] = None\n"


def _without_scipy(code: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", BLOCK + code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": "Agg"},
    )


def test_the_block_really_blocks_scipy(tmp_path: Path) -> None:
    r = _without_scipy("import scipy.optimize", tmp_path)
    assert r.returncode != 0 and "scipy" in r.stderr and "Error" in r.stderr


def test_the_commands_import_and_paper_ex1_runs_without_scipy(tmp_path: Path) -> None:
    code = (
        "import offboard.cli, offboard.flight.runner, offboard.review.summary, offboard.review.compare\n"
        "import offboard.review.report, offboard.identify, offboard.flight.session, sim_bridge.server\n"
        "from offboard.cli import main\n"
        f"sys.exit(main(['paper', 'ex1', '--json', '--plots', {str(tmp_path / 'plots')!r}]))\n"
    )
    r = _without_scipy(code, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert '"ppc"' in r.stdout and any((tmp_path / "plots").glob("*.png"))


def test_the_lower_bound_without_scipy_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    r = _without_scipy(
        "from offboard.cli import main\nsys.exit(main(['paper', 'ex2', '--lower-bound']))\n", tmp_path
    )
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "needs scipy" in lines[0] and "pip install 'offboard[paper]'" in lines[0]
    assert r.stdout == ""  # said before any reproduction ran


def test_lower_bound_is_refused_for_ex1(capsys: pytest.CaptureFixture[str]) -> None:
    from offboard.cli import main

    assert main(["paper", "ex1", "--lower-bound"]) != 0
    assert "only for ex2" in capsys.readouterr().err


def test_numpy_cumulative_trapezoid_equals_scipys() -> None:
    integrate = pytest.importorskip("scipy.integrate")
    from offboard.paper_plots import cumulative_trapezoid

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.001, 0.01, 500))
    y = rng.normal(size=500)
    assert np.allclose(
        cumulative_trapezoid(y, t), integrate.cumulative_trapezoid(y, t, initial=0.0), rtol=1e-12, atol=1e-14
    )
