"""The paired design: one set of sampled conditions per run index, flown by every variant and plan.

Pure. Each quantity has its own random stream, seeded by (campaign seed, run index, the quantity's name),
so a run's conditions depend only on those three: the same for every variant (the differences between
variants are the controllers'), the same whether the campaign is flown on one core or a cluster, in any
order, resumed or not, and adding a quantity to a spec leaves the others' values unchanged.
docs/campaigns.md ("The paired design").
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping

import numpy as np

from offboard.campaign.spec import CONDITION_KEYS, CampaignSpec, Dist

# conditions that are not in the spec's tables but are drawn for every run
DERIVED = ("wind_dir_rad", "offset_dir_rad", "sim_seed")


def _rng(seed: int, run: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, run, zlib.crc32(name.encode())])


def draw(dist: Dist, rng: np.random.Generator) -> float:
    a = dist.args
    if dist.kind == "constant":
        return a[0]
    if dist.kind == "uniform":
        return float(rng.uniform(a[0], a[1])) if a[1] > a[0] else a[0]
    if dist.kind == "normal":
        x = float(rng.normal(a[0], a[1])) if a[1] > 0.0 else a[0]
        if dist.clip is not None:
            x = min(max(x, dist.clip[0]), dist.clip[1])
        return x
    if dist.kind == "choice":
        return a[int(rng.integers(len(a)))]
    raise ValueError(f"unknown distribution kind {dist.kind!r}")


def sample_conditions(spec: CampaignSpec, run: int) -> dict[str, float]:
    """The conditions of run ``run`` (0-based) as ``table.key -> value`` plus the DERIVED draws."""
    out: dict[str, float] = {}
    for table, keys in CONDITION_KEYS.items():
        for key in keys:
            name = f"{table}.{key}"
            dist = spec.dist(table, key)
            # a constant draws nothing: no stream to seed (the costly part, about 20 us each)
            out[name] = dist.args[0] if dist.kind == "constant" else draw(dist, _rng(spec.seed, run, name))
    out["wind_dir_rad"] = float(_rng(spec.seed, run, "wind_dir_rad").uniform(-math.pi, math.pi))
    out["offset_dir_rad"] = float(_rng(spec.seed, run, "offset_dir_rad").uniform(-math.pi, math.pi))
    out["sim_seed"] = float(_rng(spec.seed, run, "sim_seed").integers(0, 2**31 - 1))
    for key, value in spec.link_faults.items():  # the sampled link faults, each with its own stream
        if isinstance(value, Dist):
            name = f"link.faults.{key}"
            out[name] = draw(value, _rng(spec.seed, run, name))
    return out


def fault_tokens(link_faults: Mapping[str, Dist | tuple[str, ...]], c: Mapping[str, float]) -> list[str]:
    """sim_bridge ``--fault`` tokens of one run: the sampled kinds at this run's values (from
    ``sample_conditions``), the others as written."""
    tokens: list[str] = []
    for key, value in link_faults.items():
        if isinstance(value, Dist):
            tokens.append(f"{key}={c[f'link.faults.{key}']!r}")
        else:
            tokens += [f"{key}={text}" for text in value]
    return tokens


def wind_ned_mps(c: Mapping[str, float]) -> tuple[float, float, float]:
    s, d = c["disturbance.wind_speed_mps"], c["wind_dir_rad"]
    return (s * math.cos(d), s * math.sin(d), 0.0)


def start_ned_m(c: Mapping[str, float]) -> tuple[float, float, float]:
    r, d = c["initial.offset_m"], c["offset_dir_rad"]
    return (r * math.cos(d), r * math.sin(d), 0.0)


def disturbance_names(c: Mapping[str, float]) -> tuple[str, ...]:
    """sim_bridge's disturbance combination for these conditions ("none" when all are off)."""
    names = [
        n
        for n, on in (
            ("paper", c["disturbance.paper_scale"] > 0.0),
            ("wind", c["disturbance.wind_speed_mps"] > 0.0),
            ("gusts", c["disturbance.gust_sigma_mps"] > 0.0),
        )
        if on
    ]
    return tuple(names) or ("none",)
