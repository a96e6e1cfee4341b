"""What ``offboard fly`` and ``offboard demo`` do around a FlightRunner: open the link, start sim_bridge
as a child (demo), install the interrupt handlers, print the live progress line and the summary, and
return the exit code: 0 completed, 3 completed_with_breach (the plan flown, the envelope not kept while
tracking), 1 aborted (docs/safety.md)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from offboard.config import FlightPlan
from offboard.control import PositionControllerConfig
from offboard.control.feasibility import FlownDisturbance
from offboard.errors import NoVehicle, OffboardError
from offboard.flight.runner import FlightResult, FlightRunner
from offboard.flight.setup import controller_config
from offboard.plans import shipped_path
from offboard.transport.link import VehicleLink

if TYPE_CHECKING:
    from offboard.px4wind import WindPlayer
    from offboard.recording.live import LiveServer
    from offboard.transport.mavlink import MavlinkLink
    from offboard.transport.truth import GroundTruth
    from offboard.wind import WindSpec


def default_demo_plan() -> Path:
    return shipped_path("plan", "figure8")


class _Progress:
    """One live line on a terminal (stderr), rewritten at ~5 Hz."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.active = False

    def __call__(self, phase: str, t_s: float, err_m: float, margin: float) -> None:
        e = "  -   " if err_m != err_m else f"{err_m:5.2f}"
        m = "  -  " if margin != margin else f"{margin:+.2f}"
        self.stream.write(f"\r{phase:<12} t={t_s:6.1f} s  |e_p|={e} m  margin={m}   ")
        self.stream.flush()
        self.active = True

    def end(self) -> None:
        if self.active:
            self.stream.write("\n")
            self.stream.flush()
            self.active = False


def _log_path(plan: FlightPlan, log: str | None, no_log: bool) -> Path | None:
    if no_log:
        return None
    if log:
        return Path(log)
    from offboard.recording import default_log_path

    return Path(default_log_path(plan.name))


def _flown_of_wind(spec: Any) -> FlownDisturbance:
    """A PX4 demo's wind (offboard/wind.py WindSpec, or None) as the disturbance the verdict assumes."""
    from offboard.flight.check import flown_of_wind

    return flown_of_wind(spec)


def warn_plan(
    plan: FlightPlan,
    cfg: PositionControllerConfig,
    command: str,
    disturbance: str | FlownDisturbance = "none",
    json_out: bool = False,
) -> None:
    """The warnings of ``offboard check PLAN``, on stderr before flying (the plan is valid; they say where
    it asks for more than the loop or the vehicle can give), and its feasibility verdict in one line on
    stdout (not with ``--json``: stdout holds the result's JSON only, and ``offboard check --json`` gives
    the verdict), under ``disturbance`` (what the flight flies or, for ``fly``, what the user says)."""
    from offboard.flight.check import check_plan

    report = check_plan(plan, cfg, disturbance=disturbance)
    for w in report.warnings:
        print(f"offboard {command}: warning: {w}", file=sys.stderr)
    if report.verdict is not None and not json_out:
        print(f"{command}: {report.verdict.summary()}, vehicle {report.info['vehicle']}", flush=True)


EXIT_COMPLETED = 0
EXIT_ABORTED = 1
EXIT_BREACH = 3  # the plan was flown, the envelope was not kept while tracking
EXIT_CODES = {"completed": EXIT_COMPLETED, "completed_with_breach": EXIT_BREACH, "aborted": EXIT_ABORTED}


def print_result(result: FlightResult, json_out: bool, command: str) -> int:
    r = result
    flew = r.duration_s > 0.0 or r.log is not None
    if not json_out and flew:
        print(f"outcome: {r.outcome} ({r.reason})")
        if r.vehicle_left:
            print(f"vehicle left: {r.vehicle_left}")
        b = r.breach
        print(
            f"duration: {r.duration_s:.1f} s, samples: {r.samples}, steps outside: {b['steps_outside']} "
            f"(tracking; take-off {b['steps_outside_takeoff']}), time outside: {b['time_outside_s']:.2f} s "
            f"({100 * b['time_outside_share']:.1f} %), episodes outside: {b['episodes_outside']}"
        )
        print(
            "position error rms [x y z]: "
            + " ".join(f"{x:.3f}" for x in r.rms_position_m)
            + " m; max: "
            + " ".join(f"{x:.3f}" for x in r.max_position_m)
            + " m"
        )
        print(f"log: {r.log if r.log else '(none)'}")
    elif json_out:
        print(json.dumps(r.to_json_dict()))
    if r.extra.get("log_error"):
        print(f"offboard {command}: warning: the log is incomplete: {r.extra['log_error']}", file=sys.stderr)
    missed = int(r.extra.get("missed_steps", 0))
    if r.samples and missed > 0.05 * r.samples:
        print(
            f"offboard {command}: warning: {missed} control steps came late (> 1.5 telemetry periods): the "
            "loop could not keep up (a busy computer, or --speed too high)",
            file=sys.stderr,
        )
    if r.outcome == "completed_with_breach":
        from offboard.flight.breach import describe_breach

        print(
            f"offboard {command}: warning: the envelope was not kept: {r.tracking_violations} envelope "
            f"violation(s) while tracking ({describe_breach(r.breach)})",
            file=sys.stderr,
        )
    elif r.outcome != "completed":
        left = f" (left: {r.vehicle_left})" if r.vehicle_left else ""
        print(f"offboard {command}: aborted: {r.reason}{left}", file=sys.stderr)
    return EXIT_CODES.get(r.outcome, EXIT_ABORTED)


