"""The dependency direction of docs/architecture.md, enforced on the source tree (imports read with ast)."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.helpers.paths import ROOT

# Pure modules: math and logic only. A path names a module file or a whole package directory.
PURE = [
    "offboard/control",
    "offboard/trajectory.py",
    "offboard/identify.py",
    "offboard/frames.py",
    "offboard/flight/machine.py",
    "offboard/flight/failsafe.py",
    "offboard/library.py",
    "offboard/review/metrics.py",
    "sim_bridge/plant.py",
    "sim_bridge/autopilot",
    "sim_bridge/frames.py",
    "sim_bridge/wind.py",
    "sim_bridge/kernels.py",
    "sim_bridge/faults.py",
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


def test_the_common_leaf_imports_neither_program() -> None:
    """px4common is what both programs share: it imports nothing of offboard or sim_bridge, and no I/O
    or concurrency beyond reading a file."""
    paths = sorted((ROOT / "px4common").rglob("*.py"))
    assert paths, "px4common must exist and hold modules"
    offenders = [
        f"{path.relative_to(ROOT)} imports {n}"
        for path in paths
        for n in sorted(_imports(path))
        if _top(n) in {"offboard", "sim_bridge"} | FORBIDDEN_IN_PURE
    ]
    assert not offenders, "px4common must stay a leaf:\n" + "\n".join(offenders)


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


# --- no import cycle among the modules of offboard and sim_bridge ------------------------------------------


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _internal_imports(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports anywhere (module level, in functions, under TYPE_CHECKING):
    ``import a.b`` -> a.b; ``from a import b`` -> a.b if that is a module, else a; relative imports
    resolved against the module's package."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in known else base)
    return {m for m in found if m in known and m != name}


def _import_graph() -> dict[str, set[str]]:
    paths = [p for pkg in ("offboard", "sim_bridge") for p in sorted((ROOT / pkg).rglob("*.py"))]
    known = {_module_name(p) for p in paths}
    return {_module_name(p): _internal_imports(p, known) for p in paths}


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle (a -> b -> ... -> a) if there is any (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_no_import_cycle_in_offboard_or_sim_bridge() -> None:
    graph = _import_graph()
    cycle = _find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_finder_finds_cycles() -> None:
    graph = _import_graph()
    assert "offboard.control.kernel.axis" in graph["offboard.control.kernel.chain_step"]  # it reads imports
    assert "offboard.errors" in graph["offboard.config"]
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None
