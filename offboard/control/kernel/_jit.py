"""The decorator every kernel function uses: numba's ``njit(cache=True)``, with a cache stamped by the whole
kernel package.

numba keys a cached function on the content of its own file only; a kernel whose callee (or a layout
constant) lives in another file of this package would load stale machine code after that file changed. So
a cache locator for this package's files stamps each entry with the content hash of every ``*.py`` here,
and any change in the package recompiles every kernel once. numba picks its locator from a class list when
a function is decorated; this module puts the package's locator first before anything is decorated (every
kernel module imports ``jit`` from here).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Any

import numba
from numba.core import caching

_DIR = Path(__file__).resolve().parent


@functools.cache
def _package_hash(stat_key: tuple[tuple[str, int, int], ...]) -> str:
    h = hashlib.sha256()
    for name, _, _ in stat_key:
        h.update(name.encode())
        h.update((_DIR / name).read_bytes())
    return h.hexdigest()


def package_stamp() -> str:
    """Content hash of every source file of the kernel package (re-read when one's size or mtime moves)."""
    key = tuple((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(_DIR.glob("*.py")))
    return _package_hash(key)


class _PackageLocator(caching.InTreeCacheLocator):
    """numba's in-tree (``__pycache__``) cache for the kernel package's functions, stamped by the package."""

    def get_source_stamp(self) -> Any:
        return package_stamp()

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if Path(py_file).resolve().parent != _DIR:
            return None  # any other file: numba's own locators
        return super().from_function(py_func, py_file)


if _PackageLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, _PackageLocator)

jit = numba.njit(cache=True)
