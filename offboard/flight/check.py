"""``offboard check PLAN``: validate a plan without flying, say whether its envelope can be kept, and warn
where it asks for the impossible.

The verdict (control/feasibility.py, docs/controller.md "Feasibility"): every envelope channel under the
disturbance the flight will fly (by default what ``offboard demo`` flies: the paper's d_v(t);
``--disturbance SPEC`` to change it; a campaign run's sampled conditions), on the vehicle of the plan's
profile (its lag, dead time, drag and noise; sim_bridge's when the plan names none) with the plan's tilt
and thrust limits: keepable, marginal or not keepable, and the margin.

Warnings (never errors; the plan is valid):
- envelope feasibility (docs/method.md §2.7): a channel whose envelope decays at ``a`` faster than the
  slowest closed-loop error mode the gains give. With the backstepping design the axis error obeys
  ``e_p' = -K_p e_p + z``, ``z' = -K_v z`` (z = v - v_ref), so any error decays no faster than
  ``exp(-min(K_p, K_v) t)``; an envelope with ``a > min(K_p, K_v)`` is violated by any initial error (or
  disturbance transient) that is not already inside its final width. Also ``a`` against the control rate:
  the envelope should not shrink by more than ~10 % per control period.
- the reference against what the vehicle can do: peak acceleration against ``g tan(tilt_max)``.
- each channel the verdict does not call keepable, with its numbers; gains that lack the stated margin on
  the vehicle even without the barrier (docs/controller.md, "The gain ceiling").
- limits beyond PX4's (docs/px4.md §5/§6): tilt above MPC_TILTMAX_AIR's default, hover thrust outside
  MPC_THR_HOVER's range, speeds above MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN (PX4's own fallback modes use
  those), a stale-telemetry timeout not shorter than COM_OF_LOSS_T (PX4 would fail over first).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.config import (
    CHANNELS,
    G_MPS2,
    PX4_COM_OF_LOSS_T_S,
    PX4_THR_HOVER_RANGE,
    PX4_TILTMAX_AIR_DEG,
    PX4_XY_VEL_MAX_MPS,
    PX4_Z_VEL_MAX_DN_MPS,
    PX4_Z_VEL_MAX_UP_MPS,
    FlightPlan,
)
from offboard.control import PositionControllerConfig
from offboard.control.chain import axis_ceiling, axis_loop_of
from offboard.control.feasibility import (
    AxisGains,
    FlownDisturbance,
    VehicleModel,
    Verdict,
    feasibility,
    parse_flown,
)
from offboard.control.gain import DELAY_MARGIN_FACTOR, PHASE_MARGIN_DEG
from offboard.errors import ConfigError
from offboard.flight.reference import peak_speeds_and_accel, references_at, track_duration_s
from offboard.flight.setup import controller_config

DEFAULT_DISTURBANCE = "paper"  # what `offboard demo` flies by default (cli_commands.cmd_demo)
DEFAULT_PROFILE = "sim_bridge"  # the vehicle assumed when a plan names no [vehicle] profile
DEFAULT_AIRFRAME = "quad_x_2kg"  # sim_bridge's default airframe (its quadratic drag)


@dataclass(frozen=True)
class CheckReport:
    plan: FlightPlan
    warnings: list[str]
    info: dict[str, Any]
    verdict: Verdict | None = None


def _gains(plan: FlightPlan, cfg: PositionControllerConfig) -> tuple[np.ndarray, np.ndarray, str]:
    """(K_p, K_v) per axis in 1/s as the controller will use them (plan values over its defaults)."""
    given = plan.controller.k_p_per_s is not None, plan.controller.k_v_per_s is not None
    source = "controller defaults"
    if any(given):
        source = "plan" if all(given) else "plan and controller defaults"
    return np.array(cfg.k_p, dtype=float), np.array(cfg.k_v, dtype=float), source


def flown_disturbance(spec: str | FlownDisturbance) -> FlownDisturbance:
    """``--disturbance SPEC`` (feasibility.parse_flown) as a ConfigError naming the bad part."""
    if isinstance(spec, FlownDisturbance):
        return spec
    try:
        return parse_flown(spec)
    except ValueError as exc:
        raise ConfigError(f"--disturbance {spec}: {exc}") from None


def flown_of_wind(spec: Any) -> FlownDisturbance:
    """offboard/wind.py's WindSpec (what ``demo --px4`` plays on PX4 SIH; None: no wind) as the flown
    disturbance (the wind blows FROM wind_from_ne_mps: the air moves the other way)."""
    if spec is None:
        return FlownDisturbance()
    n, e = spec.wind_from_ne_mps
    return FlownDisturbance(spec.paper_scale, (-n + 0.0, -e + 0.0, 0.0), spec.gust_sigma_mps)


# --- the vehicle -----------------------------------------------------------------------------------------


def _quadratic_drag(airframe: str | None, mass_scale: float) -> tuple[float, float, float]:
    """sim_bridge's quadratic body drag per unit mass (1/m) of ``airframe`` (None: not known, 0)."""
    if airframe is None:
        return (0.0, 0.0, 0.0)
    from sim_bridge.params import airframe_by_name

    af = airframe_by_name(airframe)
    m = af.mass_kg * mass_scale
    q = af.drag_quadratic_n_per_mps2
    return (q[0] / m, q[1] / m, q[2] / m)


