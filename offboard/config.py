"""Flight plans: frozen dataclasses validated in ``__post_init__``, loaded from TOML (stdlib ``tomllib``).

A plan file has these tables (every key optional unless marked; units in the key name or noted here):

``[plan]``        name (str, default: the file stem), description (str),
                  takeoff_height_m (> 0), takeoff_duration_s (min-jerk climb time, > 0),
                  duration_s (tracking time; default: the trajectory's own duration, required for hover),
                  settle_s (hover at the takeoff point before the trajectory starts, >= 0),
                  land ("auto": AUTO.LAND via MAV_CMD_NAV_LAND, then wait for disarm).
``[trajectory]``  kind (required): "hover" | "waypoints" | "circle" | "figure8" | "paper_example2";
                  positions are NED metres relative to the point reached after takeoff
                  (the vehicle's start position ``takeoff_height_m`` up). Per kind (each kind, its keys,
                  their defaults and checks are registered in offboard.trajectory's PLAN_KINDS):
                  hover: position_ned_m;  waypoints: points_ned_m (list of [x,y,z]), speed_mps or segment_s;
                  circle: center_ned_m, radius_m, period_s, laps, ramp_s (min-jerk speed-up and
                  slow-down time, default 3 s); figure8: center_ned_m, size_x_m, size_y_m, period_s, laps,
                  ramp_s;
                  paper_example2: scale (dimensionless factor on eq. (58)'s p_d, default 1), time_scale
                  (> 1 slows the reference down; default 1).
``[controller]``  variant: "ppc" (default) | "paper" | "wppc" | "pid"; rate_hz (LOCAL_POSITION_NED rate and
                  so the control rate, 1..250, default 50); k_p_per_s, k_v_per_s (3-vectors or scalars:
                  position and velocity feedback gains, 1/s); usde_k_s (USDE filter constant, s);
                  ``[controller.gains]``: further gains passed by name to the core controller's config.
``[envelope.<ch>]`` for ch in px py pz (metres) and vx vy vz (m/s): l_low, l_up (dimensionless),
                  th0, thinf (the channel's unit), a_per_s (decay rate, 1/s): bounds
                  ``-l_low*th(t) < e < l_up*th(t)``, ``th(t) = (th0-thinf) exp(-a t) + thinf`` eq. (3)-(5)
``[limits]``      tilt_max_deg (PX4 MPC_TILTMAX_AIR), hover_thrust (MPC_THR_HOVER), thr_min (MPC_THR_MIN),
                  thr_max (MPC_THR_MAX), acc_decouple (bool, MPC_ACC_DECOUPLE), max_speed_xy_mps,
                  max_speed_up_mps, max_speed_down_mps (plan sanity limits, checked by ``offboard check``).
``[failsafe]``    stale_telemetry_s (default 0.5), connect_timeout_s (default 10), position_timeout_s
                  (default 15), command_timeout_s (per try, default 0.5), command_retries (default 3),
                  on_breach: "continue" (count, default) | "land" | "hold",
                  land_timeout_s (from the land command to disarm, default 60); link loss in the air
                  (docs/safety.md): link_loss_timeout_s (from the last valid position, default 5),
                  resume_on_link (default true), link_loss_action: "hold" | "land" (default) | "return".
``[takeoff]``     the take-off (docs/takeoff.md): ground_hold_s (on the ground after arming before the climb,
                  while PX4's take-off ramp keeps the tilt at MPC_TILTMAX_LND; default 6, 0 climbs at once);
                  usde_k_s (the USDE constant of the climb and settle, default 0.08 s; the controller's
                  own from the trajectory's start);
                  ``[takeoff.envelope.<ch>]``: the envelope flown from the climb's start to the trajectory's,
                  the keys of ``[envelope.<ch>]``; a channel not given is constant, 0.3 m (px py pz) and
                  0.8 m/s (vx vy vz) either side.
``[vehicle]``     profile: a vehicle profile by name ("sim_bridge": flights/vehicles/sim_bridge.toml) or path
                  (relative to the plan); the plan then takes the controller's actuator model and the hover
                  thrust from it where it does not set them itself (offboard/vehicle.py).

An unknown, mistyped or out-of-range key is a ConfigError naming the file, the table and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from offboard.control.controller import VARIANTS
from offboard.control.envelope import Envelope
from offboard.errors import ConfigError
from offboard.plan_reader import FieldError, TableReader, Vec3, oneline, read_plan_bytes, type_name
from offboard.trajectory import PLAN_KEYS, PLAN_KINDS

CHANNELS = ("px", "py", "pz", "vx", "vy", "vz")
MAX_RATE_HZ = 250.0

# PX4 1.14-1.16 parameter defaults and ranges (docs/px4.md §5, §6).
PX4_TILTMAX_AIR_DEG = 45.0
PX4_TILTMAX_RANGE_DEG = (20.0, 89.0)
PX4_THR_HOVER_RANGE = (0.1, 0.8)
PX4_XY_VEL_MAX_MPS = 12.0
PX4_Z_VEL_MAX_UP_MPS = 3.0
PX4_Z_VEL_MAX_DN_MPS = 1.5
PX4_COM_OF_LOSS_T_S = 1.0
G_MPS2 = 9.80665


def _req(cond: bool, key: str, message: str) -> None:
    if not cond:
        raise FieldError(key, message)


def _finite(x: float) -> bool:
    return math.isfinite(x)


@dataclass(frozen=True)
class PlanSection:
    name: str = "plan"
    description: str = ""
    takeoff_height_m: float = 2.0
    takeoff_duration_s: float = 4.0
    duration_s: float | None = None
    settle_s: float = 1.0
    land: str = "auto"

    def __post_init__(self) -> None:
        _req(bool(self.name.strip()), "name", "must not be empty")
        _req(
            _finite(self.takeoff_height_m) and 0.3 <= self.takeoff_height_m <= 100.0,
            "takeoff_height_m",
            f"must be in [0.3, 100] m, got {self.takeoff_height_m}",
        )
        _req(
            _finite(self.takeoff_duration_s) and 0.5 <= self.takeoff_duration_s <= 120.0,
            "takeoff_duration_s",
            f"must be in [0.5, 120] s, got {self.takeoff_duration_s}",
        )
        if self.duration_s is not None:
            _req(
                _finite(self.duration_s) and 0.0 < self.duration_s <= 3600.0,
                "duration_s",
                f"must be in (0, 3600] s, got {self.duration_s}",
            )
        _req(
            _finite(self.settle_s) and 0.0 <= self.settle_s <= 60.0,
            "settle_s",
            f"must be in [0, 60] s, got {self.settle_s}",
        )
        _req(self.land in ("auto",), "land", f'must be "auto", got {self.land!r}')


@dataclass(frozen=True)
class TrajectorySection:
    """``kind`` and ``values``: every registered trajectory key (offboard.trajectory's PLAN_KEYS), the
    plan's value or the key's default, each checked by its key and all by the kind."""

    kind: str
    values: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _req(
            self.kind in PLAN_KINDS,
            "kind",
            f"must be one of {', '.join(PLAN_KINDS)}; got {self.kind!r}",
        )
        for key in self.values:
            _req(key in PLAN_KEYS, key, f"unknown key (allowed: {', '.join(sorted(PLAN_KEYS))})")
        values = {name: self.values.get(name, k.default) for name, k in PLAN_KEYS.items()}
        object.__setattr__(self, "values", values)
        for name, k in PLAN_KEYS.items():
            msg = k.check(values[name])
            if msg is not None:
                raise FieldError(name, msg)
        bad = PLAN_KINDS[self.kind].check(values)
        if bad is not None:
            raise FieldError(*bad)


@dataclass(frozen=True)
class ControllerSection:
    variant: str = "ppc"
    rate_hz: float = 50.0
    k_p_per_s: Vec3 | None = None
    k_v_per_s: Vec3 | None = None
    usde_k_s: float | None = None
    gains: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _req(
            self.variant in VARIANTS, "variant", f"must be one of {', '.join(VARIANTS)}; got {self.variant!r}"
        )
        _req(
            _finite(self.rate_hz) and 1.0 <= self.rate_hz <= MAX_RATE_HZ,
            "rate_hz",
            f"must be in [1, {MAX_RATE_HZ:g}] Hz, got {self.rate_hz}",
        )
        for key in ("k_p_per_s", "k_v_per_s"):
            v = getattr(self, key)
            if v is not None:
                _req(all(_finite(c) and 0.0 < c <= 100.0 for c in v), key, "gains must be in (0, 100] 1/s")
        if self.usde_k_s is not None:
            _req(
                _finite(self.usde_k_s) and 1e-4 <= self.usde_k_s <= 10.0,
                "usde_k_s",
                f"must be in [1e-4, 10] s, got {self.usde_k_s}",
            )


@dataclass(frozen=True)
class EnvelopeSection:
    channels: Mapping[str, Envelope] = field(default_factory=dict)  # missing -> controller default


@dataclass(frozen=True)
class LimitsSection:
    tilt_max_deg: float = PX4_TILTMAX_AIR_DEG
    hover_thrust: float = 0.5
    thr_min: float = 0.12
    thr_max: float = 1.0
    acc_decouple: bool = True
    max_speed_xy_mps: float = PX4_XY_VEL_MAX_MPS
    max_speed_up_mps: float = PX4_Z_VEL_MAX_UP_MPS
    max_speed_down_mps: float = PX4_Z_VEL_MAX_DN_MPS

    def __post_init__(self) -> None:
        _req(
            _finite(self.tilt_max_deg) and 1.0 <= self.tilt_max_deg <= 89.0,
            "tilt_max_deg",
            f"must be in [1, 89] deg, got {self.tilt_max_deg}",
        )
        _req(
            _finite(self.hover_thrust) and 0.05 <= self.hover_thrust <= 0.95,
            "hover_thrust",
            f"must be in [0.05, 0.95], got {self.hover_thrust}",
        )
        _req(
            _finite(self.thr_min) and 0.0 <= self.thr_min < self.hover_thrust,
            "thr_min",
            f"must be in [0, hover_thrust), got {self.thr_min}",
        )
        _req(
            _finite(self.thr_max) and self.hover_thrust < self.thr_max <= 1.0,
            "thr_max",
            f"must be in (hover_thrust, 1], got {self.thr_max}",
        )
        for key in ("max_speed_xy_mps", "max_speed_up_mps", "max_speed_down_mps"):
            v = getattr(self, key)
            _req(_finite(v) and 0.1 <= v <= 50.0, key, f"must be in [0.1, 50] m/s, got {v}")


@dataclass(frozen=True)
class FailsafeSection:
    stale_telemetry_s: float = 0.5
    connect_timeout_s: float = 10.0
    position_timeout_s: float = 15.0
    command_timeout_s: float = 0.5
    command_retries: int = 3
    on_breach: str = "continue"
    land_timeout_s: float = 60.0
    link_loss_timeout_s: float = 5.0
    resume_on_link: bool = True
    link_loss_action: str = "land"

    def __post_init__(self) -> None:
        _req(
            _finite(self.stale_telemetry_s) and 0.02 <= self.stale_telemetry_s <= 1.0,
            "stale_telemetry_s",
            # the last setpoint is re-sent open loop until this timeout, which also keeps PX4's own
            # offboard-loss failsafe (COM_OF_LOSS_T) from acting: keep the blind time short
            f"must be in [0.02, 1] s (the last setpoint is re-sent blind until then), "
            f"got {self.stale_telemetry_s}",
        )
        _req(
            _finite(self.connect_timeout_s) and 0.1 <= self.connect_timeout_s <= 600.0,
            "connect_timeout_s",
            f"must be in [0.1, 600] s, got {self.connect_timeout_s}",
        )
        _req(
            _finite(self.position_timeout_s) and 0.1 <= self.position_timeout_s <= 600.0,
            "position_timeout_s",
            f"must be in [0.1, 600] s, got {self.position_timeout_s}",
        )
        _req(
            _finite(self.command_timeout_s) and 0.05 <= self.command_timeout_s <= 10.0,
            "command_timeout_s",
            f"must be in [0.05, 10] s, got {self.command_timeout_s}",
        )
        _req(
            0 <= self.command_retries <= 10,
            "command_retries",
            f"must be in [0, 10], got {self.command_retries}",
        )
        _req(
            self.on_breach in ("continue", "land", "hold"),
            "on_breach",
            f'must be "continue", "land" or "hold", got {self.on_breach!r}',
        )
        _req(
            _finite(self.land_timeout_s) and 1.0 <= self.land_timeout_s <= 3600.0,
            "land_timeout_s",
            f"must be in [1, 3600] s, got {self.land_timeout_s}",
        )
        _req(
            _finite(self.link_loss_timeout_s) and self.stale_telemetry_s <= self.link_loss_timeout_s <= 600.0,
            "link_loss_timeout_s",
            f"must be in [stale_telemetry_s = {self.stale_telemetry_s:g}, 600] s, "
            f"got {self.link_loss_timeout_s}",
        )
        _req(
            self.link_loss_action in ("hold", "land", "return"),
            "link_loss_action",
            f'must be "hold", "land" or "return", got {self.link_loss_action!r}',
        )


# The take-off envelope of a channel the plan leaves out: constant half-widths (th0 = thinf), m and m/s.
TAKEOFF_POSITION_HALF_WIDTH_M = 0.3
TAKEOFF_VELOCITY_HALF_WIDTH_MPS = 0.8
# the take-off ground hold: PX4 spool-up 1 s + ramp 3 s + 2 s of tilt-limit slew (docs/takeoff.md)
GROUND_HOLD_S = 6.0
# the USDE constant of the climb and settle: the wind's full force arrives at lift-off (docs/takeoff.md)
TAKEOFF_USDE_K_S = 0.08


def constant_envelope(half_width: float) -> Envelope:
    return Envelope(l_low=1.0, l_up=1.0, th0=half_width, thinf=half_width, a_per_s=1.0)


@dataclass(frozen=True)
class TakeoffSection:
    ground_hold_s: float = GROUND_HOLD_S
    usde_k_s: float | None = TAKEOFF_USDE_K_S  # None: the controller's
    channels: Mapping[str, Envelope] = field(default_factory=dict)  # missing -> constant_envelope

    def __post_init__(self) -> None:
        _req(
            _finite(self.ground_hold_s) and 0.0 <= self.ground_hold_s <= 30.0,
            "ground_hold_s",
            f"must be in [0, 30] s, got {self.ground_hold_s}",
        )
        if self.usde_k_s is not None:
            _req(
                _finite(self.usde_k_s) and 1e-4 <= self.usde_k_s <= 10.0,
                "usde_k_s",
                f"must be in [1e-4, 10] s, got {self.usde_k_s}",
            )

    @property
    def envelopes(self) -> tuple[Envelope, ...]:
        """px, py, pz, vx, vy, vz: the plan's, else the constant defaults."""
        half = [TAKEOFF_POSITION_HALF_WIDTH_M] * 3 + [TAKEOFF_VELOCITY_HALF_WIDTH_MPS] * 3
        return tuple(
            self.channels.get(ch) or constant_envelope(w) for ch, w in zip(CHANNELS, half, strict=True)
        )


@dataclass(frozen=True)
class VehicleSection:
    profile: str | None = None  # as the plan names it
    profile_path: Path | None = None  # the file it was read from


@dataclass(frozen=True)
class FlightPlan:
    plan: PlanSection
    trajectory: TrajectorySection
    controller: ControllerSection = field(default_factory=ControllerSection)
    envelope: EnvelopeSection = field(default_factory=EnvelopeSection)
    limits: LimitsSection = field(default_factory=LimitsSection)
    failsafe: FailsafeSection = field(default_factory=FailsafeSection)
    source: Path | None = None
    vehicle: VehicleSection = field(default_factory=VehicleSection)
    takeoff: TakeoffSection = field(default_factory=TakeoffSection)

    def __post_init__(self) -> None:
        kind = self.trajectory.kind
        if PLAN_KINDS[kind].needs_duration and self.plan.duration_s is None:
            raise FieldError("duration_s", f"is required for a {kind} plan")

    @property
    def name(self) -> str:
        return self.plan.name

    def flatten(self) -> dict[str, str]:
        """The plan as flat ``table.key -> str`` pairs (the log's "config" metadata record)."""
        out: dict[str, str] = {}
        for sec_name in ("plan", "trajectory", "controller", "limits", "failsafe"):
            sec = getattr(self, sec_name)
            for f in fields(sec):
                v = getattr(sec, f.name)
                if f.name == "values":  # [trajectory]: one entry per key
                    for tk, tv in v.items():
                        out[f"trajectory.{tk}"] = str(tv)
                elif f.name == "gains":
                    for gk, gv in dict(v).items():
                        out[f"controller.gains.{gk}"] = str(gv)
                else:
                    out[f"{sec_name}.{f.name}"] = str(v)
        out.update(_flat_envelopes("envelope", self.envelope.channels))
        out["takeoff.ground_hold_s"] = str(self.takeoff.ground_hold_s)
        out["takeoff.usde_k_s"] = str(self.takeoff.usde_k_s)
        out.update(
            _flat_envelopes("takeoff.envelope", dict(zip(CHANNELS, self.takeoff.envelopes, strict=True)))
        )
        if self.vehicle.profile is not None:
            out["vehicle.profile"] = self.vehicle.profile
            out["vehicle.profile_path"] = str(self.vehicle.profile_path)
        if self.source is not None:
            out["source"] = str(self.source)
        return out


def _flat_envelopes(prefix: str, channels: Mapping[str, Envelope]) -> dict[str, str]:
    return {
        f"{prefix}.{ch}.{f.name}": str(getattr(env, f.name))
        for ch, env in channels.items()
        for f in fields(env)
    }


# --- loading ----------------------------------------------------------------------------------------------


_SPEC_PLAN = {
    "name": "str",
    "description": "str",
    "takeoff_height_m": "float",
    "takeoff_duration_s": "float",
    "duration_s": "float",
    "settle_s": "float",
    "land": "str",
}
_SPEC_CTRL = {
    "variant": "str",
    "rate_hz": "float",
    "k_p_per_s": "vec3s",
    "k_v_per_s": "vec3s",
    "usde_k_s": "float",
    "gains": "gains",
}
_SPEC_ENV = {"l_low": "float", "l_up": "float", "th0": "float", "thinf": "float", "a_per_s": "float"}
_SPEC_LIMITS = {
    "tilt_max_deg": "float",
    "hover_thrust": "float",
    "thr_min": "float",
    "thr_max": "float",
    "acc_decouple": "bool",
    "max_speed_xy_mps": "float",
    "max_speed_up_mps": "float",
    "max_speed_down_mps": "float",
}
_SPEC_FAILSAFE = {
    "stale_telemetry_s": "float",
    "connect_timeout_s": "float",
    "position_timeout_s": "float",
    "command_timeout_s": "float",
    "command_retries": "int",
    "on_breach": "str",
    "land_timeout_s": "float",
    "link_loss_timeout_s": "float",
    "resume_on_link": "bool",
    "link_loss_action": "str",
}
_TOP = ("plan", "trajectory", "controller", "envelope", "limits", "failsafe", "vehicle", "takeoff")


def load_plan(path: str | Path) -> FlightPlan:
    """Read and validate a flight plan; every problem is a one-line ConfigError naming file, table, key."""
    p = Path(path)
    raw = read_plan_bytes(p)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not UTF-8 text") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(f"{p}: invalid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # TOMLDecodeError, and int() refusing a number of over 4300 digits
        raise ConfigError(f"{p}: invalid TOML: {oneline(str(exc))}") from None
    try:
        return plan_from_dict(data, p)
    except RecursionError:  # a deeply nested value reaching a repr() in a message
        raise ConfigError(f"{p}: a value is nested too deeply") from None


def plan_from_dict(data: Mapping[str, Any], path: Path) -> FlightPlan:
    ld = TableReader(path)
    for key in data:
        if key not in _TOP:
            raise ld.fail(key, None, f"unknown table (allowed: {', '.join(_TOP)})")
    plan_tbl = dict(data.get("plan", {})) if isinstance(data.get("plan", {}), dict) else data["plan"]
    if isinstance(plan_tbl, dict):
        plan_tbl.setdefault("name", path.stem)
    plan = ld.section("plan", plan_tbl, PlanSection, _SPEC_PLAN)
    if "trajectory" not in data:
        raise ld.fail("trajectory", None, 'missing table (it needs at least kind = "hover" | ...)')
    spec_traj = {"kind": "str", **{name: k.toml for name, k in PLAN_KEYS.items()}}
    traj_kw = ld.table("trajectory", data["trajectory"], spec_traj)
    kind = {"kind": traj_kw.pop("kind")} if "kind" in traj_kw else {}
    traj = ld.build("trajectory", TrajectorySection, {**kind, "values": traj_kw})
    ctrl = ld.section("controller", data.get("controller", {}), ControllerSection, _SPEC_CTRL)
    channels = _channels(ld, "envelope", data.get("envelope", {}))
    takeoff = _takeoff(ld, data.get("takeoff", {}))
    limits = ld.section("limits", data.get("limits", {}), LimitsSection, _SPEC_LIMITS)
    failsafe = ld.section("failsafe", data.get("failsafe", {}), FailsafeSection, _SPEC_FAILSAFE)
    vehicle = ld.section("vehicle", data.get("vehicle", {}), VehicleSection, {"profile": "str"})
    if vehicle.profile is not None:
        ctrl, limits, vehicle = _apply_profile(ld, data, ctrl, limits, vehicle)
    try:
        return FlightPlan(
            plan,
            traj,
            ctrl,
            EnvelopeSection(channels),
            limits,
            failsafe,
            source=path,
            vehicle=vehicle,
            takeoff=takeoff,
        )
    except FieldError as exc:
        raise ld.fail("plan", exc.key, exc.message) from None


def _channels(ld: TableReader, table: str, env_tbl: object) -> dict[str, Envelope]:
    """``[<table>.<ch>]`` envelope tables by channel."""
    if not isinstance(env_tbl, dict):
        raise ld.fail(table, None, f"expected a table, got {type_name(env_tbl)}")
    channels: dict[str, Envelope] = {}
    for ch, tbl in env_tbl.items():
        if ch not in CHANNELS:
            raise ld.fail(f"{table}.{ch}", None, f"unknown channel (allowed: {', '.join(CHANNELS)})")
        channels[ch] = ld.section(f"{table}.{ch}", tbl, Envelope, _SPEC_ENV)
    return channels


def _takeoff(ld: TableReader, tbl: object) -> TakeoffSection:
    """``[takeoff]``: ground_hold_s, and the take-off envelope's ``[takeoff.envelope.<ch>]`` tables."""
    if not isinstance(tbl, dict):
        raise ld.fail("takeoff", None, f"expected a table, got {type_name(tbl)}")
    rest = dict(tbl)
    channels = _channels(ld, "takeoff.envelope", rest.pop("envelope", {}))
    kw = ld.table("takeoff", rest, {"ground_hold_s": "float", "usde_k_s": "float"})
    section: TakeoffSection = ld.build("takeoff", TakeoffSection, {**kw, "channels": channels})
    return section


def _apply_profile(
    ld: TableReader,
    data: Mapping[str, Any],
    ctrl: ControllerSection,
    limits: LimitsSection,
    vehicle: VehicleSection,
) -> tuple[ControllerSection, LimitsSection, VehicleSection]:
    """What a ``[vehicle] profile`` gives the plan (offboard/vehicle.py), where the plan does not set it."""
    from dataclasses import replace

    from offboard.vehicle import load_profile, resolve_profile

    assert vehicle.profile is not None
    path = resolve_profile(vehicle.profile, ld.path.parent)
    try:
        prof = load_profile(path)
    except ConfigError as exc:
        raise ld.fail("vehicle", "profile", str(exc)) from None
    over = prof.plan_overrides()
    gains = dict(ctrl.gains)
    gains.setdefault("actuator_tau_s", over["actuator_tau_s"])
    for key in ("vehicle_tau_s", "dead_time_s", "barrier_max_gain_p", "barrier_max_gain_v"):
        if key in over:
            gains.setdefault(key, over[key])
    ctrl = replace(
        ctrl,
        gains=gains,
        k_p_per_s=ctrl.k_p_per_s if ctrl.k_p_per_s is not None else over.get("k_p_per_s"),
        k_v_per_s=ctrl.k_v_per_s if ctrl.k_v_per_s is not None else over.get("k_v_per_s"),
    )
    lim_tbl = data.get("limits", {})
    if "hover_thrust" in over and not (isinstance(lim_tbl, dict) and "hover_thrust" in lim_tbl):
        try:
            limits = replace(limits, hover_thrust=over["hover_thrust"])
        except FieldError as exc:
            raise ld.fail("vehicle", "profile", f"{path}: hover_thrust: {exc.message}") from None
    return ctrl, limits, replace(vehicle, profile_path=path)