def run_flight(
    plan: FlightPlan,
    link: VehicleLink,
    *,
    controller_cfg: PositionControllerConfig,
    log_path: Path | None,
    speed: float,
    connection: str,
    json_out: bool,
    command: str,
    truth: GroundTruth | None = None,
    live: LiveServer | None = None,
    wind: WindPlayer | None = None,
) -> int:
    """Fly ``plan`` on ``link`` and print the result; ``truth`` records the ground truth into the log and
    ``wind`` (PX4 SIH) plays its wind schedule from the start to the end of the flight."""
    progress = _Progress(sys.stderr) if sys.stderr.isatty() and not json_out else None
    runner = FlightRunner(
        plan,
        link,
        log_path=log_path,
        speed=speed,
        progress=progress,
        connection=connection,
        controller_cfg=controller_cfg,
    )
    try:
        runner.open_log()  # a log that cannot be written is the user's error, before anything flies
    except OffboardError:
        link.close()
        for other in (truth, wind):
            if other is not None:
                other.stop()
        raise
    if live is not None:
        _tap_live(runner, live)
    if truth is not None:
        # The ground truth goes into the flight's log from its own thread (the recorder's write is
        # thread-safe); the log is open by now. With wind, it feeds the felt-wind estimate on the way.
        truth.start(runner.recorder if wind is None else wind.tap(runner.recorder))
    if wind is not None:
        wind.start(runner.recorder)
    try:
        with interrupts_to(runner):
            result = runner.run()
    finally:
        if wind is not None:
            wind.stop()  # back to calm air, whatever happened
        if truth is not None:
            truth.stop()
        if progress is not None:
            progress.end()
    return print_result(_with_link_hint(result, link), json_out, command)


def _with_link_hint(result: FlightResult, link: VehicleLink) -> FlightResult:
    """No vehicle came: what the link's socket saw meanwhile says what probably happened
    (MavlinkLink.silence_hint: e.g. a vehicle that latched another sender)."""
    hint = getattr(link, "silence_hint", None)
    if hint is None or not result.reason.startswith("no PX4 autopilot heartbeat"):
        return result
    extra = str(hint())
    return dataclasses.replace(result, reason=result.reason + extra) if extra else result


def _bound_truth(url: str | None, no_log: bool) -> GroundTruth | None:
    """``--truth URL``: the ground-truth socket, bound before anything flies (it records into the log)."""
    if url is None:
        return None
    if no_log:
        raise OffboardError(f"--truth {url}: the ground truth is recorded into the log; drop --no-log")
    from offboard.transport.truth import GroundTruth

    truth = GroundTruth(url)
    truth.bind()
    return truth


# The link's reader thread runs the control step; fly and demo ask for SCHED_FIFO at this (low) real-time
# priority for it, where permitted (--no-realtime: never).
CONTROL_PRIORITY = 10


def check_speed(speed: float) -> None:
    """``--speed`` (the vehicle's simulation speed factor) in [0.1, 100], or a one-line error."""
    if not 0.1 <= speed <= 100.0:
        raise OffboardError(f"--speed {speed:g}: must be in [0.1, 100]")


def plan_link(
    plan: FlightPlan,
    url: str,
    *,
    realtime: bool,
    sysid: int | None = None,
    signing_key: bytes | None = None,
) -> MavlinkLink:
    """The MAVLink link a plan flies on (its command timeout and re-sends; SCHED_FIFO at CONTROL_PRIORITY for
    the control step where permitted, unless not ``realtime``), bound: a bad URL, an address that cannot be
    bound or a device that cannot be opened raises here, as the user's error."""
    from offboard.transport.mavlink import MavlinkLink

    link = MavlinkLink(
        url,
        command_timeout_s=plan.failsafe.command_timeout_s,
        command_retries=plan.failsafe.command_retries,
        control_priority=CONTROL_PRIORITY if realtime else 0,
        vehicle_sysid=sysid,
        signing_key=signing_key,
    )
    link.bind()
    return link


