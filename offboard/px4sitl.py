"""A real PX4 SITL (built-in SIH physics) as a child process: find it, start instance N, stop it.

The build is the one docs/px4.md describes: PX4-Autopilot ``px4_sitl_default`` for Linux x86_64 with the
airframe ``sihsim_quadx`` (SYS_AUTOSTART 10040), no Gazebo. It comes as a directory (``bin/px4``,
``etc/``) or as the ``.tar.zst`` archive of one; an archive is unpacked once into a cache directory keyed
by its SHA-256 (``$XDG_CACHE_HOME/offboard/px4-sitl/<hash>``, default ``~/.cache``): unpacked into a
temporary sibling, then renamed into place, so two processes never see or leave a half-unpacked tree.

Instance ``N`` (0..9) moves every port by N and has ``MAV_SYS_ID = N + 1``:

=====================  ==============  ====================  =============================================
link                   PX4 binds       PX4 sends to          here
=====================  ==============  ====================  =============================================
API / offboard         14580+N         127.0.0.1:14540+N     ``offboard_url`` (the client binds 14540+N)
GCS                    18570+N         127.0.0.1:14550       ``gcs_port``
SIH display            19450+N         127.0.0.1:19410+N     ``truth_url``: HIL_STATE_QUATERNION (truth)
=====================  ==============  ====================  =============================================

PX4 sends the API link of every instance above 9 to 14549 too, so instance 9 shares its offboard port
with all of them: ``free_instance`` never picks 9, and ``start`` refuses it while any instance above 9
runs (a client on 14549 would latch whichever vehicle spoke first).

Only one PX4 per instance number runs on a machine: it holds ``/tmp/px4_lock-N`` (flock) and serves its
shell on ``/tmp/px4-sock-N``. ``shell("commander", "status")`` runs ``bin/px4-commander --instance N
status`` against it. PX4 runs in its own process group, which ``stop()`` ends (SIGTERM, then SIGKILL) in
every case (context manager, ``atexit``, and PR_SET_PDEATHSIG so it dies with a parent killed by SIGKILL;
that signal follows the *thread* that started it, so start an instance from a thread that outlives it);
leftover lock and socket files of a dead instance are removed.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import fcntl
import hashlib
import os
import platform
import re
import shutil
import signal
import socket
import subprocess
import tarfile
import tempfile
import time
import weakref
from collections.abc import Mapping
from pathlib import Path

from offboard.errors import OffboardError

API_REMOTE_PORT = 14540  # + N: the client binds this (PX4 sends to 127.0.0.1:14540+N)
API_LOCAL_PORT = 14580  # + N: PX4 binds this
GCS_LOCAL_PORT = 18570  # + N: PX4 binds this, sends to 127.0.0.1:14550
GCS_REMOTE_PORT = 14550
TRUTH_REMOTE_PORT = 19410  # + N: PX4's SIH display link sends here (HIL_STATE_QUATERNION)
DISPLAY_LOCAL_PORT = 19450  # + N: PX4 binds this
MAX_INSTANCE = 9  # PX4 moves the API remote port by N only up to 9
READY_TEXT = "Ready for takeoff"
SIH_ENV = {
    "PX4_SYS_AUTOSTART": "10040",
    "PX4_SIMULATOR": "sihsim",
    "PX4_SIM_MODEL": "sihsim_quadx",
    "HEADLESS": "1",
}
MIN_GLIBC = (2, 34)
BOOT_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 5.0
_PR_SET_PDEATHSIG = 1


class Px4SitlError(OffboardError):
    """A PX4 SITL could not be found, unpacked, started or spoken to (one line, naming what and where)."""


# --- finding / unpacking ------------------------------------------------------------------------------


def check_platform() -> None:
    """The build runs on Linux x86_64 with glibc >= 2.34 only; anything else is one clear line."""
    machine = platform.machine().lower()
    system = platform.system()
    if system != "Linux" or machine not in ("x86_64", "amd64"):
        raise Px4SitlError(f"PX4 SITL (SIH) needs Linux x86_64; this is {system} {machine}")
    libc, ver = platform.libc_ver()
    nums = tuple(int(x) for x in re.findall(r"\d+", ver)[:2])
    if libc != "glibc" or len(nums) < 2 or nums < MIN_GLIBC:
        have = f"{libc} {ver}".strip() or "no glibc"
        raise Px4SitlError(f"PX4 SITL (SIH) needs glibc >= 2.34; this system has {have}")


def _is_root(path: Path) -> bool:
    return (path / "bin" / "px4").is_file() and (path / "etc" / "init.d-posix").is_dir()


def _root_in(path: Path) -> Path | None:
    """``path`` itself or a directory at most two levels below it that holds ``bin/px4`` and ``etc/``."""
    if _is_root(path):
        return path
    for depth in ("*", "*/*"):
        for cand in sorted(path.glob(depth)):
            if cand.is_dir() and _is_root(cand):
                return cand
    return None


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/offboard/px4-sitl`` (default ``~/.cache``); if that cannot be created (a read-only
    home in CI), ``<tmp>/offboard-px4-sitl-<uid>``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    path = Path(base) / "offboard" / "px4-sitl"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        path = Path(tempfile.gettempdir()) / f"offboard-px4-sitl-{os.getuid()}"
    return path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def unpack(archive: str | Path, cache: str | Path | None = None) -> Path:
    """Unpack a PX4 SITL ``.tar.zst`` once into ``cache/<sha256[:16]>`` and return the SITL root in it.

    Atomic: the tree is unpacked into a temporary directory beside the final one and renamed into place;
    if another process got there first, its tree is used and ours is removed."""
    import zstandard

    src = Path(archive)
    try:
        digest = _sha256(src)
    except OSError as exc:
        raise Px4SitlError(f"{src}: cannot read the PX4 SITL archive: {exc.strerror or exc}") from None
    parent = Path(cache) if cache is not None else cache_dir()
    final = parent / digest[:16]
    if final.is_dir():
        root = _root_in(final)
        if root is not None:
            return root
        raise Px4SitlError(f"{final}: cached PX4 SITL has no bin/px4 (remove the directory to unpack again)")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{digest[:16]}.", dir=parent))
    except OSError as exc:
        raise Px4SitlError(f"{parent}: cannot create the PX4 SITL cache: {exc.strerror or exc}") from None
    try:
        try:
            with open(src, "rb") as f:
                reader = zstandard.ZstdDecompressor().stream_reader(f)
                with tarfile.open(fileobj=reader, mode="r|") as tar:
                    tar.extractall(tmp, filter="data")
        except (OSError, tarfile.TarError, zstandard.ZstdError) as exc:
            raise Px4SitlError(f"{src}: not a readable PX4 SITL .tar.zst archive ({exc})") from None
        if _root_in(tmp) is None:
            raise Px4SitlError(f"{src}: the archive holds no PX4 SITL (no bin/px4 and etc/init.d-posix)")
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # not a lost race: a real failure
                raise Px4SitlError(f"{final}: cannot move the unpacked PX4 SITL into place") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    root = _root_in(final)
    assert root is not None
    return root


def find_sitl(path: str | Path, cache: str | Path | None = None) -> Path:
    """The SITL root (holding ``bin/px4`` and ``etc/``) for a directory or a ``.tar.zst`` archive."""
    p = Path(path).expanduser()
    if p.is_dir():
        root = _root_in(p)
        if root is None:
            raise Px4SitlError(f"{p}: no PX4 SITL there (no bin/px4 and etc/init.d-posix)")
        return root
    if p.is_file():
        if not p.name.endswith((".tar.zst", ".tzst")):
            raise Px4SitlError(f"{p}: not a PX4 SITL directory or .tar.zst archive")
        return unpack(p, cache)
    raise Px4SitlError(f"{p}: PX4 SITL not found (give its directory or its .tar.zst archive)")


# --- instances ----------------------------------------------------------------------------------------


def lock_path(instance: int) -> Path:
    return Path(f"/tmp/px4_lock-{instance}")


def socket_path(instance: int) -> Path:
    return Path(f"/tmp/px4-sock-{instance}")


def instance_in_use(instance: int) -> bool:
    """True while a PX4 holds the instance's lock (``/tmp/px4_lock-N``, flock'd by the running server)."""
    path = lock_path(instance)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return True  # someone else's file we cannot even open: treat the instance as taken
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # (closing releases our flock)
    return False


def _udp_free(port: int, host: str = "0.0.0.0") -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError:
        return False
    finally:
        s.close()
    return True


PAYLOAD_LOCAL_PORT = 14280  # + N: PX4's camera payload link
GIMBAL_LOCAL_PORT = 13030  # + N: PX4's gimbal link


def px4_ports(instance: int) -> tuple[int, ...]:
    """The UDP ports PX4 instance N binds. PX4 boots to "Ready for takeoff" even when they are taken
    (it only logs "bind failed"): a client would then talk to whatever holds them."""
    bases = (API_LOCAL_PORT, GCS_LOCAL_PORT, DISPLAY_LOCAL_PORT, PAYLOAD_LOCAL_PORT, GIMBAL_LOCAL_PORT)
    return tuple(base + instance for base in bases)


def instance_ports(instance: int) -> tuple[int, ...]:
    """Every UDP port instance N binds or sends to on this host (PX4's, and the client's and truth's)."""
    return (API_REMOTE_PORT + instance, TRUTH_REMOTE_PORT + instance, *px4_ports(instance))


def _sharing_14549() -> list[int]:
    """Running instances above 9 (their API links send to 14549, instance 9's offboard port)."""
    found = []
    for path in Path("/tmp").glob("px4_lock-*"):
        m = re.fullmatch(r"px4_lock-(\d+)", path.name)
        if m and int(m.group(1)) > MAX_INSTANCE and instance_in_use(int(m.group(1))):
            found.append(int(m.group(1)))
    return sorted(found)


def free_instance(candidates: range | tuple[int, ...] = range(MAX_INSTANCE)) -> int:
    """The first instance number (0..8 by default: not 9, see the module's docstring) that no PX4 holds
    and whose UDP ports are all free."""
    for i in candidates:
        if not instance_in_use(i) and all(_udp_free(p) for p in instance_ports(i)):
            return i
    raise Px4SitlError(
        f"no free PX4 SITL instance among {list(candidates)} (each is running, or its ports are taken)"
    )


def _pdeathsig() -> None:  # in the child, before exec: PX4 gets SIGTERM when its parent dies
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


_live: weakref.WeakSet[Px4Sitl] = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:
    for sitl in list(_live):
        sitl.stop()


class Px4Sitl:
    """One PX4 SITL (SIH) instance. ``start()`` boots it in ``workdir`` (a fresh one: factory parameters)
    with ``params`` as PX4_PARAM_<NAME> overrides and waits for "Ready for takeoff"; ``stop()`` ends it.
    Use it as a context manager::

        with Px4Sitl(find_sitl("px4-sitl-sih.tar.zst"), instance=1).start() as px4:
            fly(plan, px4.offboard_url)
    """

    def __init__(
        self,
        root: str | Path,
        instance: int = 0,
        *,
        workdir: str | Path | None = None,
        params: Mapping[str, float | int | str] | None = None,
        speed_factor: float = 1.0,
        ulog: bool = False,
    ) -> None:
        if not 0 <= int(instance) <= MAX_INSTANCE:
            raise Px4SitlError(f"PX4 SITL instance {instance}: must be in 0..{MAX_INSTANCE}")
        self.root = Path(root)
        if not _is_root(self.root):
            raise Px4SitlError(f"{self.root}: no PX4 SITL there (no bin/px4 and etc/init.d-posix)")
        self.instance = int(instance)
        self._own_workdir = workdir is None
        self.workdir: Path | None = Path(workdir) if workdir is not None else None
        self.params: dict[str, str] = {str(k): str(v) for k, v in (params or {}).items()}
        if not ulog:
            self.params.setdefault("SDLOG_MODE", "-1")  # no ULog file: less disk and CPU on a small machine
        for name in self.params:
            if not re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", name):
                raise Px4SitlError(f"PX4 parameter {name!r}: not a PX4 parameter name")
        self.speed_factor = float(speed_factor)
        self.proc: subprocess.Popen[bytes] | None = None
        self.boot_s = 0.0

    # --- ports and URLs -----------------------------------------------------------------------------------

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def offboard_port(self) -> int:
        """Where PX4's API/offboard link sends (the client binds it)."""
        return API_REMOTE_PORT + self.instance

    @property
    def offboard_url(self) -> str:
        return f"udpin://127.0.0.1:{self.offboard_port}"

    @property
    def api_port(self) -> int:
        """PX4's own API/offboard port (a second client sends here)."""
        return API_LOCAL_PORT + self.instance

    @property
    def gcs_port(self) -> int:
        """PX4's GCS link port (it sends to 127.0.0.1:14550)."""
        return GCS_LOCAL_PORT + self.instance

    @property
    def truth_port(self) -> int:
        """Where PX4's SIH display link sends HIL_STATE_QUATERNION (ground truth)."""
        return TRUTH_REMOTE_PORT + self.instance

    @property
    def truth_url(self) -> str:
        return f"udpin://127.0.0.1:{self.truth_port}"

    @property
    def display_port(self) -> int:
        """PX4's SIH display link port."""
        return DISPLAY_LOCAL_PORT + self.instance

    @property
    def log_path(self) -> Path:
        assert self.workdir is not None, "not started"
        return self.workdir / "px4.log"

    # --- lifecycle --------------------------------------------------------------------------------------

    def __enter__(self) -> Px4Sitl:
        if self.proc is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def start(self, timeout_s: float = BOOT_TIMEOUT_S) -> Px4Sitl:
        """Boot PX4 and wait for "Ready for takeoff"; on any failure it is stopped and the error (one line)
        carries the end of its log."""
        if self.proc is not None:
            raise Px4SitlError(f"PX4 SITL instance {self.instance} was already started")
        check_platform()
        if instance_in_use(self.instance):
            raise Px4SitlError(
                f"PX4 SITL instance {self.instance} is in use ({lock_path(self.instance)} is held by a "
                "running PX4): choose another instance"
            )
        others = _sharing_14549() if self.instance == MAX_INSTANCE else []
        if others:
            raise Px4SitlError(
                f"PX4 SITL instance {self.instance}: its offboard port {self.offboard_port} is also where "
                f"running instance(s) {', '.join(map(str, others))} send (PX4 sends every instance above 9 "
                "there): choose another instance"
            )
        taken = [p for p in px4_ports(self.instance) if not _udp_free(p)]
        if taken:
            raise Px4SitlError(
                f"PX4 SITL instance {self.instance}: UDP port {taken[0]} is in use (another PX4 with "
                f"instance {self.instance} still running, its lock file gone?): stop it or choose another"
            )
        self._clean_leftovers()
        try:
            if self.workdir is None:
                self.workdir = Path(tempfile.mkdtemp(prefix=f"px4-sitl-{self.instance}-"))
            else:
                self.workdir.mkdir(parents=True, exist_ok=True)
            logf = open(self.log_path, "wb")  # noqa: SIM115  (the child has it; closed below)
        except OSError as exc:
            why = exc.strerror or exc
            raise Px4SitlError(f"{self.workdir}: cannot create the PX4 work dir: {why}") from None
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update(SIH_ENV)
        env.update({f"PX4_PARAM_{k}": v for k, v in self.params.items()})
        if self.speed_factor != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed_factor:g}"
        px4, etc = str(self.root / "bin" / "px4"), str(self.root / "etc")
        argv = [px4, "-d", "-i", str(self.instance), "-w", str(self.workdir), etc]
        t0 = time.monotonic()
        try:
            self.proc = subprocess.Popen(
                argv,
                cwd=self.workdir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=logf,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: stop() ends it and anything it started
                preexec_fn=_pdeathsig,
            )
        except OSError as exc:
            raise Px4SitlError(f"cannot start PX4 SITL {argv[0]}: {exc.strerror or exc}") from None
        finally:
            logf.close()
        _live.add(self)
        try:
            self._wait_ready(timeout_s)
        except BaseException:
            self.stop()
            raise
        self.boot_s = time.monotonic() - t0
        return self

    def _wait_ready(self, timeout_s: float) -> None:
        assert self.proc is not None
        deadline = time.monotonic() + timeout_s
        while True:
            text = self._log_bytes()
            if b"bind failed" in text:  # a port taken after our check: never talk to someone else's PX4
                lines = self.log_text().splitlines()
                at = next(i for i, ln in enumerate(lines) if "bind failed" in ln)
                what = " | ".join(ln.strip() for ln in lines[max(0, at - 1) : at + 1])
                raise Px4SitlError(f"PX4 SITL instance {self.instance}: a MAVLink port is in use: {what}")
            if READY_TEXT.encode() in text:
                return
            code = self.proc.poll()
            if code is not None:
                raise Px4SitlError(
                    f"PX4 SITL instance {self.instance} exited during boot (code {code}): {self.log_tail()}"
                )
            if time.monotonic() >= deadline:
                raise Px4SitlError(
                    f"PX4 SITL instance {self.instance} not ready within {timeout_s:g} s: {self.log_tail()}"
                )
            time.sleep(0.1)

    def _log_bytes(self) -> bytes:
        try:
            return self.log_path.read_bytes()
        except OSError:
            return b""

    def log_text(self) -> str:
        return re.sub(r"\x1b\[[0-9;]*m", "", self._log_bytes().decode("utf-8", "replace"))

    def log_tail(self, lines: int = 4) -> str:
        """The last lines of px4.log on one line (" | " between them), colour codes removed."""
        text = [ln.strip() for ln in self.log_text().splitlines() if ln.strip()]
        return " | ".join(text[-lines:]) if text else f"(no output in {self.log_path})"

    def stop(self) -> None:
        """End PX4's process group (SIGTERM, then SIGKILL after 5 s); idempotent, never raises."""
        proc = self.proc
        if proc is not None and proc.returncode is None:
            for sig, wait_s in ((signal.SIGTERM, STOP_TIMEOUT_S), (signal.SIGKILL, STOP_TIMEOUT_S)):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(proc.pid, sig)
                try:
                    proc.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
            # anything left in its group (a shell command it started) goes too
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        _live.discard(self)
        if proc is not None:
            self._clean_leftovers()
            if self._own_workdir and self.workdir is not None:
                shutil.rmtree(self.workdir, ignore_errors=True)

    def _clean_leftovers(self) -> None:
        """A dead instance's lock and socket files (a killed PX4 cannot remove them)."""
        if instance_in_use(self.instance):
            return
        for path in (lock_path(self.instance), socket_path(self.instance)):
            with contextlib.suppress(OSError):
                path.unlink()

    # --- the PX4 shell ------------------------------------------------------------------------------------

    def shell(self, command: str, *args: str, timeout_s: float = 10.0) -> str:
        """Run ``bin/px4-<command> --instance N ARGS`` against the running instance; its output (stdout
        and stderr). A non-zero exit is a Px4SitlError with the output's last line."""
        exe = self.root / "bin" / f"px4-{command}"
        if not re.fullmatch(r"[a-z0-9_]+", command) or not exe.exists():
            raise Px4SitlError(f"PX4 shell: no command {command!r} in {self.root / 'bin'}")
        if not self.running():
            raise Px4SitlError(f"PX4 shell {command}: instance {self.instance} is not running")
        try:
            r = subprocess.run(
                [str(exe), "--instance", str(self.instance), *args],
                stdin=subprocess.DEVNULL,
                capture_output=True,
                timeout=timeout_s,
                cwd=self.workdir,
            )
        except subprocess.TimeoutExpired:
            what = " ".join((command, *args))
            raise Px4SitlError(f"PX4 shell {what}: no answer within {timeout_s:g} s") from None
        out = re.sub(r"\x1b\[[0-9;]*m", "", (r.stdout + r.stderr).decode("utf-8", "replace"))
        if r.returncode != 0:
            last = [ln.strip() for ln in out.splitlines() if ln.strip()]
            raise Px4SitlError(
                f"PX4 shell {command} {' '.join(args)}: exit {r.returncode}: {last[-1] if last else ''}"
            )
        return out

    def param(self, name: str) -> str:
        """A parameter's current value as PX4 prints it (``param show``)."""
        out = self.shell("param", "show", name)
        m = re.search(rf"{re.escape(name)} \[[^\]]*\] ?:\s*(\S+)", out)
        if not m:
            raise Px4SitlError(f"PX4 parameter {name}: not found ({out.strip().splitlines()[-1:]})")
        return m.group(1)