def vehicle_model(
    plan: FlightPlan,
    *,
    mass_scale: float = 1.0,
    noise: tuple[float, float] | None = None,
    airframe: str | None = None,
) -> VehicleModel:
    """The vehicle the verdict judges: the plan's profile (sim_bridge's when it names none, then with
    sim_bridge's airframe), its drag per unit mass over ``mass_scale`` (a campaign's true mass / nominal),
    the true hover thrust the mass gives, the plan's tilt and thrust limits; ``noise`` (position m,
    velocity m/s: a campaign's sensor noise) over the profile's."""
    from offboard.vehicle import VEHICLES_DIR, load_profile

    path = plan.vehicle.profile_path
    if path is None:
        path = Path(VEHICLES_DIR) / f"{DEFAULT_PROFILE}.toml"
        airframe = airframe or DEFAULT_AIRFRAME
    prof = load_profile(path)
    k = 1.0 / mass_scale
    drag = tuple(d * k for d in prof.drag_per_s)
    pn, vn = prof.position_noise_m, prof.velocity_noise_mps
    if noise is not None:
        pn, vn = (noise[0],) * 3, (noise[1],) * 3
    lim = plan.limits
    hover = (prof.hover_thrust if prof.hover_thrust is not None else lim.hover_thrust) * mass_scale
    return VehicleModel(
        drag_per_s=(drag[0], drag[1], drag[2]),
        position_noise_m=(pn[0], pn[1], pn[2]),
        velocity_noise_mps=(vn[0], vn[1], vn[2]),
        tilt_max_deg=lim.tilt_max_deg,
        hover_thrust=min(hover, 0.99),
        thr_min=lim.thr_min,
        thr_max=lim.thr_max,
        drag_quadratic_per_m=_quadratic_drag(airframe, mass_scale),
        name=prof.name if plan.vehicle.profile_path is not None else f"{prof.name} (default)",
    )


# --- the verdict -----------------------------------------------------------------------------------------


_peaks: dict[int, tuple[FlightPlan, tuple[float, float]]] = {}  # id(plan) -> (plan, peaks): campaigns


def _reference_peaks(plan: FlightPlan, dt_s: float = 0.02) -> tuple[float, float]:
    """The track reference's peak horizontal and vertical acceleration, m/s^2 (cached per plan object)."""
    hit = _peaks.get(id(plan))
    if hit is not None and hit[0] is plan:
        return hit[1]
    peaks = _sample_peaks(plan, dt_s)
    _peaks[id(plan)] = (plan, peaks)
    return peaks


