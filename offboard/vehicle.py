"""Vehicle profiles: what ``offboard identify`` measured about a vehicle, as a TOML file in flights/vehicles/.

A plan names one (``[vehicle] profile = "sim_bridge"`` for flights/vehicles/sim_bridge.toml, or a path
relative to the plan); the plan then gets from it what follows for the controller (``plan_overrides``),
unless the plan sets that itself:

- ``[controller.gains] actuator_tau_s``, the controller's first-order model of the applied acceleration
  (docs/controller.md, "The actuator model"): per axis tau + dead time (the first-order lag with the same
  mean delay) plus ``ACTUATOR_MODEL_MARGIN_S``. On PX4 v1.16 SIH a model of tau + dead time (0.19, 0.19,
  0.06 s) tracked best, against ground truth, of the models tried (0, 0.1, 0.2 and the older default 0.25 s
  horizontal; docs/benchmarks.md, "Real PX4"), so the margin is 0.
  ``vehicle_tau_s`` and ``dead_time_s``: the vehicle's own lag and dead time, from which the barrier's gain
  ceiling follows (docs/controller.md, "The gain ceiling").
- ``[limits] hover_thrust`` (MPC_THR_HOVER for the controller's tilt and thrust limits), when identified.
- from an optional hand-written ``[tuning]`` table: ``[controller] k_p_per_s`` / ``k_v_per_s`` and the
  ``[controller.gains]`` secant-gain caps ``barrier_max_gain_p`` / ``barrier_max_gain_v``, the gains found
  for this vehicle by flying it against its ground truth (``note`` says how; docs/benchmarks.md).

File layout (units in the key names; every table required but [hover]):

    [vehicle]   name, description, identified_utc, command, connection, log, method, offboard_version
    [response]  per axis [x, y, z]: tau_s, dead_time_s, gain, drag_per_s, first_order_tau_s, fit_residual_mps,
                excitation_mps2; rate_hz
    [hover]     hover_thrust (0..1)
    [noise]     position_m, velocity_mps (1 sigma per axis, the estimate in hover)
    [tuning]    optional: k_p_per_s, k_v_per_s (per axis, 1/s), barrier_max_gain_p, barrier_max_gain_v (1/s),
                note (how they were found)
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.errors import ConfigError
from offboard.plans import data_dir

VEHICLES_DIR = data_dir("vehicle")
ACTUATOR_MODEL_MARGIN_S = 0.0

Vec3 = tuple[float, float, float]

_INFO_KEYS = (
    "name",
    "description",
    "identified_utc",
    "command",
    "connection",
    "log",
    "method",
    "offboard_version",
)
_RESPONSE_VEC_KEYS = (
    "tau_s",
    "dead_time_s",
    "gain",
    "drag_per_s",
    "first_order_tau_s",
    "fit_residual_mps",
    "excitation_mps2",
)
_TABLES = ("vehicle", "response", "hover", "noise", "tuning")
_TUNING_VEC_KEYS = ("k_p_per_s", "k_v_per_s")
_TUNING_NUM_KEYS = ("barrier_max_gain_p", "barrier_max_gain_v")


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    tau_s: Vec3
    dead_time_s: Vec3
    gain: Vec3
    drag_per_s: Vec3
    first_order_tau_s: Vec3
    fit_residual_mps: Vec3
    excitation_mps2: Vec3
    rate_hz: float
    position_noise_m: Vec3
    velocity_noise_mps: Vec3
    hover_thrust: float | None = None
    tuning: Mapping[str, Any] = field(default_factory=dict)  # [tuning]: gains found on this vehicle
    description: str = ""
    identified_utc: str = ""
    command: str = ""
    connection: str = ""
    log: str = ""
    method: str = ""
    offboard_version: str = ""
    source: Path | None = None

    @property
    def actuator_model_tau_s(self) -> Vec3:
        """The controller's actuator model this profile gives (module docstring)."""
        t = [
            round(a + d + ACTUATOR_MODEL_MARGIN_S, 3)
            for a, d in zip(self.tau_s, self.dead_time_s, strict=True)
        ]
        return (t[0], t[1], t[2])

    def plan_overrides(self) -> dict[str, Any]:
        """``{"actuator_tau_s": ..., "hover_thrust": ..., [tuning] keys ...}``: what a plan naming this
        profile gets (module docstring)."""
        out: dict[str, Any] = {
            "actuator_tau_s": self.actuator_model_tau_s,
            # the vehicle's own lag and dead time: the barrier's gain ceiling follows from them
            # (docs/controller.md, "The gain ceiling")
            "vehicle_tau_s": self.tau_s,
            "dead_time_s": self.dead_time_s,
        }
        if self.hover_thrust is not None:
            out["hover_thrust"] = self.hover_thrust
        out.update({k: v for k, v in self.tuning.items() if k != "note"})
        return out


