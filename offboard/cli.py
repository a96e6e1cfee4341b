"""`offboard` entry point: argument parsing and the error boundary, nothing else.

Every command has --help, exits 0 on success and non-zero with a one-line reason on failure. Handlers
call into the library; a user mistake (OffboardError) never shows a traceback.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import logging
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from offboard import __version__
from offboard import cli_commands as commands
from offboard import plans as shipped
from offboard.errors import OffboardError

Handler = Callable[[argparse.Namespace], int]


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="offboard",
        description="Offboard position control for PX4 multicopters: USDE + critic-only ADP under "
        "prescribed-performance envelopes, flown over MAVLink and logged to MCAP.",
    )
    parser.add_argument("--version", action="version", version=f"offboard {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


# --- commands -------------------------------------------------------------------------------------------
# Each command is one `_add_<name>` here (its parser) and one `cmd_<name>` in offboard/cli_commands.py
# (its thin handler).

_COMMANDS: list[Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None]] = []


def _plan(arg: str) -> Path:
    """A PLAN argument: a path, else a shipped plan's name (``offboard plans`` lists them)."""
    return shipped.find("plan", arg)


def _spec(arg: str) -> Path:
    """A SPEC argument: a path, else a shipped campaign spec's name."""
    return shipped.find("campaign", arg)


# --- flight logs: review / compare / export / recover (README "CLI reference") ------------------------------


def _add_review(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "review",
        help="summarise a flight log: status, errors, envelope, timing, topics, events",
        description="Review a flight log (finished or truncated): per-axis tracking error, envelope, "
        "USDE and critic statistics, effort, loop timing, mode timeline, per-topic rates and MAVLink loss.",
    )
    p.add_argument("log", type=Path, help="the .mcap flight log")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write the review plots (PNG) into DIR")
    p.add_argument("--html", type=Path, metavar="FILE", help="write a self-contained HTML report to FILE")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(handler=commands.cmd_review)


_COMMANDS.append(_add_review)


def _add_compare(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "compare",
        help="compare two flight logs: metric deltas, configuration diff, events, overlay plots",
        description="Compare flight logs A and B: metric deltas (B - A), configuration differences and both "
        "event timelines; --plots writes overlay plots.",
    )
    p.add_argument("a", type=Path, metavar="A", help="first .mcap log")
    p.add_argument("b", type=Path, metavar="B", help="second .mcap log")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write overlay plots (PNG) into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(handler=commands.cmd_compare)


_COMMANDS.append(_add_compare)


def _add_export(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export",
        help="export a flight log to CSV, one file per topic (or per MAVLink message)",
        description="Export a flight log to CSV: with --csv one file per topic (/a/b -> a_b.csv), nested "
        "fields flattened (position_ned_m.0, pose.position.x), first column log_time_ns; with --mavlink the "
        "raw frames of /mavlink/in decoded by pymavlink, one file per message type (HEARTBEAT.csv, ...).",
    )
    p.add_argument("log", type=Path, help="the .mcap flight log")
    p.add_argument("--csv", type=Path, metavar="DIR", help="directory for the per-topic CSV files")
    p.add_argument(
        "--mavlink", type=Path, metavar="DIR", help="directory for the decoded MAVLink CSV files, per message"
    )
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all; --csv)")
    p.set_defaults(handler=commands.cmd_export)


_COMMANDS.append(_add_export)


def _add_recover(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "recover",
        help="salvage a truncated flight log into <name>.recovered.mcap",
        description="Salvage a truncated or damaged flight log: every readable message, metadata record and "
        "attachment is re-written to <name>.recovered.mcap beside it. The original is never modified.",
    )
    p.add_argument("log", type=Path, help="the .mcap flight log")
    p.set_defaults(handler=commands.cmd_recover)


_COMMANDS.append(_add_recover)


# --- paper reproduction (docs/method.md) --------------------------------------------------------------------


