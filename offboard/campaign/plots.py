"""Box plots of a campaign's per-run metrics, one PNG per metric, a box per variant (boundary: files)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

METRICS = (
    ("rms_position_m", "RMS position error [m]"),
    ("J_common", "J_common"),
    ("violations", "envelope violations [steps]"),
)


def write_box_plots(
    rows: Sequence[Mapping[str, Any]], variants: Sequence[str], out: Path, title: str
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for key, label in METRICS:
        data, names = [], []
        for v in variants:
            xs = [
                float(r[key])
                for r in rows
                if r["variant"] == v
                and isinstance(r.get(key), int | float)
                and not isinstance(r.get(key), bool)
                and math.isfinite(float(r[key]))
            ]
            if xs:
                data.append(xs)
                names.append(f"{v}\n(n={len(xs)})")
        if not data:
            continue
        fig, ax = plt.subplots(figsize=(1.6 * len(data) + 2.0, 4.0))
        ax.boxplot(data, tick_labels=names, whis=(5, 95), showfliers=True)
        lo = min(min(d) for d in data)
        hi = max(max(d) for d in data)
        if lo > 0.0 and hi / lo > 30.0:  # one variant far off the others: keep the others readable
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.set_title(f"{title}: {label} (whiskers p5-p95)")
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = out / f"box_{key}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written