def resolve_profile(name: str, plan_dir: Path | None = None) -> Path:
    """A profile name (``sim_bridge``: flights/vehicles/sim_bridge.toml) or a path (relative: to the plan)."""
    if "/" not in name and "\\" not in name and not name.endswith(".toml"):
        return VEHICLES_DIR / f"{name}.toml"
    p = Path(name)
    if not p.is_absolute() and plan_dir is not None:
        p = plan_dir / p
    return p


def _fail(path: Path, table: str, key: str | None, message: str) -> ConfigError:
    return ConfigError(f"{path}: [{table}]" + (f" {key}" if key else "") + f": {message}")


def _num(path: Path, table: str, key: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise _fail(path, table, key, f"expected a finite number, got {v!r}")
    return float(v)


def _vec(path: Path, table: str, key: str, v: object) -> Vec3:
    if not isinstance(v, list) or len(v) != 3:
        raise _fail(path, table, key, f"expected an array of 3 numbers [x, y, z], got {v!r}")
    a, b, c = (_num(path, table, key, x) for x in v)
    return (a, b, c)


def _table(
    path: Path, data: Mapping[str, Any], name: str, allowed: tuple[str, ...], required: tuple[str, ...]
) -> dict[str, Any]:
    tbl = data.get(name)
    if tbl is None:
        if required:
            raise _fail(path, name, None, "missing table")
        return {}
    if not isinstance(tbl, dict):
        raise _fail(path, name, None, f"expected a table, got {tbl!r}")
    for key in tbl:
        if key not in allowed:
            raise _fail(path, name, key, f"unknown key (allowed: {', '.join(allowed)})")
    for key in required:
        if key not in tbl:
            raise _fail(path, name, key, "missing required key")
    return tbl


def _read_toml(p: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such vehicle profile") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None


def _info(p: Path, data: Mapping[str, Any]) -> dict[str, Any]:
    """[vehicle]: name and the identification's strings."""
    info = _table(p, data, "vehicle", _INFO_KEYS, ("name",))
    for key, v in info.items():
        if not isinstance(v, str):
            raise _fail(p, "vehicle", key, f"expected a string, got {v!r}")
    return info


def _response(p: Path, data: Mapping[str, Any]) -> tuple[dict[str, Vec3], float]:
    """[response]: the per-axis vectors (lags in [0, 2] s) and rate_hz."""
    keys = (*_RESPONSE_VEC_KEYS, "rate_hz")
    resp = _table(p, data, "response", keys, keys)
    vecs = {k: _vec(p, "response", k, resp[k]) for k in _RESPONSE_VEC_KEYS}
    for key in ("tau_s", "dead_time_s", "first_order_tau_s"):
        if not all(0.0 <= x <= 2.0 for x in vecs[key]):
            raise _fail(p, "response", key, f"must be in [0, 2] s, got {list(vecs[key])}")
    return vecs, _num(p, "response", "rate_hz", resp["rate_hz"])


def _hover(p: Path, data: Mapping[str, Any]) -> float | None:
    """[hover] hover_thrust in [0.05, 0.95], or None."""
    hover = _table(p, data, "hover", ("hover_thrust",), ())
    if "hover_thrust" not in hover:
        return None
    th = _num(p, "hover", "hover_thrust", hover["hover_thrust"])
    if not 0.05 <= th <= 0.95:
        raise _fail(p, "hover", "hover_thrust", f"must be in [0.05, 0.95], got {th}")
    return th


def _tuning(p: Path, data: Mapping[str, Any]) -> dict[str, Any]:
    """[tuning]: gain vectors in (0, 100] 1/s, gains > 0 1/s, a note."""
    tun_tbl = _table(p, data, "tuning", (*_TUNING_VEC_KEYS, *_TUNING_NUM_KEYS, "note"), ())
    tuning: dict[str, Any] = {}
    for key in _TUNING_VEC_KEYS:
        if key in tun_tbl:
            g = _vec(p, "tuning", key, tun_tbl[key])
            if not all(0.0 < x <= 100.0 for x in g):
                raise _fail(p, "tuning", key, f"gains must be in (0, 100] 1/s, got {list(g)}")
            tuning[key] = g
    for key in _TUNING_NUM_KEYS:
        if key in tun_tbl:
            g1 = _num(p, "tuning", key, tun_tbl[key])
            if not g1 > 0.0:
                raise _fail(p, "tuning", key, f"must be > 0 1/s, got {g1}")
            tuning[key] = g1
    if "note" in tun_tbl:
        if not isinstance(tun_tbl["note"], str):
            raise _fail(p, "tuning", "note", f"expected a string, got {tun_tbl['note']!r}")
        tuning["note"] = tun_tbl["note"]
    return tuning


def load_profile(path: str | Path) -> VehicleProfile:
    """Read and validate a vehicle profile; each problem is a one-line ConfigError naming file, table, key."""
    p = Path(path)
    data = _read_toml(p)
    for key in data:
        if key not in _TABLES:
            raise _fail(p, key, None, f"unknown table (allowed: {', '.join(_TABLES)})")
    info = _info(p, data)
    vecs, rate = _response(p, data)
    th = _hover(p, data)
    noise = _table(p, data, "noise", ("position_m", "velocity_mps"), ("position_m", "velocity_mps"))
    tuning = _tuning(p, data)
    return VehicleProfile(
        name=str(info["name"]),
        tau_s=vecs["tau_s"],
        dead_time_s=vecs["dead_time_s"],
        gain=vecs["gain"],
        drag_per_s=vecs["drag_per_s"],
        first_order_tau_s=vecs["first_order_tau_s"],
        fit_residual_mps=vecs["fit_residual_mps"],
        excitation_mps2=vecs["excitation_mps2"],
        rate_hz=rate,
        position_noise_m=_vec(p, "noise", "position_m", noise["position_m"]),
        velocity_noise_mps=_vec(p, "noise", "velocity_mps", noise["velocity_mps"]),
        hover_thrust=th,
        tuning=tuning,
        **{k: str(info.get(k, "")) for k in _INFO_KEYS if k != "name"},
        source=p,
    )


def _s(x: str) -> str:
    return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _v(x: Vec3, nd: int) -> str:
    return "[" + ", ".join(f"{round(c, nd)}" for c in x) + "]"


def profile_toml(prof: VehicleProfile) -> str:
    """The profile as TOML text (``load_profile`` reads it back to the same values, rounded)."""
    lines = [
        f"# Vehicle profile {prof.name!r}: identified by `offboard identify` (offboard/identify.py) on "
        f"{prof.identified_utc}.",
        f"# Command: {prof.command}",
        "# Model per NED axis: the applied acceleration follows the setpoint after dead_time_s with a",
        "# first-order lag tau_s and gain, against a linear drag drag_per_s; velocities as the estimate",
        "# reports them (latency included).",
        "# A plan naming this profile gets [controller.gains] actuator_tau_s = tau_s + dead_time_s + "
        f"{ACTUATOR_MODEL_MARGIN_S} s = {list(prof.actuator_model_tau_s)}",
        "# and [limits] hover_thrust (offboard/vehicle.py).",
        "",
        "[vehicle]",
    ]
    for key in _INFO_KEYS:
        lines.append(f"{key} = {_s(prof.name if key == 'name' else getattr(prof, key))}")
    lines += [
        "",
        "[response]",
        f"tau_s = {_v(prof.tau_s, 4)}",
        f"dead_time_s = {_v(prof.dead_time_s, 4)}",
        f"gain = {_v(prof.gain, 3)}",
        f"drag_per_s = {_v(prof.drag_per_s, 3)}",
        f"first_order_tau_s = {_v(prof.first_order_tau_s, 4)}",
        f"fit_residual_mps = {_v(prof.fit_residual_mps, 5)}",
        f"excitation_mps2 = {_v(prof.excitation_mps2, 3)}",
        f"rate_hz = {round(prof.rate_hz, 2)}",
        "",
    ]
    if prof.hover_thrust is not None:
        lines += ["[hover]", f"hover_thrust = {round(prof.hover_thrust, 4)}", ""]
    lines += [
        "[noise]",
        f"position_m = {_v(prof.position_noise_m, 5)}",
        f"velocity_mps = {_v(prof.velocity_noise_mps, 5)}",
        "",
    ]
    if prof.tuning:
        lines.append("[tuning]")
        for key, val in prof.tuning.items():
            text = _s(val) if isinstance(val, str) else _v(val, 4) if isinstance(val, tuple) else str(val)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)
