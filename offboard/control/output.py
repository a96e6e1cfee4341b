"""Contract 2 (docs/architecture.md): what one control step returns (StepOutput), the protocol every
variant keeps, and the non-finite input guard all variants share (pure).

Non-finite input: a NaN or inf in p, v or the reference never reaches the filters, the critic or the
setpoint: ``step`` returns the last finite setpoint (zero = hover before the first one, and after
``NONFINITE_HOLD_S`` of non-finite input), with ``valid = False``, and leaves the state untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from offboard.control.envelope import Envelope
from offboard.trajectory import RefSample


@dataclass(frozen=True)
class StepOutput:
    accel_sp_ned_mps2: np.ndarray  # (3,) limited, gravity excluded: exactly what is sent to PX4
    accel_raw_ned_mps2: np.ndarray  # (3,) before limiting
    u_d_mps2: np.ndarray  # (3,) feedback term of eq. (6)
    u_star_mps2: np.ndarray  # (3,) optimal term of eq. (6) (zeros for pid)
    e_p_m: np.ndarray  # (3,) p - p_d
    e_v_mps: np.ndarray  # (3,) v - v_d
    lower: np.ndarray  # (6,) envelope lower bounds on [e_p, e_v] at t
    upper: np.ndarray  # (6,) envelope upper bounds
    margin: float  # min over channels of distance to the nearer bound / width; > 0 inside
    inside: bool
    saturated: bool
    delta_hat_mps2: np.ndarray  # (3,) USDE estimate (zeros for pid)
    weights: np.ndarray  # (n,) critic weights (empty for pid)
    lambda_min_N: float  # nan where not applicable
    clip_count: int  # cumulative ln-argument clips
    cost_rate: float  # integrand of the variant's own cost at this step
    valid: bool = True  # False: non-finite input; the setpoint is the held last one (or zero = hover)
    # Optional position and velocity setpoints for PX4's own position controller (a variant that flies PX4's
    # controller sends the reference this way); None: the acceleration alone is the setpoint. No variant
    # here sets them; the compiled variants leave them None (output_of does not fill them).
    pos_sp_ned_m: np.ndarray | None = None  # (3,)
    vel_sp_ned_mps: np.ndarray | None = None  # (3,)


class PositionController(Protocol):
    variant: str

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None: ...

    def restart_envelope(self, t_s: float) -> None:
        """Restart the envelope time (eq. (4)-(5) run on t - t_s from now on), keeping the estimator, critic
        and filter state: a new trajectory segment mid-air, where a reset would drop what was learnt."""
        ...

    def set_envelopes(self, envelopes: tuple[Envelope, ...]) -> None:
        """Fly under these envelopes (px, py, pz, vx, vy, vz) from the next step on, keeping the estimator,
        critic, filter state and the envelope time: the take-off's envelope, then the plan's (the flight
        runner switches them, docs/takeoff.md)."""
        ...

    def set_usde_k(self, usde_k_s: float) -> None:
        """Estimate the disturbance with this USDE filter constant from the next step on, the estimate
        itself continuous (the take-off flies a faster one, docs/takeoff.md); a variant without a USDE
        ignores it."""
        ...

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput: ...


# --- non-finite input guard (all variants) ---------------------------------------------------------------

NONFINITE_HOLD_S = 0.2  # hold the last finite setpoint this long after the last valid step, then zero


def finite_inputs(t_s: float, p: list[float], v: list[float], ref: RefSample) -> bool:
    """True if the time, p, v and the reference are all finite (one sum: NaN and inf propagate into it)."""
    r = ref.p_ned_m.tolist() + ref.v_ned_mps.tolist() + ref.a_ned_mps2.tolist()
    return math.isfinite(t_s + sum(p) + sum(v) + sum(r))


class NonFiniteHold:
    """The output of a step whose input was not finite: the last finite setpoint while the last valid step
    is at most ``NONFINITE_HOLD_S`` old, zero (hover: gravity is excluded) otherwise; ``valid = False``.
    The controller's state is left as it was, so the next finite sample continues from there."""

    def __init__(self) -> None:
        self.last: StepOutput | None = None

    def output(self, t_s: float, t_valid_s: float) -> StepOutput:
        last = self.last
        hold = last is not None and t_s - t_valid_s <= NONFINITE_HOLD_S  # False for a NaN time
        z3 = np.zeros(3)
        if last is None:
            nan6 = np.full(6, math.nan)
            return StepOutput(
                z3,
                z3.copy(),
                z3.copy(),
                z3.copy(),
                np.full(3, math.nan),
                np.full(3, math.nan),
                nan6,
                nan6.copy(),
                math.nan,
                True,
                False,
                z3.copy(),
                np.zeros(0),
                math.nan,
                0,
                math.nan,
                valid=False,
            )
        a = np.array(last.accel_sp_ned_mps2, dtype=float) if hold else z3
        return replace(last, accel_sp_ned_mps2=a, accel_raw_ned_mps2=a.copy(), valid=False)


def output_of(
    buf: np.ndarray, n_weights: int, margin: float, sat: bool, lam: float, clips: int, cost: float
) -> StepOutput:
    """A StepOutput whose arrays are views of ``buf`` in the kernel's O_* layout (kernel/layout.py):
    applied and raw setpoint, u_d, u*, e_p, e_v, lower, upper, delta_hat, then the ``n_weights``
    critic weights."""
    res = object.__new__(StepOutput)  # the frozen dataclass's __init__ costs ~5 us; fill its __dict__
    res.__dict__.update(
        accel_sp_ned_mps2=buf[0:3],
        accel_raw_ned_mps2=buf[3:6],
        u_d_mps2=buf[6:9],
        u_star_mps2=buf[9:12],
        e_p_m=buf[12:15],
        e_v_mps=buf[15:18],
        lower=buf[18:24],
        upper=buf[24:30],
        margin=margin,
        inside=margin > 0.0,
        saturated=sat,
        delta_hat_mps2=buf[30:33],
        weights=buf[33 : 33 + n_weights],
        lambda_min_N=lam,
        clip_count=clips,
        cost_rate=cost,
        valid=True,
    )
    return res
