"""offboard.px4sitl without flying: finding and unpacking a SITL (real .tar.zst archives), and an instance's
life cycle on stand-in executables (real processes: a ``bin/px4`` shell script that boots, fails or
hangs), so these run everywhere, PX4 or not. The real PX4 is flown in test_px4_flights.py."""

from __future__ import annotations

import io
import multiprocessing
import os
import platform
import socket
import tarfile
import time
from pathlib import Path

import pytest
import zstandard

from offboard import px4sitl
from offboard.px4sitl import Px4Sitl, Px4SitlError, find_sitl, instance_in_use, lock_path, unpack

linux_x86 = pytest.mark.skipif(
    platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"),
    reason="PX4 SITL (SIH) runs on Linux x86_64 only",
)
INSTANCE = 8  # the stand-ins take the instance's lock and sockets' names like PX4 does: one of ours


def _sitl_tree(root: Path, px4_script: str) -> Path:
    (root / "bin").mkdir(parents=True)
    (root / "etc" / "init.d-posix").mkdir(parents=True)
    px4 = root / "bin" / "px4"
    px4.write_text("#!/bin/sh\n" + px4_script)
    px4.chmod(0o755)
    (root / "bin" / "px4-commander").symlink_to("px4")
    return root


def _archive(path: Path, tree: Path) -> Path:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(tree, arcname="px4-sitl-sih")
    path.write_bytes(zstandard.ZstdCompressor().compress(buf.getvalue()))
    return path


def test_find_a_dir_an_archive_and_say_why_not(tmp_path: Path) -> None:
    tree = _sitl_tree(tmp_path / "src" / "px4-sitl-sih", "exit 0\n")
    assert find_sitl(tree) == tree
    assert find_sitl(tmp_path / "src") == tree  # the directory holding it
    arch = _archive(tmp_path / "px4-sitl-sih.tar.zst", tree)
    root = find_sitl(arch, cache=tmp_path / "cache")
    assert root.parent.parent == tmp_path / "cache" and root.name == "px4-sitl-sih"
    assert os.access(root / "bin" / "px4", os.X_OK) and (root / "bin" / "px4-commander").is_symlink()
    for bad, words in (
        (tmp_path / "nowhere", "PX4 SITL not found"),
        (tmp_path / "cache", None),  # the cache itself holds an unpacked SITL: found
        (tmp_path / "empty", "no PX4 SITL there"),
        (tmp_path / "plan.toml", "not a PX4 SITL directory or .tar.zst archive"),
    ):
        if bad.name == "empty":
            bad.mkdir()
        if bad.suffix == ".toml":
            bad.write_text("x")
        if words is None:
            assert find_sitl(bad) == root
            continue
        with pytest.raises(Px4SitlError) as exc:
            find_sitl(bad)
        assert str(bad) in str(exc.value) and words in str(exc.value) and "\n" not in str(exc.value)
    junk = tmp_path / "junk.tar.zst"
    junk.write_bytes(b"not zstd at all")
    with pytest.raises(Px4SitlError, match=r"not a readable PX4 SITL \.tar\.zst archive"):
        find_sitl(junk, cache=tmp_path / "cache2")
    assert not any((tmp_path / "cache2").iterdir())  # nothing half-unpacked is left behind


def _unpack_in_child(args: tuple[str, str]) -> str:
    return str(unpack(args[0], args[1]))


def test_unpacking_is_done_once_and_atomically_by_racing_processes(tmp_path: Path) -> None:
    tree = _sitl_tree(tmp_path / "src" / "px4-sitl-sih", "exit 0\n")
    for i in range(200):  # enough files that the unpacks overlap
        (tree / "etc" / f"f{i}").write_bytes(os.urandom(2048))
    arch = _archive(tmp_path / "a.tar.zst", tree)
    cache = tmp_path / "cache"
    with multiprocessing.get_context("spawn").Pool(4) as pool:
        roots = pool.map(_unpack_in_child, [(str(arch), str(cache))] * 4)
    assert len(set(roots)) == 1
    assert [p.name for p in cache.iterdir()] == [Path(roots[0]).parent.name]  # no temporary dirs left
    assert len(list((Path(roots[0]) / "etc").iterdir())) == 201
    mtime = Path(roots[0]).stat().st_mtime_ns
    assert unpack(arch, cache) == Path(roots[0]) and Path(roots[0]).stat().st_mtime_ns == mtime  # cached


def test_instance_ports_and_names() -> None:
    with pytest.raises(Px4SitlError, match=r"instance 10: must be in 0\.\.9"):
        Px4Sitl(Path("/nonexistent"), 10)
    s = Px4Sitl.__new__(Px4Sitl)
    s.instance = 3
    assert (s.offboard_url, s.api_port, s.gcs_port, s.truth_url, s.display_port, s.sysid) == (
        "udpin://127.0.0.1:14543",
        14583,
        18573,
        "udpin://127.0.0.1:19413",
        19453,
        4,
    )


