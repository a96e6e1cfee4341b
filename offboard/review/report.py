"""One self-contained HTML report: the review tables, events and every plot inline (base64 PNG)."""

from __future__ import annotations

import base64
import html
import tempfile
from pathlib import Path
from typing import Any

from offboard.errors import LogError
from offboard.recording.reader import FlightLog
from offboard.review.plots import write_plots
from offboard.review.summary import fmt

CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ddd; padding: 3px 8px; } th { background: #f4f4f4; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
.status-finished { color: #2a7a2a; font-weight: bold; } .status-truncated { color: #b22; font-weight: bold; }
.level-warning { color: #a60; } .level-error, .level-fatal { color: #b22; font-weight: bold; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.4em 0; }
"""


def _cell(v: Any) -> str:
    cls = ' class="n"' if isinstance(v, int | float) and not isinstance(v, bool) else ""
    return f"<td{cls}>{html.escape(fmt(v))}</td>"


def html_table(headers: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(_cell(c) for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def img_tag(png: Path, alt: str) -> str:
    data = base64.b64encode(png.read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def review_sections(r: dict[str, Any]) -> list[str]:
    out: list[str] = []
    pe, ve = r["position_error"], r["velocity_error"]
    out.append("<h2>Tracking error</h2>")
    out.append(
        html_table(
            [
                "",
                "rms x",
                "rms y",
                "rms z",
                "p95 x",
                "p95 y",
                "p95 z",
                "max x",
                "max y",
                "max z",
                "rms |e|",
                "max |e|",
            ],
            [
                ["position [m]", *pe["rms"], *pe["p95"], *pe["max"], pe["rms_norm"], pe["max_norm"]],
                ["velocity [m/s]", *ve["rms"], *ve["p95"], *ve["max"], ve["rms_norm"], ve["max_norm"]],
            ],
        )
    )
    env = r["envelope"]
    out.append("<h2>Envelope</h2>")
    out.append(
        html_table(
            ["time inside", "violations", "longest [s]", "longest [samples]", "first at [s]", "min margin"],
            [
                [
                    env["time_inside_fraction"],
                    env["violations"],
                    env["longest_violation_s"],
                    env["longest_violation_samples"],
                    env["first_violation_t_s"],
                    env["min_margin"],
                ]
            ],
        )
    )
    u, c, e = r["usde"], r["critic"], r["effort"]
    out.append("<h2>USDE, critic and effort</h2>")
    out.append(
        html_table(
            ["", "x", "y", "z"],
            [
                ["USDE mean [m/s²]", *u["mean"]],
                ["USDE rms [m/s²]", *u["rms"]],
                ["USDE max |.| [m/s²]", *u["max_abs"]],
                ["setpoint rms [m/s²]", *e["rms_mps2"]],
            ],
        )
    )
    out.append(
        html_table(
            [
                "rms |a| [m/s²]",
                "max |a| [m/s²]",
                "∫|a|² dt",
                "saturated",
                "weights",
                "|W| final",
                "λmin(N) min",
                "ln clips",
            ],
            [
                [
                    e["rms_norm_mps2"],
                    e["max_norm_mps2"],
                    e["integral_sq_m2ps3"],
                    e["saturation_fraction"],
                    c["n_weights"],
                    c["weight_norm_final"],
                    c["lambda_min_N_min"],
                    c["clip_count"],
                ]
            ],
        )
    )
    dt, comp = r["loop_dt_ms"], r["loop_compute_ms"]
    out.append("<h2>Loop timing [ms]</h2>")
    out.append(
        html_table(
            ["", "p50", "p99", "max", "mean"],
            [
                ["dt", dt["p50"], dt["p99"], dt["max"], dt["mean"]],
                ["compute", comp["p50"], comp["p99"], comp["max"], comp["mean"]],
            ],
        )
        + f"<p>missed deadlines: {r['loop_misses']}</p>"
    )
    rows = [[x["t_s"], "armed" if x["armed"] else "disarmed", x["mode"]] for x in r["timeline"]]
    rows += [[x["t_s"], "phase", x["phase"]] for x in r["phases"]]
    rows.sort(key=lambda row: row[0] if row[0] is not None else -1)
    out.append(
        "<h2>Mode, arming and phase timeline</h2>" + html_table(["t [s]", "what", "mode / phase"], rows)
    )
    out.append("<h2>Topics</h2>")
    out.append(
        html_table(
            ["topic", "count", "rate [Hz]", "max gap [s]", "gaps"],
            [[k, v["count"], v["rate_hz"], v["max_gap_s"], v["gaps"]] for k, v in r["topics"].items()],
        )
    )
    loss = r["mavlink_loss"]
    out.append(
        f"<h2>MAVLink loss</h2><p>{loss['received']} received, {loss['lost']} lost (from sequence gaps)</p>"
        + html_table(
            ["msgid", "received", "lost (estimate)", "loss"],
            [[k, v["received"], v["lost_estimate"], v["loss_fraction"]] for k, v in loss["by_msgid"].items()],
        )
    )
    out.append("<h2>Events</h2>" + events_table(r["events"]))
    return out


def events_table(events: list[dict[str, Any]]) -> str:
    rows = "".join(
        f'<tr class="level-{html.escape(str(e["level"]))}"><td class="n">{html.escape(fmt(e["t_s"]))}</td>'
        f"<td>{html.escape(str(e['level']))}</td><td>{html.escape(str(e['text']))}</td></tr>"
        for e in events
    )
    return f"<table><tr><th>t [s]</th><th>level</th><th>text</th></tr>{rows}</table>"


def page(title: str, body: list[str]) -> str:
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def write_report(log: FlightLog, r: dict[str, Any], path: str | Path, pngs: list[Path] | None = None) -> Path:
    """Write the report; ``pngs`` are already-rendered review plots (else they are drawn here)."""
    out = Path(path)
    body = [f"<h1>Flight review: {html.escape(log.path.name)}</h1>"]
    body.append(
        f'<p>status: <span class="status-{html.escape(r["status"])}">{html.escape(r["status"])}</span>'
        + (f" ({html.escape(str(r['truncation']))})" if r.get("truncation") else "")
        + f" · duration {fmt(r['duration_s'])} s · {r['messages']} messages · dropped {fmt(r['dropped'])}</p>"
    )
    if r.get("run"):
        body.append(html_table(["run", "value"], [[k, v] for k, v in r["run"].items()]))
    body.extend(review_sections(r))
    body.append("<h2>Plots</h2>")
    if pngs:
        body.extend(img_tag(png, png.stem) for png in pngs)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            body.extend(img_tag(png, png.stem) for png in write_plots(log, tmp))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(page(f"review {log.path.name}", body), encoding="utf-8")
    except OSError as exc:
        raise LogError(f"{out}: cannot write the report: {exc.strerror or exc}") from None
    return out