def _bound_link(
    plan: FlightPlan,
    url: str,
    *,
    speed: float,
    command: str,
    realtime: bool,
    sysid: int | None = None,
    cfg: PositionControllerConfig | None = None,
    signing_key: bytes | None = None,
    disturbance: str | FlownDisturbance = "none",
    json_out: bool = False,
) -> tuple[MavlinkLink, PositionControllerConfig]:
    """What fly and demo check before anything starts (the controller config, --speed, the plan's
    warnings on stderr), then their MAVLink link, bound: a bad URL, an address that cannot be bound or a
    device that cannot be opened raises here, as the user's error. Returns the link and the controller
    config the flight then uses (built once: here, unless the caller built it already and passes ``cfg``)."""
    if cfg is None:
        cfg = controller_config(plan)  # a bad gain is a ConfigError before anything starts
    check_speed(speed)
    link = plan_link(plan, url, realtime=realtime, sysid=sysid, signing_key=signing_key)
    try:
        warn_plan(plan, cfg, command, disturbance, json_out)
    except BaseException:
        link.close()
        raise
    return link, cfg


def fly_session(
    plan: FlightPlan,
    url: str,
    *,
    log: str | None,
    no_log: bool,
    json_out: bool,
    speed: float,
    command: str,
    realtime: bool = True,
    truth: str | None = None,
    signing_key: bytes | None = None,
    live: LiveServer | None = None,
    disturbance: str = "none",
) -> int:
    gt = _bound_truth(truth, no_log)
    try:
        link, cfg = _bound_link(
            plan,
            url,
            speed=speed,
            command=command,
            realtime=realtime,
            signing_key=signing_key,
            disturbance=disturbance,
            json_out=json_out,
        )
    except BaseException:
        if gt is not None:
            gt.stop()
        raise
    return run_flight(
        plan,
        link,
        controller_cfg=cfg,
        log_path=_log_path(plan, log, no_log),
        speed=speed,
        connection=url,
        json_out=json_out,
        command=command,
        truth=gt,
        live=live,
    )


# --- demo: sim_bridge as a child process --------------------------------------------------------------------


# A cold numba cache (the first run after an install) compiles sim_bridge's kernels before it is ready:
# about 6 s here, 25 s seen on a heavily loaded 2-core machine; warm, about 1 s.
SIM_READY_TIMEOUT_S = 60.0


def _disturbance_args(disturbance: str, seed: int) -> list[str]:
    """sim_bridge's arguments for ``--disturbance``: its names (``paper+wind``) as they are, or the wind
    spec PX4 SIH flies too (``wind=N,E+gusts=S+paper=K``, offboard/wind.py) as its --wind and the rest."""
    if "=" not in disturbance:
        return ["--disturbance", disturbance]
    from offboard.wind import parse_wind_spec

    return parse_wind_spec(disturbance, seed).sim_bridge_args()


def sim_command(
    remote_port: int,
    speed: float,
    disturbance: str,
    seed: int,
    truth_port: int | None = None,
    signing_key_file: Path | None = None,
    faults: Sequence[str] = (),
) -> list[str]:
    """sim_bridge on free loopback ports: its API link binds port 0 on 127.0.0.1 and sends to our port
    (PX4 SITL layout: the vehicle speaks first, we learn its address from that). No GCS link; the
    child exits with us even if we are killed (--exit-with-parent). ``truth_port``: its ground-truth link
    (HIL_STATE_QUATERNION, as PX4 SIH's display link) sends there. ``faults``: sim_bridge ``--fault``
    tokens (docs/faults.md), each passed as one ``--fault``, seeded by ``seed``."""
    truth = [] if truth_port is None else ["--truth-port", str(truth_port)]
    if signing_key_file is not None:  # the child signs with the same key (docs/signing.md)
        truth += ["--signing-key", str(signing_key_file)]
    return [
        sys.executable,
        "-m",
        "sim_bridge",
        "--bind",
        "127.0.0.1",
        "--remote-host",
        "127.0.0.1",
        "--api-port",
        "0",
        "--api-remote-port",
        str(remote_port),
        "--no-gcs",
        "--exit-with-parent",
        "--speed",
        f"{speed:g}",
        *_disturbance_args(disturbance, seed),
        "--seed",
        str(seed),
        *truth,
        *(a for f in faults for a in ("--fault", f)),
    ]


