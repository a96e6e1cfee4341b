"""`sim-bridge` entry point: a software quadrotor that MAVLink clients cannot tell from PX4 SITL."""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING

from sim_bridge import __version__
from sim_bridge.faults import FAULT_KINDS, FaultSpec, FaultSpecError, parse_faults
from sim_bridge.params import AIRFRAMES, SPEC_BY_NAME, HomeConfig
from sim_bridge.wind import DISTURBANCES, parse_disturbance

if TYPE_CHECKING:
    from sim_bridge.server import SimServer
    from sim_bridge.simulation import Simulation

# sim_bridge.simulation and .server are imported in main() after the options are parsed: they load the
# compiled kernels (numba: ~1 s from its cache, several seconds to compile into a cold one), which --help
# and a bad option do not need.


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port {value} outside 0..65535")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0.0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _nonneg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value >= 0.0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _vec3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E,D numbers, got {text!r}") from None
    if len(values) != 3 or not all(abs(v) < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected three finite numbers N,E,D, got {text!r}")
    return values[0], values[1], values[2]


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and abs(alt) < 1e5):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return lat, lon, alt


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name = name.strip().upper()
    if name not in SPEC_BY_NAME:
        raise argparse.ArgumentTypeError(
            f"unknown PX4 parameter {name!r} (this stand-in uses: {', '.join(sorted(SPEC_BY_NAME))})"
        )
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"parameter {name}: not a number: {value!r}") from None


