"""``offboard check PLAN``: validate a plan without flying, and warn where it asks for the impossible.

Warnings (never errors; the plan is valid):
- envelope feasibility (docs/method.md §2.7): a channel whose envelope decays at ``a`` faster than the
  slowest closed-loop error mode the gains give. With the backstepping design the axis error obeys
  ``e_p' = -K_p e_p + z``, ``z' = -K_v z`` (z = v - v_ref), so any error decays no faster than
  ``exp(-min(K_p, K_v) t)``; an envelope with ``a > min(K_p, K_v)`` is violated by any initial error (or
  disturbance transient) that is not already inside its final width. Also ``a`` against the control rate:
  the envelope should not shrink by more than ~10 % per control period.
- the reference against what the vehicle can do: peak acceleration against ``g tan(tilt_max)``.
- the envelope against the vehicle's lag (docs/controller.md, "The gain ceiling"): with the vehicle's lag
  ``actuator_tau_s`` and dead time ``dead_time_s`` the barrier may raise the gains only up to a ceiling
  (control/gain.py); the linear loop at that ceiling still leaves errors under the disturbance (G6), and a
  final envelope half-width below them cannot be kept. The disturbance is ``none`` (no estimate) or
  ``paper`` (the paper's d_v(t), what ``offboard demo`` flies). Also: gains that lack the stated margin on
  the vehicle even without the barrier.
- limits beyond PX4's (docs/px4.md §5/§6): tilt above MPC_TILTMAX_AIR's default, hover thrust outside
  MPC_THR_HOVER's range, speeds above MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN (PX4's own fallback modes use
  those), a stale-telemetry timeout not shorter than COM_OF_LOSS_T (PX4 would fail over first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
from offboard.control.feasibility import PAPER_DISTURBANCE, envelope_feasibility
from offboard.control.gain import DELAY_MARGIN_FACTOR, PHASE_MARGIN_DEG
from offboard.errors import ConfigError
from offboard.flight.reference import peak_speeds_and_accel, references_at, track_duration_s
from offboard.flight.setup import controller_config


@dataclass(frozen=True)
class CheckReport:
    plan: FlightPlan
    warnings: list[str]
    info: dict[str, Any]


def _gains(plan: FlightPlan, cfg: PositionControllerConfig) -> tuple[np.ndarray, np.ndarray, str]:
    """(K_p, K_v) per axis in 1/s as the controller will use them (plan values over its defaults)."""
    given = plan.controller.k_p_per_s is not None, plan.controller.k_v_per_s is not None
    source = "controller defaults"
    if any(given):
        source = "plan" if all(given) else "plan and controller defaults"
    return np.array(cfg.k_p, dtype=float), np.array(cfg.k_v, dtype=float), source


DISTURBANCES = ("none", "paper")


def _feasibility(
    plan: FlightPlan, cfg: PositionControllerConfig, disturbance: str, src: object, warnings: list[str]
) -> dict[str, Any]:
    """The gain ceiling per axis and, under ``disturbance``, the errors it leaves against each final
    envelope half-width (warnings appended)."""
    ceil = [axis_ceiling(cfg, i) for i in range(3)]
    est: list[list[float]] = []
    for i, c in enumerate(ceil):
        loop = axis_loop_of(cfg, i)
        if not c.nominal_ok:
            warnings.append(
                f"{src}: [controller] axis {'xyz'[i]}: the gains K_p = {cfg.k_p[i]:g}, "
                f"K_v = {cfg.k_v[i]:g} 1/s lack the stated margin ({PHASE_MARGIN_DEG:g} deg phase, "
                f"{DELAY_MARGIN_FACTOR:g} x the delay {loop.delay_s:.3g} s) on a vehicle with lag "
                f"{loop.tau_s:g} s and dead time {loop.dead_s:g} s at {plan.controller.rate_hz:g} Hz "
                f"(phase margin {c.phase_margin_deg:.0f} deg): the barrier adds no gain"
            )
        comps = list(PAPER_DISTURBANCE[i]) if disturbance == "paper" else []
        f = envelope_feasibility(loop, c.gmax_a, c.gmax_b, comps)
        est.append([f.e_p_m, f.e_v_mps])
        if not comps:
            continue
        for j, (ch, e_min) in enumerate(((CHANNELS[i], f.e_p_m), (CHANNELS[i + 3], f.e_v_mps))):
            env = cfg.envelopes[i + 3 * j]
            half = min(env.l_low, env.l_up) * env.thinf
            if e_min > half:
                unit = "m" if j == 0 else "m/s"
                warnings.append(
                    f"{src}: [envelope.{ch}] final half-width {half:g} {unit} is tighter than the vehicle "
                    f"allows under the paper's d_v(t): the loop leaves errors up to ~{e_min:.2g} {unit} "
                    f"(lag {loop.tau_s:g} s, dead time {loop.dead_s:g} s at {plan.controller.rate_hz:g} Hz, "
                    f"gains at their ceiling K_p {c.gmax_a:.3g}, K_v {c.gmax_b:.3g} 1/s)"
                )
    return {
        "gain_ceiling_per_s": [[c.gmax_a, c.gmax_b] for c in ceil],
        "gain_ceiling_phase_margin_deg": [c.phase_margin_deg for c in ceil],
        "gain_ceiling_delay_margin_s": [c.delay_margin_s for c in ceil],
        "disturbance": disturbance,
        "disturbance_error_estimate": est,
    }


def check_plan(
    plan: FlightPlan, cfg: PositionControllerConfig | None = None, disturbance: str = "none"
) -> CheckReport:
    """``cfg``: the plan's controller config when the caller built it already; otherwise it is built here,
    which also validates [controller.gains] and the limits against the controller (ConfigError).
    ``disturbance``: what the envelope feasibility estimate assumes (DISTURBANCES)."""
    if disturbance not in DISTURBANCES:
        raise ConfigError(
            f"check: unknown disturbance {disturbance!r} (choose from {', '.join(DISTURBANCES)})"
        )
    warnings: list[str] = []
    src = plan.source or plan.name
    if cfg is None:
        cfg = controller_config(plan)
    kp, kv, gsrc = _gains(plan, cfg)
    bw = np.minimum(kp, kv)
    rate = plan.controller.rate_hz
    for i, ch in enumerate(CHANNELS):
        env = plan.envelope.channels.get(ch)
        if env is None:
            continue
        axis = i % 3
        if env.a_per_s > bw[axis] * (1.0 + 1e-9):
            warnings.append(
                f"{src}: [envelope.{ch}] a_per_s = {env.a_per_s:g} 1/s shrinks faster than the closed loop "
                f"can follow (slowest error mode min(K_p, K_v) = {bw[axis]:g} 1/s, {gsrc}): any error not "
                f"already inside the final width {min(env.l_low, env.l_up) * env.thinf:g}"
                " will leave the envelope"
            )
        shrink = 1.0 - math.exp(-env.a_per_s / rate)
        if shrink > 0.1:
            warnings.append(
                f"{src}: [envelope.{ch}] a_per_s = {env.a_per_s:g} 1/s shrinks the envelope by "
                f"{100 * shrink:.0f} % per control period at {rate:g} Hz"
            )
    lim = plan.limits
    if lim.tilt_max_deg > PX4_TILTMAX_AIR_DEG:
        warnings.append(
            f"{src}: [limits] tilt_max_deg = {lim.tilt_max_deg:g} is beyond PX4's MPC_TILTMAX_AIR "
            f"default {PX4_TILTMAX_AIR_DEG:g} deg: PX4 clamps the tilt unless that parameter is raised"
        )
    lo, hi = PX4_THR_HOVER_RANGE
    if not lo <= lim.hover_thrust <= hi:
        warnings.append(
            f"{src}: [limits] hover_thrust = {lim.hover_thrust:g} is outside PX4's MPC_THR_HOVER "
            f"range [{lo:g}, {hi:g}]"
        )
    if lim.thr_min < 0.05:
        warnings.append(f"{src}: [limits] thr_min = {lim.thr_min:g} is below PX4's MPC_THR_MIN minimum 0.05")
    for key, px4, name in (
        ("max_speed_xy_mps", PX4_XY_VEL_MAX_MPS, "MPC_XY_VEL_MAX"),
        ("max_speed_up_mps", PX4_Z_VEL_MAX_UP_MPS, "MPC_Z_VEL_MAX_UP"),
        ("max_speed_down_mps", PX4_Z_VEL_MAX_DN_MPS, "MPC_Z_VEL_MAX_DN"),
    ):
        val = getattr(lim, key)
        if val > px4:
            warnings.append(
                f"{src}: [limits] {key} = {val:g} is beyond PX4's {name} default {px4:g} m/s (PX4 applies "
                "it only in its own modes, e.g. after a failover; nothing enforces it on acceleration"
                " setpoints)"
            )
    if plan.failsafe.stale_telemetry_s >= PX4_COM_OF_LOSS_T_S:
        warnings.append(
            f"{src}: [failsafe] stale_telemetry_s = {plan.failsafe.stale_telemetry_s:g} s is not "
            f"shorter than PX4's COM_OF_LOSS_T {PX4_COM_OF_LOSS_T_S:g} s: the last setpoint is re-sent blind "
            "that long, and PX4's own offboard-loss failsafe cannot act meanwhile"
        )

    # the reference against the vehicle and the limits
    refs = references_at(plan, np.zeros(3))
    dur = track_duration_s(plan)
    vxy, vup, vdn, acc = peak_speeds_and_accel(refs.track, dur)
    _, tvup, _, tacc = peak_speeds_and_accel(refs.takeoff, plan.plan.takeoff_duration_s)
    vup, acc = max(vup, tvup), max(acc, tacc)
    a_max = G_MPS2 * math.tan(math.radians(lim.tilt_max_deg))
    if acc > 0.8 * a_max:
        warnings.append(
            f"{src}: [trajectory] the reference needs {acc:.2f} m/s^2, close to or beyond the "
            f"{a_max:.2f} m/s^2 the tilt limit {lim.tilt_max_deg:g} deg allows"
        )
    for val, lim_v, key in (
        (vxy, lim.max_speed_xy_mps, "max_speed_xy_mps"),
        (vup, lim.max_speed_up_mps, "max_speed_up_mps"),
        (vdn, lim.max_speed_down_mps, "max_speed_down_mps"),
    ):
        if val > lim_v:
            warnings.append(
                f"{src}: [trajectory] peak reference speed {val:.2f} m/s exceeds [limits] {key} = "
                f"{lim_v:g} m/s"
            )
    feas: dict[str, Any] = {}
    if cfg.variant == "ppc":
        feas = _feasibility(plan, cfg, disturbance, src, warnings)
    info = {
        "track_duration_s": dur,
        "peak_speed_xy_mps": vxy,
        "peak_climb_mps": vup,
        "peak_descent_mps": vdn,
        "peak_accel_mps2": acc,
        "k_p_per_s": kp.tolist(),
        "k_v_per_s": kv.tolist(),
        "gains_from": gsrc,
        "rate_hz": rate,
        **feas,
    }
    return CheckReport(plan, warnings, info)
