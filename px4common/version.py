"""The distribution's version, from its installed metadata: pyproject.toml's ``version`` is the one source
(``offboard.__version__`` and ``sim_bridge.__version__`` are this)."""

from __future__ import annotations

from importlib import metadata

try:
    VERSION = metadata.version("offboard")
except metadata.PackageNotFoundError:  # a checkout on sys.path that was never installed
    VERSION = "0+unknown"
