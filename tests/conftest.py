"""Shared fixtures: a free loopback UDP port, and real PX4 SITL (SIH) instances.

PX4 is found from ``--px4-sitl PATH`` or the environment variable OFFBOARD_PX4_SITL (a SITL directory or
its ``.tar.zst`` archive, unpacked once into a cache). Without one, PX4 tests skip with a one-line
reason; under CI (CI=true) they fail instead, so a CI run can never pass without flying real PX4.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pytest

from offboard.px4sitl import Px4Sitl, Px4SitlError, check_platform, find_sitl

PX4_ENV = "OFFBOARD_PX4_SITL"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--px4-sitl",
        metavar="PATH",
        default=None,
        help=f"PX4 SITL (SIH) directory or .tar.zst archive for tests/px4 (default: ${PX4_ENV})",
    )


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.fixture
def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    return _free_udp_port()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``-n 2``, ``--dist loadgroup``) every test that boots real PX4 runs on one
    worker, one after another: PX4 SIH runs in real time, and two at once beside the other flights would
    share the two cores (each test still has its own instance), and tests/px4/test_px4sitl.py's stand-ins
    take instance 8's lock as the demo test's PX4 does. The rest spreads over the workers."""
    px4_dir = Path(__file__).parent / "px4"
    for item in items:
        if "px4_sitl_root" in getattr(item, "fixturenames", ()) or px4_dir in item.path.parents:
            item.add_marker(pytest.mark.xdist_group("px4"))


def _no_px4(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI: PX4 SITL required: {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def px4_sitl_root(request: pytest.FixtureRequest) -> Path:
    """The PX4 SITL root (``bin/px4``, ``etc/``), unpacked from an archive if need be."""
    path = request.config.getoption("--px4-sitl") or os.environ.get(PX4_ENV)
    if not path:
        _no_px4(f"no PX4 SITL: give --px4-sitl PATH or set {PX4_ENV} (a SITL dir or .tar.zst)")
    try:
        check_platform()
        return find_sitl(path)
    except Px4SitlError as exc:
        _no_px4(str(exc))
    raise AssertionError("unreachable")


_USED_INSTANCES: set[int] = set()

Px4Factory = Callable[..., Px4Sitl]


@pytest.fixture
def px4_sitl(px4_sitl_root: Path, tmp_path: Path) -> Iterator[Px4Factory]:
    """A factory: ``px4_sitl(instance, params={...})`` boots PX4 instance ``instance`` (each test uses its
    own number, so tests never share an instance, even when run in parallel) in a fresh work dir under
    the test's tmp_path and returns it, ready for takeoff. Every instance started is stopped after the
    test, whatever happened."""
    started: list[Px4Sitl] = []

    def start(
        instance: int, params: Mapping[str, float | int | str] | None = None, boot_timeout_s: float = 60.0
    ) -> Px4Sitl:
        assert instance not in _USED_INSTANCES, f"PX4 instance {instance} is already used by another test"
        _USED_INSTANCES.add(instance)
        sitl = Px4Sitl(px4_sitl_root, instance, workdir=tmp_path / f"px4-{instance}", params=params)
        started.append(sitl)
        sitl.start(boot_timeout_s)
        return sitl

    try:
        yield start
    finally:
        for sitl in started:
            sitl.stop()
