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