def _sample_peaks(plan: FlightPlan, dt_s: float) -> tuple[float, float]:
    traj = references_at(plan, np.zeros(3)).track
    n = max(2, int(track_duration_s(plan) / dt_s) + 1)
    a = np.array([traj.sample(i * dt_s).a_ned_mps2 for i in range(n)], dtype=float)
    return float(np.max(np.hypot(a[:, 0], a[:, 1]))), float(np.max(np.abs(a[:, 2])))


def half_widths(cfg: PositionControllerConfig) -> list[float]:
    """The final envelope half-width per channel (px..vz): the nearer bound, min(l_low, l_up) * thinf."""
    return [min(e.l_low, e.l_up) * e.thinf for e in cfg.envelopes]


def plan_verdict(
    plan: FlightPlan, cfg: PositionControllerConfig, dist: FlownDisturbance, vehicle: VehicleModel
) -> Verdict:
    """The feasibility verdict of the plan's envelope (control/feasibility.py): the three axes' loops
    at the plan's gains and the barrier's gain ceiling, over the track's control steps."""
    axes = []
    for i in range(3):
        c = axis_ceiling(cfg, i)
        c_p, c_v = cfg.barrier_gain_p, cfg.barrier_gain_v
        axes.append(AxisGains(axis_loop_of(cfg, i), cfg.k_p[i], cfg.k_v[i], c.gmax_a, c.gmax_b, c_p, c_v))
    n = int(track_duration_s(plan) * plan.controller.rate_hz)
    return feasibility(
        axes, half_widths(cfg), dist, vehicle, n_steps=n, ref_peak_accel_mps2=_reference_peaks(plan)
    )


def conditions_verdict(plan: FlightPlan, c: Mapping[str, float], airframe: str | None) -> Verdict:
    """The verdict for one campaign run's sampled conditions (campaign/sampling.py keys)."""
    from offboard.campaign.sampling import wind_ned_mps

    dist = FlownDisturbance(
        paper_scale=c.get("disturbance.paper_scale", 0.0),
        wind_ned_mps=wind_ned_mps(c) if "wind_dir_rad" in c else (0.0, 0.0, 0.0),
        gust_sigma_mps=c.get("disturbance.gust_sigma_mps", 0.0),
    )
    noise = (c.get("sensor.position_noise_m", 0.01), c.get("sensor.velocity_noise_mps", 0.02))
    veh = vehicle_model(plan, mass_scale=c.get("airframe.mass_scale", 1.0), noise=noise, airframe=airframe)
    return plan_verdict(plan, controller_config(plan), dist, veh)


def verdict_row(verdict: Verdict) -> dict[str, Any]:
    """A campaign row's feasibility columns."""
    return {
        "feasible": verdict.keepable,
        "feasibility": verdict.verdict,
        "feasibility_margin": round(verdict.margin, 4),
        "feasibility_channels": ",".join(ch.channel for ch in verdict.worst()),
    }


def _gain_margin_warnings(plan: FlightPlan, cfg: PositionControllerConfig, src: str) -> list[str]:
    """Axes whose nominal gains lack the stated margin on the vehicle (the barrier then adds none)."""
    out = []
    for i in range(3):
        c = axis_ceiling(cfg, i)
        loop = axis_loop_of(cfg, i)
        if not c.nominal_ok:
            out.append(
                f"{src}: [controller] axis {'xyz'[i]}: the gains K_p = {cfg.k_p[i]:g}, "
                f"K_v = {cfg.k_v[i]:g} 1/s lack the stated margin ({PHASE_MARGIN_DEG:g} deg phase, "
                f"{DELAY_MARGIN_FACTOR:g} x the delay {loop.delay_s:.3g} s) on a vehicle with lag "
                f"{loop.tau_s:g} s and dead time {loop.dead_s:g} s at {plan.controller.rate_hz:g} Hz "
                f"(phase margin {c.phase_margin_deg:.0f} deg): the barrier adds no gain"
            )
    return out


