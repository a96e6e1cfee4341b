"""`offboard` entry point: argument parsing and thin handlers, nothing else.

Every command has --help, exits 0 on success and non-zero with a one-line reason on failure. Handlers
call into the library; a user mistake (OffboardError) never shows a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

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


# --- flight logs: review / compare / export / recover (issue 5) -----------------------------------------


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
    p.set_defaults(handler=_cmd_review)


def _cmd_review(args: argparse.Namespace) -> int:
    from offboard.review.summary import load, render_text, review, to_json

    log = load(args.log, plots=bool(args.plots or args.html))
    result = review(log)
    pngs = []
    if args.plots:
        from offboard.review.plots import write_plots

        pngs = write_plots(log, args.plots)
    outputs = [str(p) for p in pngs]
    if args.html:
        from offboard.review.report import write_report

        outputs.append(str(write_report(log, result, args.html, pngs)))
    if args.json:
        if outputs:
            result["outputs"] = outputs
        print(to_json(result))
    else:
        print(render_text(result))
        for path in outputs:
            print(f"wrote {path}")
    return 0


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
    p.set_defaults(handler=_cmd_compare)


def _cmd_compare(args: argparse.Namespace) -> int:
    from offboard.review.compare import compare, render_text, write_overlays
    from offboard.review.summary import load, review, to_json

    a, b = load(args.a, plots=bool(args.plots)), load(args.b, plots=bool(args.plots))
    result = compare(a, review(a), b, review(b))
    outputs = [str(p) for p in write_overlays(a, b, args.plots)] if args.plots else []
    if args.json:
        if outputs:
            result["outputs"] = outputs
        print(to_json(result))
    else:
        print(render_text(result))
        for path in outputs:
            print(f"wrote {path}")
    return 0


_COMMANDS.append(_add_compare)


def _add_export(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export",
        help="export a flight log to CSV, one file per topic",
        description="Export a flight log to CSV: one file per topic (/a/b -> a_b.csv), nested fields "
        "flattened (position_ned_m.0, pose.position.x), first column log_time_ns.",
    )
    p.add_argument("log", type=Path, help="the .mcap flight log")
    p.add_argument("--csv", type=Path, metavar="DIR", required=True, help="directory for the CSV files")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")
    p.set_defaults(handler=_cmd_export)


def _cmd_export(args: argparse.Namespace) -> int:
    from offboard.review.export import export_csv

    for path in export_csv(args.log, args.csv, args.topics):
        print(path)
    return 0


_COMMANDS.append(_add_export)


def _add_recover(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "recover",
        help="salvage a truncated flight log into <name>.recovered.mcap",
        description="Salvage a truncated or damaged flight log: every readable message, metadata record and "
        "attachment is re-written to <name>.recovered.mcap beside it. The original is never modified.",
    )
    p.add_argument("log", type=Path, help="the .mcap flight log")
    p.set_defaults(handler=_cmd_recover)


def _cmd_recover(args: argparse.Namespace) -> int:
    from offboard.recording.salvage import salvage

    r = salvage(args.log)
    state = "was finished" if r.was_finished else f"was truncated: {r.error}"
    print(
        f"{r.output}: {r.messages} messages on {r.channels} channels, {r.metadata} metadata records, "
        f"{r.attachments} attachments recovered ({r.source} {state})"
    )
    return 0


_COMMANDS.append(_add_recover)


# --- paper reproduction (issue 2) ---------------------------------------------------------------------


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