def _disturbance(text: str) -> tuple[str, ...]:
    try:
        return parse_disturbance(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fault(text: str) -> str:
    try:
        parse_faults([text])
    except FaultSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-bridge",
        description="A software quadrotor (6-DOF plant + PX4 1.16 stand-in autopilot) on MAVLink/UDP, "
        "laid out like PX4 SITL: point MAVSDK at udpin://0.0.0.0:14540, QGroundControl at UDP 14550, "
        "pymavlink at udpin:0.0.0.0:14540.",
    )
    p.add_argument("--version", action="version", version=f"sim-bridge {__version__}")
    net = p.add_argument_group("ports and addresses (0 = pick a free port; the chosen one is printed)")
    net.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="HOST",
        help="local address to bind (default 127.0.0.1, loopback only; another address without "
        "--signing-key prints a warning: anyone who reaches it can command the vehicle)",
    )
    net.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="MAVLink 2 signing key (docs/signing.md): FILE holds 64 hex digits (the 32-byte key) or one "
        "passphrase line (its SHA-256 is the key). Sets MAV_SIGN_CFG=2 unless --param sets it: "
        "outgoing messages signed, unsigned or badly signed input ignored",
    )
    net.add_argument(
        "--remote-host",
        default="127.0.0.1",
        metavar="HOST",
        help="where to send before a peer is latched (default 127.0.0.1)",
    )
    net.add_argument(
        "--api-port",
        type=_port,
        default=14580,
        metavar="PORT",
        help="API/offboard link local port (PX4: 14580)",
    )
    net.add_argument(
        "--api-remote-port",
        type=_port,
        default=14540,
        metavar="PORT",
        help="API link initial destination port (PX4: 14540; MAVSDK/pymavlink listen here)",
    )
    net.add_argument(
        "--gcs-port", type=_port, default=18570, metavar="PORT", help="GCS link local port (PX4: 18570)"
    )
    net.add_argument(
        "--gcs-remote-port",
        type=_port,
        default=14550,
        metavar="PORT",
        help="GCS link initial destination port (PX4: 14550; QGroundControl listens here)",
    )
    net.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    net.add_argument(
        "--truth-port",
        type=_port,
        default=None,
        metavar="PORT",
        help="open the ground-truth link, off by default: HIL_STATE_QUATERNION (true attitude, rates, "
        "position, velocity, acceleration) at 25 Hz plus a 1 Hz HEARTBEAT sent to --remote-host:PORT, "
        "like PX4 SIH's display link (PX4 binds 19450+i and sends to 19410+i: --truth-port 19410 "
        "--truth-bind-port 19450 for instance 0)",
    )
    net.add_argument(
        "--truth-bind-port",
        type=_port,
        default=0,
        metavar="PORT",
        help="local port of the ground-truth link (default 0 = any free port)",
    )
    net.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started this one exits (for vehicles started by "
        "`offboard demo` and tests, so a killed parent never leaves a vehicle running)",
    )
    net.add_argument(
        "--sysid",
        type=int,
        default=1,
        choices=range(1, 251),
        metavar="ID",
        help="MAVLink system id (PX4 MAV_SYS_ID, default 1)",
    )
    sim = p.add_argument_group("simulation")
    sim.add_argument(
        "--speed",
        type=_positive,
        default=1.0,
        metavar="X",
        help="simulated seconds per wall-clock second (default 1); like PX4_SIM_SPEED_FACTOR "
        "it also scales COM_OF_LOSS_T",
    )
    sim.add_argument(
        "--airframe",
        choices=sorted(AIRFRAMES),
        default="quad_x_2kg",
        help="airframe (default quad_x_2kg: 2 kg, x500 geometry, hover thrust 0.5; sihsim_quadx: "
        "PX4 SIH's 1 kg quadrotor with its strong linear drag)",
    )
    sim.add_argument(
        "--physics-hz",
        type=_positive,
        default=1000.0,
        metavar="HZ",
        help="physics rate, >= 500 (default 1000)",
    )
    sim.add_argument(
        "--home",
        type=_home,
        default=None,
        metavar="LAT,LON,ALT",
        help="home position in degrees and metres AMSL (default PX4 SITL's 47.397742,8.545594,488)",
    )
    sim.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a PX4 parameter at boot (repeatable), e.g. COM_OBL_RC_ACT=4",
    )
    env = p.add_argument_group("disturbances and sensors")
    env.add_argument(
        "--disturbance",
        type=_disturbance,
        default=(),
        metavar="KIND",
        help="none (the default), or one or a '+'-combination (like wind+gusts) of: "
        + "; ".join(f"{name} = {kind.help}" for name, kind in DISTURBANCES.items()),
    )
    env.add_argument(
        "--wind",
        type=_vec3,
        default=(0.0, 0.0, 0.0),
        metavar="N,E,D",
        help="constant wind in m/s, NED (implies --disturbance wind)",
    )
    env.add_argument(
        "--gust-sigma",
        type=_nonneg,
        default=1.0,
        metavar="MPS",
        help="horizontal gust standard deviation in m/s (with gusts; default 1.0)",
    )
    env.add_argument(
        "--paper-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="multiplier on the paper's d_v(t) (with paper; default 1)",
    )
    env.add_argument(
        "--position-noise",
        type=_nonneg,
        default=None,
        metavar="M",
        help="estimator position noise, 1 sigma in m (default 0.01; sihsim_quadx 0.0015, EKF2's)",
    )
    env.add_argument(
        "--velocity-noise",
        type=_nonneg,
        default=None,
        metavar="MPS",
        help="estimator velocity noise, 1 sigma in m/s (default 0.02; sihsim_quadx 0.006, EKF2's)",
    )
    env.add_argument(
        "--estimator-delay",
        type=_nonneg,
        default=0.01,
        metavar="S",
        help="estimator output delay in s (default 0.01)",
    )
    env.add_argument(
        "--no-noise",
        action="store_true",
        help="no estimator noise, no delay, no boot offset or wander (by default the estimate has PX4 "
        "SIH's: z offset at boot -0.4..+0.5 m, slow wander of position and velocity, seeded by --seed; "
        "with --airframe sihsim_quadx EKF2's horizontal errors on SIH too)",
    )
    env.add_argument(
        "--seed", type=int, default=0, help="random seed for noise, gusts and faults (default 0)"
    )
    flt = p.add_argument_group(
        "faults (docs/faults.md; times in simulated seconds from the first arming, seeded by --seed)"
    )
    flt.add_argument(
        "--fault",
        type=_fault,
        action="append",
        default=[],
        metavar="KIND=VALUE",
        help="inject a fault (repeatable, composable; comma-separated KIND=VALUE pairs too; the link "
        "faults loss..outage act both ways unless VALUE ends in @up (to the vehicle) or @down): "
        + "; ".join(f"{k}={syntax}: {text}" for k, (syntax, text) in FAULT_KINDS.items()),
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    return p


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _watch_parent_during_startup(parent_pid: int, started: threading.Event) -> None:
    """--exit-with-parent while start-up (a cold kernel compile) runs: exit at once if the parent dies."""
    while not started.wait(0.5):
        if os.getppid() != parent_pid:
            logging.getLogger("sim_bridge").warning(
                "parent process %d exited during start-up: stopping", parent_pid
            )
            os._exit(0)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C before the handlers are installed (e.g. during a cold compile)
        print("sim-bridge: interrupted during start-up", file=sys.stderr)
        return 130


class _StartupError(Exception):
    """A start-up failure: its text is printed to stderr as it is, and the exit code is 2."""


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not verbose:  # pymavlink logs every failed signature check at INFO ("sig mismatch")
        logging.getLogger("pymavlink").setLevel(logging.WARNING)


def _read_key(args: argparse.Namespace) -> bytes | None:
    if args.signing_key is None:
        return None
    from sim_bridge.signing import read_key_file

    try:
        return read_key_file(args.signing_key)
    except ValueError as exc:
        raise _StartupError(f"sim-bridge: {exc}") from None


def _disturbances(args: argparse.Namespace) -> tuple[str, ...]:
    """--disturbance, with wind added when --wind gives one."""
    disturbance = tuple(args.disturbance)
    if any(abs(c) > 0.0 for c in args.wind) and "wind" not in disturbance:
        disturbance = (*disturbance, "wind")
    return disturbance


def _simulation(args: argparse.Namespace, key: bytes | None, faults: FaultSpec) -> Simulation:
    from sim_bridge.estimator import EstimateErrorConfig, estimate_error_for, white_noise_for
    from sim_bridge.simulation import SimConfig, Simulation

    params = {**dict(args.param), "MAV_SYS_ID": args.sysid}
    if key is not None:
        params.setdefault("MAV_SIGN_CFG", 2.0)  # a key given at start is meant to be required
    home = (
        HomeConfig()
        if args.home is None
        else HomeConfig(lat_deg=args.home[0], lon_deg=args.home[1], alt_amsl_m=args.home[2])
    )
    white_noise = white_noise_for(args.airframe)
    try:
        cfg = SimConfig(
            faults=faults,
            airframe=args.airframe,
            disturbance=_disturbances(args),
            wind_ned_mps=args.wind,
            gust_sigma_mps=args.gust_sigma,
            paper_scale=args.paper_scale,
            position_noise_m=0.0 if args.no_noise else _or(args.position_noise, white_noise[0]),
            velocity_noise_mps=0.0 if args.no_noise else _or(args.velocity_noise, white_noise[1]),
            estimator_delay_s=0.0 if args.no_noise else args.estimator_delay,
            estimate_error=EstimateErrorConfig() if args.no_noise else estimate_error_for(args.airframe),
            seed=args.seed,
            physics_hz=args.physics_hz,
            home=home,
            params=params,
            speed_factor=args.speed,
        )
        return Simulation(cfg)
    except ValueError as exc:
        raise _StartupError(f"sim-bridge: {exc}") from None


def _server(args: argparse.Namespace, sim: Simulation, key: bytes | None, faults: FaultSpec) -> SimServer:
    from sim_bridge.server import ServerConfig, SimServer

    return SimServer(
        sim,
        ServerConfig(
            bind_host=args.bind,
            remote_host=args.remote_host,
            api_port=args.api_port,
            api_remote_port=args.api_remote_port,
            gcs_port=None if args.no_gcs else args.gcs_port,
            gcs_remote_port=args.gcs_remote_port,
            truth_port=args.truth_port,
            truth_bind_port=args.truth_bind_port,
            speed=args.speed,
            sysid=args.sysid,
            signing_key=key,
            faults=faults,
            fault_seed=args.seed,
        ),
    )


def _print_banner(args: argparse.Namespace, sim: Simulation, server: SimServer, faults: FaultSpec) -> None:
    """The start-up lines, the last one SIM_BRIDGE_READY and the links as JSON (what SimChild waits for)."""
    info = server.describe()
    if not server.signing.enforcing and not _is_loopback(args.bind):
        print(
            f"sim-bridge: warning: listening on {args.bind} without signing: anyone who can reach this "
            "address can arm, fly or disarm the vehicle (give --signing-key, or --bind 127.0.0.1)",
            file=sys.stderr,
        )
    print(
        f"sim-bridge {__version__}: {sim.airframe.name}, "
        f"speed x{args.speed:g}, disturbance {'+'.join(_disturbances(args)) or 'none'}, seed {args.seed}"
    )
    print(
        f"  API link: listening on {info['api_listen']}, sending to {info['api_remote']} "
        f"(MAVSDK: udpin://0.0.0.0:{args.api_remote_port})"
    )
    if "gcs_port" in info:
        print(
            f"  GCS link: listening on {info['gcs_listen']}, sending to {info['gcs_remote']} "
            f"(QGroundControl: UDP {args.gcs_remote_port})"
        )
    if faults:
        print(f"  faults: {faults.describe()} (from the first arming, seed {args.seed})")
    if "truth_port" in info:
        print(f"  truth link: listening on {info['truth_listen']}, sending to {info['truth_remote']}")
    print("SIM_BRIDGE_READY " + json.dumps(info, sort_keys=True), flush=True)


def _serve(server: SimServer, stop: threading.Event, parent_pid: int | None) -> None:
    """Until a signal sets ``stop`` (or, with a parent to watch, that parent exits); then stop the server."""
    try:
        while not stop.wait(0.5):
            if parent_pid is not None and os.getppid() != parent_pid:
                logging.getLogger("sim_bridge").warning("parent process %d exited: stopping", parent_pid)
                break
    finally:
        server.stop()


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose)
    parent_pid = os.getppid()
    started = threading.Event()
    if args.exit_with_parent:
        threading.Thread(
            target=_watch_parent_during_startup,
            args=(parent_pid, started),
            daemon=True,
            name="sim-bridge-parent-watch",
        ).start()
    try:
        key = _read_key(args)
        faults = parse_faults(args.fault)
        sim = _simulation(args, key, faults)
        server = _server(args, sim, key, faults)
    except _StartupError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    stop = threading.Event()

    def _on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        server.start()
    except OSError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    _print_banner(args, sim, server, faults)
    started.set()
    _serve(server, stop, parent_pid if args.exit_with_parent else None)
    print(f"sim-bridge: stopped; {server.signing.summary()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
