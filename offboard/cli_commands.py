"""The `offboard` command handlers: thin functions from parsed arguments to the library, one per command.

`offboard/cli.py` builds the parsers and binds each command to its `cmd_<name>` here; a handler returns the
exit code and raises OffboardError for a user mistake, which cli.main turns into one line.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError


def cmd_review(args: argparse.Namespace) -> int:
    from offboard.review.progress import TerminalProgress
    from offboard.review.summary import load, render_text, review

    with TerminalProgress(args.log) as progress:
        log = load(args.log, plots=bool(args.plots or args.html), progress=progress)
    result = review(log)
    pngs = []
    if args.plots:
        from offboard.review.plots import write_plots

        pngs = write_plots(log, args.plots)
    outputs = [str(p) for p in pngs]
    if args.html:
        from offboard.review.report import write_report

        outputs.append(str(write_report(log, result, args.html, pngs)))
    return _print_result(args, result, outputs, render_text)


def _print_result(
    args: argparse.Namespace, result: dict[str, Any], outputs: list[str], render: Callable[[Any], str]
) -> int:
    """Review-style output: one JSON object (--json), or the text tables and the files written."""
    from offboard.review.summary import to_json

    if args.json:
        if outputs:
            result["outputs"] = outputs
        print(to_json(result))
    else:
        print(render(result))
        for path in outputs:
            print(f"wrote {path}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from offboard.review.compare import compare, render_text, write_overlays
    from offboard.review.progress import TerminalProgress
    from offboard.review.summary import load, review

    with TerminalProgress(args.a) as progress:
        a = load(args.a, plots=bool(args.plots), progress=progress)
    with TerminalProgress(args.b) as progress:
        b = load(args.b, plots=bool(args.plots), progress=progress)
    result = compare(a, review(a), b, review(b))
    outputs = [str(p) for p in write_overlays(a, b, args.plots)] if args.plots else []
    return _print_result(args, result, outputs, render_text)


def cmd_export(args: argparse.Namespace) -> int:
    from offboard.review.export import export_csv
    from offboard.review.progress import TerminalProgress

    if args.csv is None and args.mavlink is None:
        raise OffboardError("export: say where to: --csv DIR, --mavlink DIR, or both")
    paths = []
    with TerminalProgress(args.log) as progress:
        if args.csv is not None:
            paths += export_csv(
                args.log, args.csv, args.topics, progress=progress, warn=lambda w: print(w, file=sys.stderr)
            )
    if args.mavlink is not None:
        from offboard.review.mavlink_frames import export_mavlink

        with TerminalProgress(args.log) as progress:
            paths += export_mavlink(
                args.log, args.mavlink, progress=progress, warn=lambda w: print(w, file=sys.stderr)
            )
    for path in paths:
        print(path)
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from offboard.recording.salvage import salvage
    from offboard.review.progress import TerminalProgress

    with TerminalProgress(args.log) as progress:
        r = salvage(args.log, progress=progress)
    state = "was finished" if r.was_finished else f"was {r.status}: {r.error}"
    print(
        f"{r.output}: {r.messages} messages on {r.channels} channels, {r.metadata} metadata records, "
        f"{r.attachments} attachments recovered ({r.source} {state})"
    )
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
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
    if args.lower_bound and args.example != "ex2":
        raise OffboardError("--lower-bound: only for ex2 (Example 2's envelopes)")
    if args.lower_bound:
        paper.require_scipy_minimize()  # before the reproduction: a missing scipy is said at once
    result, traces = paper.reproduce(args.example, variants)
    bound = paper.ex2_common_cost_lower_bound() if args.lower_bound else None
    if args.plots:
        from offboard.paper_plots import write_plots

        try:
            written = write_plots(traces, Path(args.plots))
        except OSError as exc:
            raise OffboardError(f"--plots {args.plots}: cannot write plots ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps(result if bound is None else {**result, "common_cost_lower_bound": bound}))
    else:
        print(paper.format_table(result, paper.NAMES[args.example]))
        if bound is not None:
            total = sum(bound[a] for a in ("x", "y", "z"))
            print(
                f"lower bound on J_common inside the envelopes: {total:.1f} "
                f"(x {bound['x']:.1f}, y {bound['y']:.1f}, z {bound['z']:.1f})"
            )
        if args.plots:
            print("plots: " + ", ".join(str(p) for p in written))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    import json

    from offboard.config import load_plan
    from offboard.flight.check import check_plan

    plan = load_plan(args.plan)
    report = check_plan(plan, disturbance=args.disturbance)
    verdict = report.verdict
    if args.json:
        print(json.dumps({"plan": str(args.plan), "ok": True, "warnings": report.warnings, **report.info}))
        return 0
    for w in report.warnings:
        print(f"warning: {w}")
    i = report.info
    print(
        f"{args.plan}: ok ({plan.trajectory.kind}, {plan.controller.variant} at {i['rate_hz']:g} Hz, "
        f"{i['track_duration_s']:.1f} s, peak {i['peak_speed_xy_mps']:.2f} m/s, "
        f"{i['peak_accel_mps2']:.2f} m/s^2; "
        f"{len(report.warnings)} warning(s))"
    )
    if verdict is not None:
        print(f"{verdict.summary()}, vehicle {i['vehicle']}")
    return 0


def cmd_plans(args: argparse.Namespace) -> int:
    import json

    from offboard import plans

    found = plans.listing()
    if args.json:
        out = {kind: {"dir": str(plans.data_dir(kind)), "names": names} for kind, names in found.items()}
        print(json.dumps(out))
        return 0
    for kind, names in found.items():
        print(f"{kind}s ({plans.data_dir(kind)}): {', '.join(names) or '-'}")
    return 0


def _signing_key(args: argparse.Namespace) -> bytes | None:
    """The key from --signing-key FILE (a one-line error naming the file), or None."""
    if args.signing_key is None:
        return None
    from offboard.transport.signing import load_key

    return load_key(args.signing_key)


def cmd_fly(args: argparse.Namespace) -> int:
    from offboard.config import load_plan
    from offboard.flight.session import fly_session, live_view

    plan = load_plan(args.plan)
    with live_view(args.live, args.no_log, "fly") as live:
        return fly_session(
            plan,
            args.connect,
            log=args.log,
            no_log=args.no_log,
            json_out=args.json,
            speed=args.speed,
            command="fly",
            realtime=not args.no_realtime,
            truth=args.truth,
            signing_key=_signing_key(args),
            live=live,
            disturbance=args.disturbance,
        )


def _demo_faults(tokens: Sequence[str]) -> list[str]:
    """``--fault`` tokens, checked here by sim_bridge's own parser (one line naming the bad one)."""
    from sim_bridge.faults import FaultSpecError, parse_faults

    for t in tokens:
        try:
            parse_faults([t])
        except FaultSpecError as exc:
            raise OffboardError(f"--fault {t}: {exc}") from None
    return list(tokens)


