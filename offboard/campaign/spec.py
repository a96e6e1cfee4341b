"""Campaign specs (``flights/campaigns/*.toml``): what to fly, how often, under which sampled conditions.

Pure parsing: ``parse_spec(data, path)`` turns the TOML's dict into a frozen :class:`CampaignSpec`; every
mistake is one ConfigError naming the file, the table and the key. ``load_spec`` reads the file first.
The format is docs/campaigns.md ("Spec files"); the sampled conditions are sampling.py.

A distribution is written as a number (always that value) or a one-key inline table:
``{uniform = [lo, hi]}``, ``{normal = [mean, sigma]}`` (optionally ``clip = [lo, hi]``) or
``{choice = [a, b, ...]}``.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.errors import ConfigError
from offboard.plans import data_dir

VARIANT_NAMES = ("ppc", "paper", "wppc", "pid", "px4")
VEHICLES = ("sim", "px4")


@dataclass(frozen=True)
class Dist:
    """One sampled quantity: ``kind`` is constant, uniform, normal or choice."""

    kind: str
    args: tuple[float, ...]
    clip: tuple[float, float] | None = None


ZERO = Dist("constant", (0.0,))
ONE = Dist("constant", (1.0,))

# table -> key -> (default, (lowest, highest) every value it can take must lie in, meaning)
CONDITION_KEYS: dict[str, dict[str, tuple[Dist, tuple[float, float], str]]] = {
    "disturbance": {
        "paper_scale": (ZERO, (0.0, 10.0), "multiplier on the paper's d_v(t); 0 = off"),
        "wind_speed_mps": (ZERO, (0.0, 30.0), "constant horizontal wind, direction uniform"),
        "gust_sigma_mps": (ZERO, (0.0, 10.0), "gust standard deviation (horizontal; vertical half)"),
    },
    "sensor": {
        "position_noise_m": (Dist("constant", (0.01,)), (0.0, 1.0), "estimate noise, 1 sigma"),
        "velocity_noise_mps": (Dist("constant", (0.02,)), (0.0, 2.0), "estimate noise, 1 sigma"),
    },
    "airframe": {
        "mass_scale": (ONE, (0.2, 5.0), "true mass (and inertia) / nominal"),
        "drag_scale": (ONE, (0.0, 10.0), "true body drag / nominal"),
        "motor_tau_scale": (ONE, (0.1, 10.0), "true motor time constants / nominal"),
        "hover_thrust_scale": (ONE, (0.5, 1.5), "autopilot's hover thrust (MPC_THR_HOVER) / true"),
    },
    "initial": {
        "offset_m": (ZERO, (0.0, 1000.0), "horizontal start position, direction uniform"),
        "yaw_deg": (ZERO, (-360.0, 360.0), "start heading"),
    },
    "link": {
        "loop_delay_s": (ZERO, (0.0, 1.0), "added delay of every setpoint on its way to the vehicle"),
    },
}


# [link.faults] keys that take a number or a distribution (sampled per run) -> the range of their values;
# every link fault kind (these and outage) also takes sim_bridge's VALUE text or a list of them
# (docs/faults.md: "0.05@up", "10:2", ["6:8@up", "20:1"]), flown as given.
LINK_FAULT_SAMPLED: dict[str, tuple[float, float]] = {
    "loss": (0.0, 1.0),
    "duplicate": (0.0, 1.0),
    "reorder": (0.0, 1.0),
    "corrupt": (0.0, 1.0),
    "latency": (0.0, 10000.0),  # ms
    "jitter": (0.0, 10000.0),  # ms
}
LINK_FAULT_KEYS = (*LINK_FAULT_SAMPLED, "outage")


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    description: str
    path: Path
    plans: tuple[Path, ...]
    variants: tuple[str, ...]
    runs: int
    seed: int
    vehicle: str  # the default of --vehicle
    profiles: Mapping[str, str]  # vehicle kind -> vehicle profile name or path (applied to every plan)
    airframe: str  # sim_bridge airframe the scales apply to
    px4_speed: float  # PX4 SITL speed factor (--vehicle px4)
    conditions: Mapping[str, Mapping[str, Dist]] = field(default_factory=dict)
    # [link.faults]: kind -> Dist (sampled per run) or VALUE texts (docs/campaigns.md "Link faults")
    link_faults: Mapping[str, Dist | tuple[str, ...]] = field(default_factory=dict)
    digest: str = ""  # of the spec file's bytes: a results directory belongs to one spec

    def dist(self, table: str, key: str) -> Dist:
        return self.conditions[table][key]


def _fail(path: Path, table: str, key: str | None, message: str) -> ConfigError:
    where = f"[{table}]" + (f" {key}" if key else "")
    return ConfigError(f"{path}: {where}: {message}")


def _num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _inside(path: Path, table: str, key: str, x: float, bounds: tuple[float, float]) -> None:
    lo, hi = bounds
    if not lo <= x <= hi:
        raise _fail(path, table, key, f"{x:g} is outside [{lo:g}, {hi:g}]")


def _dist_parts(
    path: Path, table: str, key: str, v: object
) -> tuple[str, tuple[float, ...], tuple[float, float] | None]:
    """(kind, args, clip) of a distribution table, its shape checked (not yet its bounds)."""
    if not isinstance(v, dict):
        raise _fail(
            path,
            table,
            key,
            "expected a number or {uniform = [lo, hi]}, {normal = [mean, sigma]}, {choice = [..]}",
        )
    kinds = [k for k in v if k in ("uniform", "normal", "choice")]
    extra = [k for k in v if k not in ("uniform", "normal", "choice", "clip")]
    if len(kinds) != 1 or extra:
        raise _fail(path, table, key, f"expected one of uniform, normal, choice (and clip); got {sorted(v)}")
    kind = kinds[0]
    args = v[kind]
    if not isinstance(args, list) or not args or not all(_num(a) for a in args):
        raise _fail(path, table, key, f"{kind}: expected a list of finite numbers")
    clip: tuple[float, float] | None = None
    if "clip" in v:
        c = v["clip"]
        if kind != "normal" or not (isinstance(c, list) and len(c) == 2 and all(_num(a) for a in c)):
            raise _fail(path, table, key, "clip: only with normal, as [lo, hi]")
        clip = (float(c[0]), float(c[1]))
        if clip[0] > clip[1]:
            raise _fail(path, table, key, f"clip: lo {clip[0]:g} > hi {clip[1]:g}")
    return kind, tuple(float(a) for a in args), clip


def _dist_support(
    path: Path,
    table: str,
    key: str,
    dist: tuple[str, tuple[float, ...], tuple[float, float] | None],
    bounds: tuple[float, float],
) -> tuple[float, ...]:
    """The values that must lie inside the bounds: a uniform's ends, a normal's clip (or its mean when
    sigma = 0), every choice; the kind's own argument checks first."""
    kind, fargs, clip = dist
    if kind == "uniform":
        if len(fargs) != 2 or fargs[0] > fargs[1]:
            raise _fail(path, table, key, "uniform: expected [lo, hi] with lo <= hi")
        return fargs
    if kind == "normal":
        if len(fargs) != 2 or fargs[1] < 0.0:
            raise _fail(path, table, key, "normal: expected [mean, sigma] with sigma >= 0")
        if clip is not None:
            return clip
        if fargs[1] > 0.0:
            lo, hi = bounds
            raise _fail(path, table, key, f"normal: needs clip = [lo, hi] inside [{lo:g}, {hi:g}]")
        return fargs[:1]
    return fargs


