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
from offboard.review.summary import fmt, sections

CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ddd; padding: 3px 8px; } th { background: #f4f4f4; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
.status-finished { color: #2a7a2a; font-weight: bold; } .status-truncated { color: #b22; font-weight: bold; }
.status-damaged { color: #b22; font-weight: bold; }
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
    out = []
    for title, headers, rows, note in sections(r):
        notes = "".join(f"<p>{html.escape(line)}</p>" for line in note.splitlines())
        out.append(f"<h2>{html.escape(title)}</h2>" + html_table(headers, rows) + notes)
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