def _verdict_warnings(
    verdict: Verdict, cfg: PositionControllerConfig, plan: FlightPlan, src: str
) -> list[str]:
    loops = [axis_loop_of(cfg, i) for i in range(3)]
    out = []
    for ch, line in zip(verdict.worst(), verdict.lines(), strict=True):
        loop = loops[CHANNELS.index(ch.channel) % 3]
        out.append(
            f"{src}: {line} (under {verdict.disturbance.describe()}; lag {loop.tau_s:g} s, dead time "
            f"{loop.dead_s:g} s at {plan.controller.rate_hz:g} Hz)"
        )
    return out


def _feasibility_info(cfg: PositionControllerConfig, verdict: Verdict) -> dict[str, Any]:
    ceil = [axis_ceiling(cfg, i) for i in range(3)]
    ch = verdict.channels
    return {
        "gain_ceiling_per_s": [[c.gmax_a, c.gmax_b] for c in ceil],
        "gain_ceiling_phase_margin_deg": [c.phase_margin_deg for c in ceil],
        "gain_ceiling_delay_margin_s": [c.delay_margin_s for c in ceil],
        "disturbance": verdict.disturbance.describe(),
        # the expected peak error at the ceiling gains, [position, velocity] per axis
        "disturbance_error_estimate": [[ch[i].error_ceiling, ch[i + 3].error_ceiling] for i in range(3)],
        "feasibility": verdict.to_json(),
    }


# --- the other warnings ----------------------------------------------------------------------------------


def _envelope_rate_warnings(
    plan: FlightPlan, kp: np.ndarray, kv: np.ndarray, gsrc: str, src: str
) -> list[str]:
    bw = np.minimum(kp, kv)
    rate = plan.controller.rate_hz
    out = []
    for i, ch in enumerate(CHANNELS):
        env = plan.envelope.channels.get(ch)
        if env is None:
            continue
        axis = i % 3
        if env.a_per_s > bw[axis] * (1.0 + 1e-9):
            out.append(
                f"{src}: [envelope.{ch}] a_per_s = {env.a_per_s:g} 1/s shrinks faster than the closed loop "
                f"can follow (slowest error mode min(K_p, K_v) = {bw[axis]:g} 1/s, {gsrc}): any error not "
                f"already inside the final width {min(env.l_low, env.l_up) * env.thinf:g}"
                " will leave the envelope"
            )
        shrink = 1.0 - math.exp(-env.a_per_s / rate)
        if shrink > 0.1:
            out.append(
                f"{src}: [envelope.{ch}] a_per_s = {env.a_per_s:g} 1/s shrinks the envelope by "
                f"{100 * shrink:.0f} % per control period at {rate:g} Hz"
            )
    return out


def _limit_warnings(plan: FlightPlan, src: str) -> list[str]:
    lim = plan.limits
    out = []
    if lim.tilt_max_deg > PX4_TILTMAX_AIR_DEG:
        out.append(
            f"{src}: [limits] tilt_max_deg = {lim.tilt_max_deg:g} is beyond PX4's MPC_TILTMAX_AIR "
            f"default {PX4_TILTMAX_AIR_DEG:g} deg: PX4 clamps the tilt unless that parameter is raised"
        )
    lo, hi = PX4_THR_HOVER_RANGE
    if not lo <= lim.hover_thrust <= hi:
        out.append(
            f"{src}: [limits] hover_thrust = {lim.hover_thrust:g} is outside PX4's MPC_THR_HOVER "
            f"range [{lo:g}, {hi:g}]"
        )
    if lim.thr_min < 0.05:
        out.append(f"{src}: [limits] thr_min = {lim.thr_min:g} is below PX4's MPC_THR_MIN minimum 0.05")
    for key, px4, name in (
        ("max_speed_xy_mps", PX4_XY_VEL_MAX_MPS, "MPC_XY_VEL_MAX"),
        ("max_speed_up_mps", PX4_Z_VEL_MAX_UP_MPS, "MPC_Z_VEL_MAX_UP"),
        ("max_speed_down_mps", PX4_Z_VEL_MAX_DN_MPS, "MPC_Z_VEL_MAX_DN"),
    ):
        val = getattr(lim, key)
        if val > px4:
            out.append(
                f"{src}: [limits] {key} = {val:g} is beyond PX4's {name} default {px4:g} m/s (PX4 applies "
                "it only in its own modes, e.g. after a failover; nothing enforces it on acceleration"
                " setpoints)"
            )
    if plan.failsafe.stale_telemetry_s >= PX4_COM_OF_LOSS_T_S:
        out.append(
            f"{src}: [failsafe] stale_telemetry_s = {plan.failsafe.stale_telemetry_s:g} s is not "
            f"shorter than PX4's COM_OF_LOSS_T {PX4_COM_OF_LOSS_T_S:g} s: the last setpoint is re-sent blind "
            "that long, and PX4's own offboard-loss failsafe cannot act meanwhile"
        )
    return out