def parse_dist(path: Path, table: str, key: str, v: object, bounds: tuple[float, float]) -> Dist:
    if _num(v):
        _inside(path, table, key, float(v), bounds)  # type: ignore[arg-type]
        return Dist("constant", (float(v),))  # type: ignore[arg-type]
    dist = _dist_parts(path, table, key, v)
    for x in _dist_support(path, table, key, dist, bounds):
        _inside(path, table, key, x, bounds)
    return Dist(*dist)


def parse_link_faults(path: Path, table: Mapping[str, Any]) -> dict[str, Dist | tuple[str, ...]]:
    """``[link.faults]``: each key a link fault kind; a number or distribution (sampled kinds), or
    sim_bridge's VALUE text or a list of texts (their syntax is sim_bridge's: flight.py ``link_fault_spec``
    checks it before anything flies; this module stays free of sim_bridge)."""
    out: dict[str, Dist | tuple[str, ...]] = {}
    for k, v in table.items():
        if k not in LINK_FAULT_KEYS:
            raise _fail(path, "link.faults", k, f"unknown link fault (allowed: {', '.join(LINK_FAULT_KEYS)})")
        texts = [v] if isinstance(v, str) else v if isinstance(v, list) and v else None
        if texts is not None and all(isinstance(t, str) and t.strip() for t in texts):
            out[k] = tuple(t.strip() for t in texts)
        elif k in LINK_FAULT_SAMPLED:
            out[k] = parse_dist(path, "link.faults", k, v, LINK_FAULT_SAMPLED[k])
        else:
            raise _fail(path, "link.faults", k, 'expected "START:DURATION[@up|@down]" or a list of them')
    return out