def _add_paper(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's Example 1 or 2 offline (RK4 at 5 ms, 20 s)",
        description="Reproduce Gao & Liu 2023, Example 1 or 2, with the printed parameters: fixed-step RK4 "
        "at 5 ms for 20 s. Prints a table per controller variant (or one JSON object with --json).",
    )
    p.add_argument("example", choices=["ex1", "ex2"], help="which example")
    p.add_argument(
        "--controllers",
        metavar="LIST",
        default=None,
        help="comma-separated variants among ppc,paper,wppc,pid (default: all that apply; pid: ex2 only)",
    )
    p.add_argument("--plots", metavar="DIR", default=None, help="write PNG plots into DIR")
    p.add_argument(
        "--lower-bound",
        action="store_true",
        help="ex2: also solve for the least common cost any controller can have inside the envelopes "
        "(about a minute; needs scipy: pip install 'offboard[paper]')",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(handler=commands.cmd_paper)


_COMMANDS.append(_add_paper)


# --- check / fly / demo (README) ----------------------------------------------------------------------------


def _add_check(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "check",
        help="validate a flight plan without flying (errors and feasibility warnings)",
        description="Validate a flight plan: every error names the file, table and key; warnings "
        "for envelopes that shrink faster than the loop can follow and for limits beyond PX4's.",
    )
    p.add_argument(
        "plan", metavar="PLAN", type=_plan, help="flight plan (TOML) or a shipped plan's name, e.g. figure8"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--disturbance",
        default="paper",
        metavar="SPEC",
        help="the disturbance the feasibility verdict assumes (default paper: the paper's d_v(t), what "
        "demo flies): none, or paper, wind, gusts joined by '+', each optionally =VALUE: paper=0.5 "
        "(scale), wind=3 or wind=3,1.5 (N[,E] m/s), gusts=0.5 (sigma m/s)",
    )
    p.set_defaults(handler=commands.cmd_check)


def _add_plans(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plans",
        help="list the shipped flight plans, campaign specs and vehicle profiles",
        description="List the plans, campaign specs and vehicle profiles shipped with offboard (package "
        "data): each can be given by name where a PLAN, SPEC or [vehicle] profile is asked for.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=commands.cmd_plans)


def _add_fly_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default flights/logs/<time>_<plan>.mcap)")
    p.add_argument("--no-log", action="store_true", help="do not record a log")
    p.add_argument("--json", action="store_true", help="the last stdout line is the flight summary as JSON")
    p.add_argument(
        "--no-realtime",
        action="store_true",
        help="run the control step at normal priority (default: SCHED_FIFO 10 where permitted)",
    )
    p.add_argument(
        "--live",
        nargs="?",
        const="8765",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the log's topics live to the Foxglove app over WebSocket (default 127.0.0.1:8765; "
        "needs the extra offboard[live]; docs/live.md)",
    )
    _add_signing_key(p)


def _add_signing_key(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="sign our MAVLink 2 messages and check the vehicle's (docs/signing.md): FILE holds 64 hex "
        "digits (the 32-byte key) or one passphrase line (its SHA-256 is the key)",
    )


def _add_fly(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "fly",
        help="fly a flight plan on a PX4(-like) vehicle over MAVLink",
        description="Connect, stream setpoints, OFFBOARD, arm, take off, fly the plan with the "
        "controller, land (AUTO.LAND) and wait for disarm. Ctrl-C lands; a second Ctrl-C stops at once.",
    )
    p.add_argument("plan", metavar="PLAN", type=_plan, help="flight plan (TOML) or a shipped plan's name")
    p.add_argument(
        "--connect",
        metavar="URL",
        default="udpin://0.0.0.0:14540",
        help="udpin://HOST:PORT (default udpin://0.0.0.0:14540), udpout://HOST:PORT, tcp://HOST:PORT, "
        "serial:///dev/ttyX:BAUD, or pymavlink's udpin:HOST:PORT",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="the vehicle's simulation speed factor (PX4_SIM_SPEED_FACTOR, sim-bridge --speed): "
        "wall-clock waits are scaled to vehicle time (default 1, a real vehicle)",
    )
    p.add_argument(
        "--truth",
        metavar="URL",
        default=None,
        help="also record the simulator's ground truth into the log: PX4 SITL (SIH) display link, "
        "udpin://HOST:19410+N (e.g. udpin://127.0.0.1:19410 for instance 0)",
    )
    p.add_argument(
        "--disturbance",
        default="none",
        metavar="SPEC",
        help="what the feasibility verdict printed before take-off assumes of the air (default none; "
        "the SPEC of offboard check --disturbance); it changes nothing in the flight",
    )
    _add_fly_common(p)
    p.set_defaults(handler=commands.cmd_fly)


def _add_demo(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="fly a plan on the built-in sim_bridge quadrotor over real UDP MAVLink",
        description="Start sim_bridge as a child process on free loopback ports, fly the plan "
        "(default flights/figure8.toml with the paper's disturbance), stop the simulator, print "
        "the flight summary and the log path.",
    )
    p.add_argument(
        "plan", metavar="PLAN", nargs="?", type=_plan, default=None, help="flight plan (default: figure8)"
    )
    p.add_argument("--speed", type=float, default=1.0, help="simulation speed factor (default 1 = real time)")
    p.add_argument(
        "--disturbance",
        default=None,
        help="sim_bridge disturbance: none, wind, gusts, paper, or a combination like paper+wind "
        "(default paper), or '+'-joined parts wind=N,E (m/s, blowing FROM north/east, as PX4's "
        "SIH_WIND_N/E), gusts[=SIGMA], paper[=SCALE]. With --px4 (default none) only the latter: the "
        "wind PX4 SIH flies (the paper's d_v as wind; horizontal only)",
    )
    p.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    p.add_argument(
        "--px4",
        metavar="DIR_OR_ARCHIVE",
        default=None,
        help="fly a real PX4 SITL (SIH) instead of sim_bridge: its directory or .tar.zst archive "
        "(started and stopped by the command; the ground truth is recorded beside)",
    )
    p.add_argument(
        "--px4-instance",
        type=int,
        metavar="N",
        default=None,
        help="PX4 SITL instance number 0..9 (default: the first free one)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND=VALUE",
        help="a sim_bridge fault (repeatable; docs/faults.md), passed to its --fault and seeded by --seed: "
        "e.g. loss=0.05, latency=40, outage=10:2@up, mode=20:POSCTL (not with --px4)",
    )
    _add_fly_common(p)
    p.set_defaults(handler=commands.cmd_demo)


_COMMANDS += [_add_check, _add_plans, _add_fly, _add_demo]


# --- know the vehicle: identify (docs/architecture.md) ------------------------------------------------------


def _add_identify(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "identify",
        help="identify the vehicle's acceleration response (lag, dead time), hover thrust and noise",
        description="Take off, fly acceleration steps per axis in hover on top of the controller (a bounded "
        "manoeuvre inside a 1 m box), land, and fit per axis a first-order lag with dead time to the "
        "response, the hover thrust and the estimate's noise; --out writes a vehicle profile that plans "
        "name with [vehicle] profile. --from-log refits the log of an earlier identification flight. A "
        "fit with too little excitation or too large a residual is refused.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--connect", metavar="URL", help="fly on this vehicle (URL forms as for fly)")
    src.add_argument("--from-log", type=Path, metavar="LOG", help="refit an identification flight's log")
    p.add_argument(
        "--out", type=Path, metavar="PATH", help="write the profile (e.g. flights/vehicles/NAME.toml)"
    )
    p.add_argument("--name", help="the profile's name (default: the --out file's stem)")
    p.add_argument("--description", default="", help="the profile's description (what vehicle this is)")
    p.add_argument(
        "--plan", type=_plan, metavar="PLAN", help="hover plan to fly (default: the shipped identify)"
    )
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default flights/logs/<time>_identify.mcap)")
    p.add_argument(
        "--speed", type=float, default=1.0, help="the vehicle's simulation speed factor (default 1)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object with the fit")
    p.add_argument(
        "--no-realtime",
        action="store_true",
        help="run the control step at normal priority (default: SCHED_FIFO 10 where permitted)",
    )
    _add_signing_key(p)
    p.set_defaults(handler=commands.cmd_identify)


