"""The README's quick start installs the core only (``pip install -e .``, no extra), then ``offboard demo``.
Here the demo flies (its sim_bridge child beside it) with every installed distribution outside the core's
dependencies and theirs made unimportable, as in a core-only install: scipy, pytest, MAVSDK, Dask, Foxglove's
SDK, and whatever the test extra pulled in. The test extra is what the test command needs, and the README
says so."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from tests.helpers.paths import FLIGHTS, ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

# Imported first by every interpreter started with this directory on PYTHONPATH (the demo and its sim_bridge
# child): the modules of distributions a core install lacks are unimportable. Modules already imported at
# startup (.pth hooks) stay.
SITECUSTOMIZE = """
import sys
for name in {blocked!r}:
    sys.modules.setdefault(name, None)
"""


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _core_closure() -> set[str]:
    """The distributions ``pip install -e .`` installs: pyproject's dependencies and theirs, no extras."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    todo, seen = [Requirement(d) for d in deps], set()
    while todo:
        req = todo.pop()
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        name = _norm(req.name)
        if name in seen:
            continue
        seen.add(name)
        todo += [Requirement(r) for r in metadata.requires(req.name) or []]
    return seen


def _not_in_a_core_install() -> list[str]:
    core = _core_closure() | {"offboard", "pip", "setuptools", "wheel"}
    return sorted(
        module
        for module, dists in metadata.packages_distributions().items()
        if not any(_norm(d) in core for d in dists) and module.isidentifier()
    )


def test_the_demo_flies_on_the_core_install_alone(tmp_path: Path) -> None:
    blocked = _not_in_a_core_install()
    assert {"scipy", "pytest", "mavsdk", "dask", "foxglove", "yaml"} <= set(blocked)  # (what the extra adds)
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE.format(blocked=blocked))
    env = {
        "PYTHONPATH": f"{site}:{ROOT}",
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "MPLBACKEND": "Agg",
    }
    check = subprocess.run([sys.executable, "-c", "import scipy"], env=env, capture_output=True, text=True)
    assert check.returncode != 0 and "scipy" in check.stderr  # the block holds
    log = tmp_path / "demo.mcap"
    argv = [sys.executable, "-m", "offboard", "demo", str(FLIGHTS / "hover.toml"), "--speed", "2"]
    r = subprocess.run(
        [*argv, "--log", str(log), "--json"], env=env, capture_output=True, text=True, timeout=200
    )
    # flown to the end: 0 completed, 3 with a breach; 1 (aborted) is a busy machine's lost offboard signal
    assert r.returncode in (0, 1, 3) and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert json.loads(r.stdout.splitlines()[-1])["log"] == str(log)
    assert log.stat().st_size > 10_000


def test_the_quick_start_installs_the_core_and_names_the_tests_extra() -> None:
    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", quick, flags=re.S)
    assert len(blocks) == 2, blocks  # exactly two commands: install and demo, then the tests
    install, tests = (b.strip() for b in blocks)
    assert "pip install -e ." in install and "[" not in install and install.endswith("offboard demo")
    assert tests == "python -m pytest -q -n 2"  # .ci/run runs this string verbatim
    assert 'pip install -e ".[test]"' in quick  # ... and the README says which extra it needs