def _reference_report(plan: FlightPlan, src: str) -> tuple[dict[str, Any], list[str]]:
    """The reference's peaks (info) and where they exceed the tilt limit or [limits] speeds (warnings)."""
    lim = plan.limits
    refs = references_at(plan, np.zeros(3))
    dur = track_duration_s(plan)
    vxy, vup, vdn, acc = peak_speeds_and_accel(refs.track, dur)
    _, tvup, _, tacc = peak_speeds_and_accel(refs.takeoff, plan.plan.takeoff_duration_s)
    vup, acc = max(vup, tvup), max(acc, tacc)
    out = []
    a_max = G_MPS2 * math.tan(math.radians(lim.tilt_max_deg))
    if acc > 0.8 * a_max:
        out.append(
            f"{src}: [trajectory] the reference needs {acc:.2f} m/s^2, close to or beyond the "
            f"{a_max:.2f} m/s^2 the tilt limit {lim.tilt_max_deg:g} deg allows"
        )
    for val, lim_v, key in (
        (vxy, lim.max_speed_xy_mps, "max_speed_xy_mps"),
        (vup, lim.max_speed_up_mps, "max_speed_up_mps"),
        (vdn, lim.max_speed_down_mps, "max_speed_down_mps"),
    ):
        if val > lim_v:
            out.append(
                f"{src}: [trajectory] peak reference speed {val:.2f} m/s exceeds [limits] {key} = "
                f"{lim_v:g} m/s"
            )
    info = {
        "track_duration_s": dur,
        "peak_speed_xy_mps": vxy,
        "peak_climb_mps": vup,
        "peak_descent_mps": vdn,
        "peak_accel_mps2": acc,
    }
    return info, out


def check_plan(
    plan: FlightPlan,
    cfg: PositionControllerConfig | None = None,
    disturbance: str | FlownDisturbance = DEFAULT_DISTURBANCE,
    vehicle: VehicleModel | None = None,
) -> CheckReport:
    """``cfg``: the plan's controller config when the caller built it already; otherwise it is built here,
    which also validates [controller.gains] and the limits against the controller (ConfigError).
    ``disturbance``: what the flight flies (a SPEC, feasibility.parse_flown); ``vehicle``: the vehicle
    (default: vehicle_model of the plan)."""
    dist = flown_disturbance(disturbance)
    src = str(plan.source or plan.name)
    if cfg is None:
        cfg = controller_config(plan)
    kp, kv, gsrc = _gains(plan, cfg)
    warnings = _envelope_rate_warnings(plan, kp, kv, gsrc, src) + _limit_warnings(plan, src)
    ref_info, ref_warnings = _reference_report(plan, src)
    warnings += ref_warnings
    if cfg.variant == "ppc":
        warnings += _gain_margin_warnings(plan, cfg, src)
    verdict = plan_verdict(plan, cfg, dist, vehicle or vehicle_model(plan))
    warnings += _verdict_warnings(verdict, cfg, plan, src)
    info = {
        **ref_info,
        "k_p_per_s": kp.tolist(),
        "k_v_per_s": kv.tolist(),
        "gains_from": gsrc,
        "rate_hz": plan.controller.rate_hz,
        "vehicle": (vehicle or vehicle_model(plan)).name,
        **_feasibility_info(cfg, verdict),
    }
    return CheckReport(plan, warnings, info, verdict)