_CAMPAIGN_KEYS = {
    "name",
    "description",
    "plans",
    "variants",
    "runs",
    "seed",
    "vehicle",
    "profiles",
    "airframe",
    "px4_speed",
}
_TOP = ("campaign", *CONDITION_KEYS)


def _plan_path(path: Path, name: str) -> Path:
    """A plan by path relative to the spec, else by name in flights/ (``figure8`` or ``figure8.toml``)."""
    flights = data_dir("plan")
    file = name if name.endswith(".toml") else name + ".toml"
    for cand in (path.parent / file, flights / file, Path(file)):
        if cand.is_file():
            return cand.resolve()
    raise _fail(path, "campaign", "plans", f"no plan {name!r} (looked beside the spec and in {flights})")


Getter = Callable[[str, "type | tuple[type, ...]", Any], Any]


def _campaign_table(data: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """The [campaign] table, after the check that every table and campaign key is a known one."""
    for t in data:
        if t not in _TOP:
            raise _fail(path, t, None, f"unknown table (allowed: {', '.join(_TOP)})")
    camp = data.get("campaign")
    if not isinstance(camp, dict):
        raise _fail(path, "campaign", None, "missing table (it needs at least plans and variants)")
    for k in camp:
        if k not in _CAMPAIGN_KEYS:
            raise _fail(path, "campaign", k, f"unknown key (allowed: {', '.join(sorted(_CAMPAIGN_KEYS))})")
    return camp


def _getter(camp: Mapping[str, Any], path: Path) -> Getter:
    """get(key, type, default): a [campaign] value of that type (a bool is not a number)."""

    def get(key: str, typ: type | tuple[type, ...], default: Any) -> Any:
        v = camp.get(key, default)
        if not isinstance(v, typ) or (isinstance(v, bool) and typ is not bool):
            raise _fail(path, "campaign", key, f"expected {getattr(typ, '__name__', typ)}, got {v!r}")
        return v

    return get


def _names(get: Getter, camp: Mapping[str, Any], path: Path, key: str, message: str) -> list[str]:
    """A non-empty list of strings under [campaign] ``key``."""
    raw = get(key, list, None) if key in camp else None
    if not raw or not all(isinstance(p, str) for p in raw):
        raise _fail(path, "campaign", key, message)
    return list(raw)


def _variants(get: Getter, camp: Mapping[str, Any], path: Path) -> list[str]:
    variants = _names(
        get, camp, path, "variants", f"expected a non-empty list among {', '.join(VARIANT_NAMES)}"
    )
    for v in variants:
        if v not in VARIANT_NAMES:
            raise _fail(
                path, "campaign", "variants", f"unknown variant {v!r} (allowed: {', '.join(VARIANT_NAMES)})"
            )
    if len(set(variants)) != len(variants):
        raise _fail(path, "campaign", "variants", "a variant is listed twice")
    return variants


def _settings(get: Getter, path: Path) -> dict[str, Any]:
    """runs, seed, vehicle, profiles, airframe, px4_speed of [campaign], each checked."""
    runs = get("runs", int, 10)
    if not 1 <= runs <= 1_000_000:
        raise _fail(path, "campaign", "runs", f"must be in [1, 1000000], got {runs}")
    seed = get("seed", int, 0)
    if not 0 <= seed < 2**32:
        raise _fail(path, "campaign", "seed", f"must be in [0, 2^32), got {seed}")
    vehicle = get("vehicle", str, "sim")
    if vehicle not in VEHICLES:
        raise _fail(path, "campaign", "vehicle", f"must be sim or px4, got {vehicle!r}")
    profiles = get("profiles", dict, {})
    for k, v in profiles.items():
        if k not in VEHICLES or not isinstance(v, str):
            raise _fail(path, "campaign", "profiles", f"expected {{sim = NAME, px4 = NAME}}, got {k} = {v!r}")
    airframe = get("airframe", str, "quad_x_2kg")
    px4_speed = get("px4_speed", (int, float), 1.0)
    if not 0.1 <= float(px4_speed) <= 10.0:
        raise _fail(path, "campaign", "px4_speed", f"must be in [0.1, 10], got {px4_speed}")
    return {
        "runs": runs,
        "seed": seed,
        "vehicle": vehicle,
        "profiles": dict(profiles),
        "airframe": airframe,
        "px4_speed": float(px4_speed),
    }


def _conditions(
    data: Mapping[str, Any], path: Path
) -> tuple[dict[str, dict[str, Dist]], dict[str, Dist | tuple[str, ...]]]:
    """Every condition table (defaults filled in), and [link.faults]."""
    conditions: dict[str, dict[str, Dist]] = {}
    faults: dict[str, Dist | tuple[str, ...]] = {}
    for table, keys in CONDITION_KEYS.items():
        tbl = data.get(table, {})
        if not isinstance(tbl, dict):
            raise _fail(path, table, None, "expected a table")
        conditions[table] = {}
        for k, v in tbl.items():
            if table == "link" and k == "faults":
                if not isinstance(v, dict):
                    raise _fail(path, table, k, "expected a table of fault settings")
                faults = parse_link_faults(path, v)
                continue
            if k not in keys:
                allowed = ", ".join([*keys, *(["faults"] if table == "link" else [])])
                raise _fail(path, table, k, f"unknown key (allowed: {allowed})")
            conditions[table][k] = parse_dist(path, table, k, v, keys[k][1])
        for k, (default, _b, _m) in keys.items():
            conditions[table].setdefault(k, default)
    return conditions, faults


def parse_spec(data: Mapping[str, Any], path: Path, digest: str = "") -> CampaignSpec:
    camp = _campaign_table(data, path)
    get = _getter(camp, path)
    name = get("name", str, path.stem)
    description = get("description", str, "")
    plans_raw = _names(get, camp, path, "plans", "expected a non-empty list of plan names or paths")
    variants = _variants(get, camp, path)
    settings = _settings(get, path)
    conditions, faults = _conditions(data, path)
    return CampaignSpec(
        name=name,
        description=description,
        path=path,
        plans=tuple(_plan_path(path, p) for p in plans_raw),
        variants=tuple(variants),
        conditions=conditions,
        link_faults=faults,
        digest=digest,
        **settings,
    )


def load_spec(path: str | Path) -> CampaignSpec:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the campaign spec ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not UTF-8 text") from None
    except ValueError as exc:
        raise ConfigError(f"{p}: invalid TOML: {str(exc).splitlines()[0]}") from None
    return parse_spec(data, p, hashlib.sha256(raw).hexdigest()[:16])