class SimChild:
    """``python -m sim_bridge`` as a child process; always stopped (SIGTERM, then SIGKILL) by ``stop()``."""

    READY = "SIM_BRIDGE_READY "

    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.ready: dict[str, Any] | None = None
        self._lines: list[str] = []
        self._ready_evt = threading.Event()
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            self.proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
                text=True,
                bufsize=1,
            )
        except OSError as exc:
            raise OffboardError(
                f"cannot start sim_bridge ({argv[0]} -m sim_bridge): {exc.strerror}"
            ) from None
        self._reader = threading.Thread(target=self._read, name="sim-child-out", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            at = line.find(self.READY)
            if at >= 0:
                try:  # raw_decode: a log line from another thread may follow on the same line
                    ready, _ = json.JSONDecoder().raw_decode(line[at + len(self.READY) :])
                    self.ready = ready if isinstance(ready, dict) else {}
                except ValueError:
                    self.ready = {}
                self._ready_evt.set()
            self._lines.append(line)
            del self._lines[:-50]
        self._ready_evt.set()

    def wait_ready(
        self, timeout_s: float, notice: IO[str] | None = None, notice_after_s: float = 3.0
    ) -> None:
        """Wait for the child's ready line; an OffboardError with its last words if it died first. If it is
        not ready within ``notice_after_s``, say once on ``notice`` why it can take a while."""
        if notice is not None and not self._ready_evt.wait(min(notice_after_s, timeout_s)):
            notice.write(
                "starting sim_bridge: the first run on this machine compiles its kernels (numba), "
                "which takes a few seconds ...\n"
            )
            notice.flush()
        self._ready_evt.wait(timeout_s)
        why = self.failure()
        if why is not None:
            raise OffboardError(why)
        if self.ready is None:
            raise OffboardError(f"sim_bridge did not report ready within {timeout_s:g} s")

    def failure(self) -> str | None:
        """Why the child died, if it did."""
        code = self.proc.poll()
        if code is None:
            return None
        self._reader.join(timeout=1.0)
        lines = [ln for ln in self._lines if ln.strip()]
        last = lines[-1].strip() if lines else "(no output)"
        return f"sim_bridge exited with code {code}: {last}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=3.0)
        self._reader.join(timeout=1.0)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def demo_session(
    plan: FlightPlan,
    *,
    speed: float,
    disturbance: str,
    seed: int,
    log: str | None,
    no_log: bool,
    json_out: bool,
    realtime: bool = True,
    signing_key: bytes | None = None,
    signing_key_file: Path | None = None,
    live: LiveServer | None = None,
    faults: Sequence[str] = (),
) -> int:
    link, cfg = _bound_link(
        plan,
        "udpin://127.0.0.1:0",
        speed=speed,
        command="demo",
        realtime=realtime,
        signing_key=signing_key,
        disturbance=disturbance,
        json_out=json_out,
    )
    port = link.local_port
    # the ground truth (sim_bridge's display link, as PX4 SIH's) goes into the log beside the estimate
    gt = None if no_log else _bound_truth("udpin://127.0.0.1:0", no_log)
    truth_port = None if gt is None else gt.local_port
    child = SimChild(sim_command(port, speed, disturbance, seed, truth_port, signing_key_file, faults))
    with_faults = f", faults {' '.join(faults)}" if faults else ""
    url = f"udpin://127.0.0.1:{port}"
    try:
        try:
            child.wait_ready(SIM_READY_TIMEOUT_S, notice=sys.stderr if sys.stderr.isatty() else None)
        except OffboardError:
            link.close()
            if gt is not None:
                gt.stop()
            raise
        code = run_flight(
            plan,
            link,
            controller_cfg=cfg,
            log_path=_log_path(plan, log, no_log),
            speed=speed,
            connection=f"{url} (sim_bridge child, speed {speed:g}, disturbance {disturbance}{with_faults})",
            json_out=json_out,
            command="demo",
            truth=gt,
            live=live,
        )
        if code != 0:
            why = child.failure()
            if why is not None:
                print(f"offboard demo: {why}", file=sys.stderr)
        return code
    except NoVehicle as exc:
        why = child.failure()
        raise OffboardError(why if why else str(exc)) from None
    finally:
        child.stop()


# --- demo on PX4 SITL (SIH): a real PX4 as a child process ------------------------------------------------


def px4_demo_session(
    plan: FlightPlan,
    px4: str,
    *,
    instance: int | None,
    speed: float,
    log: str | None,
    no_log: bool,
    json_out: bool,
    realtime: bool = True,
    live: LiveServer | None = None,
    disturbance: WindSpec | None = None,
) -> int:
    """``offboard demo --px4 DIR_OR_ARCHIVE``: boot PX4 SITL (SIH) on a free instance (or ``instance``),
    fly the plan on its offboard link with the ground truth from its SIH display link recorded beside
    (unless --no-log), and stop PX4 whatever happens. ``disturbance``: a wind schedule played through
    SIH_WIND_N/E during the flight (offboard/px4wind.py)."""
    from offboard.flight.setup import controller_config
    from offboard.px4sitl import Px4Sitl, find_sitl, free_instance

    cfg = controller_config(plan)  # the plan's and --speed's errors before PX4 boots
    check_speed(speed)
    root = find_sitl(px4)
    inst = free_instance() if instance is None else instance
    with Px4Sitl(root, inst, speed_factor=speed) as sitl:
        if sys.stderr.isatty() and not json_out:
            print(f"PX4 SITL (SIH) instance {inst} ready after {sitl.boot_s:.1f} s", file=sys.stderr)
        gt = _bound_truth(None if no_log else sitl.truth_url, no_log)
        wind = _bound_wind(disturbance, sitl, speed, json_out)
        try:
            link, _ = _bound_link(
                plan,
                sitl.offboard_url,
                speed=speed,
                command="demo",
                realtime=realtime,
                sysid=sitl.sysid,
                cfg=cfg,
                disturbance=_flown_of_wind(disturbance),
                json_out=json_out,
            )
        except BaseException:
            for other in (gt, wind):
                if other is not None:
                    other.stop()
            raise
        code = run_flight(
            plan,
            link,
            controller_cfg=cfg,
            log_path=_log_path(plan, log, no_log),
            speed=speed,
            connection=f"{sitl.offboard_url} (PX4 SITL SIH instance {inst}, speed {speed:g}, {root})",
            json_out=json_out,
            command="demo",
            truth=gt,
            live=live,
            wind=wind,
        )
        if code != 0 and not sitl.running():
            print(f"offboard demo: PX4 exited: {sitl.log_tail()}", file=sys.stderr)
        return code


def _bound_wind(spec: WindSpec | None, sitl: Any, speed: float, json_out: bool) -> WindPlayer | None:
    """The wind player of ``spec`` for PX4 instance ``sitl`` (None in calm air), its socket bound."""
    if spec is None or not spec.active:
        return None
    from offboard.px4wind import player_for
    from offboard.wind import SIH_KDV, SIH_MASS_KG

    if sys.stderr.isatty() and not json_out:
        print(f"wind on PX4 SIH (SIH_WIND_N/E, horizontal only): {spec.describe()}", file=sys.stderr)
    return player_for(
        spec,
        sysid=sitl.sysid,
        gcs_port=sitl.gcs_port,
        mass_kg=SIH_MASS_KG,
        kdv_n_per_mps=SIH_KDV,
        speed=speed,
    )


@contextmanager
def interrupts_to(runner: FlightRunner) -> Iterator[None]:
    """SIGINT and SIGTERM call ``runner.interrupt()`` (first: land; second: stop at once)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        runner.interrupt()

    old_int = signal.signal(signal.SIGINT, handler)
    old_term = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)


# --- the live view (docs/live.md) ------------------------------------------------------------------------


@contextmanager
def live_view(address: str | None, no_log: bool, command: str) -> Iterator[LiveServer | None]:
    """``--live [[HOST:]PORT]``: a Foxglove WebSocket server serving the log's topics, started before
    anything flies (a missing extra or a port in use is the user's error) and stopped in every case."""
    if address is None:
        yield None
        return
    if no_log:
        raise OffboardError(f"--live {address}: the live view serves the log's messages; drop --no-log")
    from offboard.recording.live import LiveServer, parse_live_address

    host, port = parse_live_address(address)
    server = LiveServer(port, host)
    try:
        print(
            f"offboard {command}: live view on {server.url} (Foxglove: Open connection, Foxglove WebSocket)",
            file=sys.stderr,
            flush=True,
        )
        yield server
    finally:
        server.stop()


def _tap_live(runner: FlightRunner, live: LiveServer) -> None:
    """Every message the runner's recorder logs goes to the live view too, from the writer thread."""
    from offboard.recording.recorder import Recorder

    rec = runner.recorder
    if isinstance(rec, Recorder):
        rec.tap = live.publish
