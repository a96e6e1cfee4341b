"""The plan's controller: [controller], [envelope.*] and [limits] mapped onto the core's
PositionControllerConfig, once per flight. ``offboard fly`` and ``offboard demo`` build it before anything
starts (a bad gain is the user's error then) and hand the same config to ``offboard check``'s warnings and to
the runner; ``offboard check`` builds it for its report."""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any

from offboard.config import CHANNELS, FlightPlan
from offboard.control import Envelope, PositionController, PositionControllerConfig, make_position_controller
from offboard.errors import ConfigError, OffboardError

# PositionControllerConfig fields a plan sets through its own keys, never through [controller.gains]
_NOT_GAINS = frozenset(
    {
        "variant",
        "envelopes",
        "k_p",
        "k_v",
        "usde_k_s",
        "tilt_max_rad",
        "hover_thrust",
        "thr_min",
        "thr_max",
        "acc_decouple",
        "extra",
    }
)


def controller_config(plan: FlightPlan) -> PositionControllerConfig:
    """Map the plan's [controller], [envelope.*] and [limits] onto the core's PositionControllerConfig.

    Channels a plan leaves out keep the controller's defaults; [controller.gains] keys are the config's
    own field names (an unknown one is a ConfigError naming it)."""
    base = PositionControllerConfig()
    names = {f.name for f in fields(base)}
    c = plan.controller
    src = plan.source or plan.name
    kw: dict[str, Any] = {"variant": c.variant}
    if c.rate_hz > 0:  # the control period the gain ceiling is computed for (control/gain.py)
        kw["nominal_dt_s"] = 1.0 / c.rate_hz
    if c.k_p_per_s is not None:
        kw["k_p"] = tuple(c.k_p_per_s)
    if c.k_v_per_s is not None:
        kw["k_v"] = tuple(c.k_v_per_s)
    if c.usde_k_s is not None:
        kw["usde_k_s"] = c.usde_k_s
    for gk, gv in dict(c.gains).items():
        if gk not in names or gk in _NOT_GAINS:
            allowed = ", ".join(sorted(names - _NOT_GAINS))
            raise ConfigError(f"{src}: [controller.gains] {gk}: unknown gain (allowed: {allowed})")
        kw[gk] = gv
    envs = list(base.envelopes)
    for i, ch in enumerate(CHANNELS):
        e = plan.envelope.channels.get(ch)
        if e is not None:
            envs[i] = Envelope(e.l_low, e.l_up, e.th0, e.thinf, e.a_per_s)
    kw["envelopes"] = tuple(envs)
    lim = plan.limits
    kw.update(
        tilt_max_rad=math.radians(lim.tilt_max_deg),
        hover_thrust=lim.hover_thrust,
        thr_min=lim.thr_min,
        thr_max=lim.thr_max,
        acc_decouple=lim.acc_decouple,
    )
    try:
        return replace(base, **kw)
    except OffboardError as exc:
        raise ConfigError(f"{src}: [controller]: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{src}: [controller.gains]: {exc}") from None


def make_controller(plan: FlightPlan) -> PositionController:
    """The plan's controller, ready to reset and step (for code that flies a plan without a runner)."""
    return make_position_controller(controller_config(plan))
