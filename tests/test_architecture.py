"""The dependency direction of DESIGN.md, enforced on the source tree (imports read with ast)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Pure modules: math and logic only. A path names a module file or a whole package directory.
PURE = [
    "offboard/control",
    "offboard/trajectory.py",
    "offboard/frames.py",
    "offboard/flight/machine.py",
    "offboard/review/metrics.py",
    "sim_bridge/plant.py",
    "sim_bridge/autopilot",
    "sim_bridge/frames.py",
    "sim_bridge/wind.py",
    "sim_bridge/kernels.py",
]
FORBIDDEN_IN_PURE = {"socket", "threading", "asyncio", "time", "pymavlink", "mcap", "subprocess", "selectors"}


def _modules(rel: str) -> list[Path]:
    path = ROOT / rel
    if path.is_dir():
        return sorted(path.rglob("*.py"))
    return [path] if path.exists() else []


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _top(name: str) -> str:
    return name.split(".")[0]


def test_pure_modules_import_no_io_or_concurrency() -> None:
    offenders = []
    for rel in PURE:
        for path in _modules(rel):
            bad = sorted(n for n in _imports(path) if _top(n) in FORBIDDEN_IN_PURE)
            if bad:
                offenders.append(f"{path.relative_to(ROOT)} imports {', '.join(bad)}")
    assert not offenders, "pure modules must stay pure:\n" + "\n".join(offenders)


def test_sim_bridge_never_imports_offboard() -> None:
    offenders = [
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / "sim_bridge").rglob("*.py"))
        if any(_top(n) == "offboard" for n in _imports(path))
    ]
    assert not offenders, f"sim_bridge must not import offboard: {offenders}"


def test_controller_never_imports_sim_bridge() -> None:
    offenders = [
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / "offboard").rglob("*.py"))
        if path.is_relative_to(ROOT / "offboard" / "control") or path.name in {"trajectory.py", "config.py"}
        if any(_top(n) == "sim_bridge" for n in _imports(path))
    ]
    assert not offenders, f"offboard.control must not import sim_bridge: {offenders}"


def test_the_checker_sees_imports() -> None:
    # Guard against a checker that passes because it reads nothing.
    assert {"argparse", "offboard.errors"} <= _imports(ROOT / "offboard" / "cli.py")
    assert _modules("offboard/control"), "offboard/control must exist and hold modules"
