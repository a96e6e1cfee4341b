"""`offboard` entry point: argument parsing and thin handlers, nothing else.

Every command has --help, exits 0 on success and non-zero with a one-line reason on failure. Handlers
call into the library; a user mistake (OffboardError) never shows a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from offboard import __version__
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
# Each command is one `_add_<name>` (its parser) and one `_cmd_<name>` (its thin handler).

_COMMANDS: list[Callable[[argparse._SubParsersAction[argparse.ArgumentParser]], None]] = []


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
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(handler=_cmd_paper)


def _cmd_paper(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from offboard import paper

    variants: tuple[str, ...] | None = None
    if args.controllers is not None:
        variants = tuple(v.strip() for v in args.controllers.split(",") if v.strip())
        if not variants:
            raise OffboardError("--controllers: empty list (choose from ppc,paper,wppc,pid)")
        unknown = [v for v in variants if v not in ("ppc", "paper", "wppc", "pid")]
        if unknown:
            raise OffboardError(
                f"--controllers: unknown variant {unknown[0]!r} (choose from ppc,paper,wppc,pid)"
            )
    result, traces = paper.reproduce(args.example, variants)
    if args.plots:
        from offboard.paper_plots import write_plots

        try:
            written = write_plots(traces, Path(args.plots))
        except OSError as exc:
            raise OffboardError(f"--plots {args.plots}: cannot write plots ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps(result))
    else:
        print(paper.format_table(result, paper.NAMES[args.example]))
        if args.plots:
            print("plots: " + ", ".join(str(p) for p in written))
    return 0


_COMMANDS.append(_add_paper)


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
        return handler(args)
    except OffboardError as exc:
        print(f"offboard {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"offboard {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
