"""The shipped flight plans, campaign specs and vehicle profiles: package data ``offboard.flights``.

Found through importlib.resources, the same way from a checkout (``offboard/flights`` links to
``flights/``), an editable install and an installed wheel (which holds a copy), so ``offboard demo``,
``offboard check figure8`` and a plan's ``[vehicle] profile = "sim_bridge"`` work from any directory.
A name given on the command line is a path first (as typed, relative to the working directory), then a
shipped name (``figure8`` or ``figure8.toml``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DATA_PACKAGE = "offboard.flights"
KINDS = {"plan": "", "campaign": "campaigns", "vehicle": "vehicles"}  # kind -> folder in the package


def data_dir(kind: str = "plan") -> Path:
    """The folder holding the shipped files of ``kind`` (plan, campaign, vehicle)."""
    root = resources.files(DATA_PACKAGE)
    if not isinstance(root, Path):  # a zip import: the loaders read files by path
        raise RuntimeError(f"{DATA_PACKAGE} is not on the file system ({root})")
    return root / KINDS[kind] if KINDS[kind] else root


def shipped(kind: str = "plan") -> list[str]:
    """The names (file stems) of the shipped files of ``kind``, sorted."""
    return sorted(p.stem for p in data_dir(kind).glob("*.toml"))


def shipped_path(kind: str, name: str) -> Path:
    """The shipped file ``name`` (``figure8`` or ``figure8.toml``) of ``kind``; it may not exist."""
    return data_dir(kind) / (name if name.endswith(".toml") else f"{name}.toml")


def find(kind: str, arg: str | Path) -> Path:
    """``arg`` as a path if a file or anything else is there; else the shipped file of that name when
    there is one; else ``arg`` unchanged, so the loader's own message names what was typed."""
    path = Path(arg)
    try:
        if path.exists() or path.is_symlink() or len(path.parts) != 1:
            return path
        cand = shipped_path(kind, path.name)
        return cand if cand.is_file() else path
    except (OSError, ValueError):  # a name the OS refuses (too long, a NUL): the loader says so
        return path


def listing() -> dict[str, list[str]]:
    """Every shipped name by kind, and the folder each lives in: ``offboard plans``."""
    return {kind: shipped(kind) for kind in KINDS}