_COMMANDS.append(_add_identify)


# --- many flights: campaign (docs/campaigns.md) -----------------------------------------------------------


def _add_campaign(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "campaign",
        help="Monte Carlo comparison of controller variants under sampled conditions",
        description="Fly a campaign spec (flights/campaigns/*.toml): every variant on the same sampled "
        "conditions per run (paired design), on the in-process sim_bridge or PX4 SITL (SIH), on local "
        "processes or a Dask cluster. Rows are appended to --out as runs finish: an interrupted campaign "
        "resumes, a finished one is not flown again. Prints a table per variant (or --json).",
    )
    p.add_argument(
        "spec", metavar="SPEC", type=_spec, help="campaign spec (TOML) or a shipped spec's name, e.g. px4_sih"
    )
    p.add_argument("--runs", type=int, default=None, help="runs per plan and variant (default: the spec's)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument(
        "--vehicle", choices=("sim", "px4"), default=None, help="sim_bridge in process (default) or PX4 SITL"
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        default=None,
        help="run on Dask: 'local' (a LocalCluster of --workers processes) or a scheduler tcp://HOST:PORT",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="results directory (default flights/logs/campaigns/<name>_<vehicle>)",
    )
    p.add_argument(
        "--logs",
        choices=("worst", "all", "none"),
        default="worst",
        help="MCAP logs to keep (default worst: one per variant)",
    )
    p.add_argument(
        "--px4",
        metavar="DIR_OR_ARCHIVE",
        default=None,
        help="PX4 SITL build or archive for --vehicle px4 (default $OFFBOARD_PX4_SITL)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(handler=commands.cmd_campaign)


_COMMANDS.append(_add_campaign)


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        code = handler(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below, not at interpreter exit
        return code
    except OffboardError as exc:
        print(f"offboard {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"offboard {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `offboard review LOG | head`: the reader went away; no traceback, and none at exit either.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    finally:
        if argv is None:  # the program itself (a test calling main() keeps its own Ctrl-C)
            _late_ctrl_c_exits_130()


def _late_ctrl_c_exits_130() -> None:
    """The command is done: a Ctrl-C from now to the process's end only makes the exit status 130. Raised
    as KeyboardInterrupt during interpreter exit it would print "Exception ignored ..." and be lost."""
    late: list[int] = []

    def count(signum: int, frame: object) -> None:
        late.append(signum)

    def exit_130() -> None:  # registered last, so run first of the exit hooks
        if late:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(OSError, ValueError):
                    stream.flush()
            os._exit(130)

    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, count)
        atexit.register(exit_130)


if __name__ == "__main__":
    raise SystemExit(main())