def _px4_disturbance(text: str, seed: int) -> Any:
    """``--disturbance`` with ``--px4``: the wind PX4 SIH flies (offboard/wind.py), one line if bad."""
    from offboard.wind import parse_wind_spec

    try:
        return parse_wind_spec(text, seed)
    except ValueError as exc:
        raise OffboardError(f"--disturbance {text}: {exc}") from None


def cmd_demo(args: argparse.Namespace) -> int:
    from offboard.config import load_plan
    from offboard.flight.session import default_demo_plan, demo_session, live_view, px4_demo_session

    plan = load_plan(args.plan if args.plan else default_demo_plan())
    key = _signing_key(args)
    if args.px4 is not None and key is not None:
        raise OffboardError("--signing-key: not with --px4 (the PX4 SITL build here, 1.16, does not sign)")
    faults = _demo_faults(args.fault)
    if args.px4 is not None and faults:
        raise OffboardError(f"--fault {faults[0]}: not with --px4 (faults are sim_bridge's; drop --px4)")
    if args.px4 is not None:
        wind = _px4_disturbance(args.disturbance or "none", args.seed)
        with live_view(args.live, args.no_log, "demo") as live:
            return px4_demo_session(
                plan,
                args.px4,
                instance=args.px4_instance,
                speed=args.speed,
                log=args.log,
                no_log=args.no_log,
                json_out=args.json,
                realtime=not args.no_realtime,
                live=live,
                disturbance=wind,
            )
    if args.px4_instance is not None:
        raise OffboardError("--px4-instance: only with --px4")
    if args.disturbance is not None and "=" in args.disturbance:
        _px4_disturbance(args.disturbance, args.seed)  # the wind spec PX4 flies: checked here, one line
    with live_view(args.live, args.no_log, "demo") as live:
        return demo_session(
            plan,
            speed=args.speed,
            disturbance=args.disturbance or "paper",
            seed=args.seed,
            log=args.log,
            no_log=args.no_log,
            json_out=args.json,
            realtime=not args.no_realtime,
            signing_key=key,
            signing_key_file=None if key is None else Path(args.signing_key).resolve(),
            live=live,
            faults=faults,
        )


def cmd_identify(args: argparse.Namespace) -> int:
    from offboard.flight.identify_flight import fit_and_report, identify_session

    given = [
        f"{flag} {value}"
        for flag, value in (
            ("--connect", args.connect),
            ("--from-log", args.from_log),
            ("--plan", args.plan),
            ("--speed", args.speed if args.speed != 1.0 else None),
            ("--out", args.out),
        )
        if value is not None
    ]
    command = " ".join(["offboard identify", *given])  # recorded in the profile's header
    if args.from_log is not None:
        return fit_and_report(
            args.from_log,
            out=args.out,
            name=args.name,
            command=command,
            connection=f"(refit of {args.from_log})",
            json_out=args.json,
            description=args.description,
        )
    return identify_session(
        args.connect,
        plan_path=args.plan,
        out=args.out,
        name=args.name,
        log=args.log,
        speed=args.speed,
        json_out=args.json,
        command=command,
        description=args.description,
        realtime=not args.no_realtime,
        signing_key=_signing_key(args),
    )


def cmd_campaign(args: argparse.Namespace) -> int:
    from offboard.campaign.session import campaign_session

    return campaign_session(
        args.spec,
        runs=args.runs,
        workers=args.workers,
        vehicle=args.vehicle,
        dask=args.dask,
        out=args.out,
        logs=args.logs,
        json_out=args.json,
        px4=args.px4,
    )