BOOTS = """
exec 9>/tmp/px4_lock-$3   # what PX4 does: hold the instance's lock while it runs
flock -n 9 || exit 1
echo "INFO  [px4] instance: $3"
echo "LOSS=$PX4_PARAM_COM_OF_LOSS_T SDLOG=$PX4_PARAM_SDLOG_MODE AUTOSTART=$PX4_SYS_AUTOSTART"
echo "INFO  [commander] Ready for takeoff!"
sleep 1000 &
wait
"""


@linux_x86
def test_an_instance_boots_reports_its_log_and_is_stopped_with_its_group(tmp_path: Path) -> None:
    root = _sitl_tree(tmp_path / "sitl", BOOTS)
    (root / "bin" / "px4-commander").unlink()
    (root / "bin" / "px4-commander").write_text('#!/bin/sh\necho "commander $*"\n')
    (root / "bin" / "px4-commander").chmod(0o755)
    with Px4Sitl(root, INSTANCE, workdir=tmp_path / "w", params={"COM_OF_LOSS_T": 2.5}) as px4:
        assert px4.running() and instance_in_use(INSTANCE)
        text = px4.log_text()
        assert "LOSS=2.5 SDLOG=-1 AUTOSTART=10040" in text
        assert px4.shell("commander", "status").strip() == f"commander --instance {INSTANCE} status"
        pgid = os.getpgid(px4.proc.pid)  # type: ignore[union-attr]
        assert pgid == px4.proc.pid  # type: ignore[union-attr]
        with pytest.raises(Px4SitlError, match="is in use"):
            Px4Sitl(root, INSTANCE, workdir=tmp_path / "w2").start()
    assert not px4.running()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:  # the background `sleep` went with it (once init has reaped it)
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    with pytest.raises(ProcessLookupError):
        os.killpg(pgid, 0)
    assert not instance_in_use(INSTANCE) and not lock_path(INSTANCE).exists()
    px4.stop()  # idempotent


@linux_x86
def test_boot_failures_are_one_line_with_the_end_of_the_log(tmp_path: Path) -> None:
    dies = _sitl_tree(tmp_path / "dies", 'echo "ERROR [px4] no etc/init.d-posix/rcS"\necho "boom"\nexit 3\n')
    with pytest.raises(Px4SitlError) as exc:
        Px4Sitl(dies, INSTANCE, workdir=tmp_path / "w1").start()
    msg = str(exc.value)
    assert (
        "exited during boot (code 3): ERROR [px4] no etc/init.d-posix/rcS | boom" in msg and "\n" not in msg
    )
    hangs = _sitl_tree(tmp_path / "hangs", 'echo "INFO  [px4] starting"\nexec sleep 1000\n')
    sitl = Px4Sitl(hangs, INSTANCE, workdir=tmp_path / "w2")
    t0 = time.monotonic()
    with pytest.raises(Px4SitlError, match=r"not ready within 1 s: INFO  \[px4\] starting"):
        sitl.start(timeout_s=1.0)
    assert time.monotonic() - t0 < 5.0
    assert not sitl.running()  # stopped on the failure
    with pytest.raises(Px4SitlError, match="no command 'nosuch'"):
        sitl.shell("nosuch")


def test_leftover_lock_and_socket_of_a_dead_instance_are_removed(tmp_path: Path) -> None:
    lock, sock = lock_path(INSTANCE), px4sitl.socket_path(INSTANCE)
    if instance_in_use(INSTANCE):
        pytest.skip(f"PX4 instance {INSTANCE} is running here")
    lock.write_text("")
    sock.write_text("")
    Px4Sitl(_sitl_tree(tmp_path / "s", "exit 0\n"), INSTANCE)._clean_leftovers()
    assert not lock.exists() and not sock.exists()


@linux_x86
def test_a_taken_port_is_refused_before_and_during_boot(tmp_path: Path) -> None:
    # PX4 boots to "Ready for takeoff" even when its ports are taken (another PX4 of the same instance
    # whose lock file is gone): the client would then fly that one. Refused before starting ...
    root = _sitl_tree(tmp_path / "sitl", BOOTS)
    api = px4sitl.API_LOCAL_PORT + INSTANCE
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("0.0.0.0", api))
    try:
        with pytest.raises(Px4SitlError, match=f"UDP port {api} is in use"):
            Px4Sitl(root, INSTANCE, workdir=tmp_path / "w1").start()
    finally:
        holder.close()
    # ... and when PX4 says so while booting
    ready = 'echo "INFO  [commander]'
    failed = 'echo "INFO  [mavlink] mode: Onboard, on udp port 14588"; echo "WARN  [mavlink] bind failed"\n'
    says = _sitl_tree(tmp_path / "says", BOOTS.replace(ready, failed + ready))
    sitl = Px4Sitl(says, INSTANCE, workdir=tmp_path / "w2")
    with pytest.raises(
        Px4SitlError, match=r"a MAVLink port is in use: .*udp port 14588 \| WARN .*bind failed"
    ):
        sitl.start()
    assert not sitl.running()
