"""Composition u = u_d + u* (6), the corrected controller, acceleration limits, and Contract 2 (pure).

System (1): x' = f(x) + g(x) u + d(t), lumped delta = f + d unknown, g known. The corrected controller works
on a chain of two rows per axis (paper-notes 2.2), which covers both of the paper's examples:
    x_a' = f_a(x) + B x_b           (un-actuated row: position, or Example 1's x1; B known, f_a known or not)
    x_b' = f_b(x) + g_b(x) u + d    (actuated row: velocity, or Example 1's x2)
Example 2 / the quadrotor: x_a = p, x_b = v, f_a = 0, B = 1, g_b = 1 per axis. Example 1: x_a = x1,
x_b = x2, f_a = -x1 (unknown, estimated by the USDE on row a), B = 1, g_b = cos(2 x1) + 2.

Per axis, one control step (symbols: e_a = x_a - x_ad, e_b = x_b - x_bd, th_* envelope bounds):
1. USDE (usde.py, eq. (7)-(9)): delta_hat_b on row b; on row a too if f_a is unknown (f_a_hat =
   delta_hat_a - B x_b). Estimated error rate  e_a'_hat = f_a_hat + B x_b - x_ad'.
2. Level 1, backstepping virtual velocity (paper-notes 2.2): wanted e_a' = r_a = -K_a e_a - c_a beta_a(e_a),
   beta the normalised barrier gradient (envelope.py) that enforces the envelope (the error-transformation
   idea of Bechlioulis & Rovithakis, IEEE TAC 2008). The command for e_b is
       cmd = (x_ad' - f_a_hat + r_a) / B - x_bd,       x_b_ref = x_bd + cmd,
   and (ppc) cmd is kept inside the e_b envelope with a margin rho of its width, so the virtual velocity
   never asks for an e_b outside its own envelope. cmd' comes from an exactly discretised first-order
   command filter (command-filtered backstepping), so no analytic derivative of the clip is needed.
3. Level 2, eq. (20) with G = g_b^-1 (the printed G = (g'g)' g is a typo, paper-notes 2.1):
       e_s = x_b - x_b_ref,   u_d = G [x_b_ref' - delta_hat_b - K_b e_s - c_b beta_s(e_s)],
   where beta_s is the barrier of the e_b envelope re-centred on cmd (bounds up_b - cmd, cmd - lo_b), so it is
   zero with zero slope at e_s = 0 and only resists leaving the e_b envelope. While cmd is pinned to an edge
   of the e_b envelope, an optional funnel (``fun_a`` > 0) also bounds how far e_b may lag behind it:
   |e_s| < rho_s(t) = (rho_s0 - rho_inf) exp(-fun_a t) + rho_inf on the lagging side (the usual PPC
   treatment of a virtual-control error; Example 2 needs it, flight defaults leave it off).
   Sampled feedback: each level's rate r = -G e (G the secant gain of the linear plus barrier terms) is
   applied as -(1 - exp(-G h)) e / h, the rate that decays e by exactly exp(-G h) over a held sample h,
   capped at exp(-gdt_max) per sample; outside an envelope the barrier is infinite and the cap applies.
   So the barrier's high gain near a bound cannot make the sampled loop overshoot or chatter.
4. Critic (critic.py), sigma = [e_a^2, e_a e_s, e_s^2]: u* = -1/2 R^-1 g_b (W1 e_a + 2 W2 e_s), eq. (35);
   Phi = dsigma [e_a'_hat, e_s'_hat] with e_s'_hat = delta_hat_b + g_b u_applied - x_b_ref' (the estimated
   true error rate, paper-notes 2.2); psi = Q_a e_a^2 + Q_s e_s^2 + R u*^2 + Qc (b(e_a) + b(e_b)), b the
   two-sided barrier >= 0 (paper-notes 3) in place of the printed r_c (24). Weight law normalised and
   bounded (36)-(42).
5. u = u_d + u* (6), limited as PX4 limits acceleration setpoints (tilt, thrust; quadrotor only). Anti-windup:
   the USDE is fed the applied (limited) input, and the critic does not learn on saturated steps.
``wppc`` is the same controller without the PPC term: c_a = c_b = Qc = 0, no clip of cmd, no funnel.

Actuator model (ppc, wppc; paper-notes 3 "estimator told about saturation", extended to lag). PX4 does not
apply an acceleration setpoint at once: it becomes a thrust direction, the attitude loop turns the vehicle
(about 0.15 s), the motors spin up. The USDE (9) takes the lumped disturbance as the part of x_b' that the
input does not explain, delta_hat = F[x_b' - g u] (F the filter 1/(k s + 1)); with u the *command*, the lag
error (u_applied - u_cmd) lands in delta_hat, and since u_d subtracts delta_hat it is fed back: a loop through
the lag, delta_hat = F (1 - L) delta_hat + ..., L = 1/(tau s + 1), whose characteristic polynomial
k tau s^2 + k s + 1 has damping 0.5 sqrt(k/tau) and (with the estimator and link delays on top) only ~60 ms of
delay margin at k = 0.2 s: the +-0.3 m limit cycle seen in hover on sim_bridge with estimator noise. So the
controller carries a first-order model of the response of each axis, per sample of length h with the
limited command w = g_b u_limited held (zero-order hold) and a_m the modelled applied g u:
    (A1) applied(s) = w + (a_m - w) exp(-s/tau),            0 <= s <= h
    (A2) a_m+ = w + (a_m - w) exp(-h/tau)
and the USDE's input filter (8) is integrated exactly over that input (phi = exp(-h/k)):
    (A3) uf+ = uf + (1 - phi)(w - uf) + (a_m - w) tau (exp(-h/tau) - phi) / (tau - k)
    (limit tau -> k: (a_m - w) (h/k) phi). delta_hat = (x_b - xbf)/k - uf as before (9).
The critic's model of e_s' uses the applied input the same way, averaged over the step:
    (A4) e_s'_hat = delta_hat_b + w + (a_m - w) (tau/h)(1 - exp(-h/tau)) - x_b_ref'.
The reference's own acceleration is led through the inverse of the model, so the modelled applied input
follows it without the lag (x_bd'' by a backward difference of x_bd' over the sample, bounded by
FF_LEAD_MAX against a jump in the reference):
    (A5) u_d = G [x_b_ref' + tau x_bd'' - delta_hat_b - K_b e_s - c_b beta_s(e_s)].
Saturation and lag are modelled together: the model is driven by the limited command, so the estimate
neither winds up at the tilt/thrust limits nor sees the lag as a disturbance. tau = 0 gives back the
printed USDE (w applied at once). Identification on sim_bridge (step responses of the applied
acceleration, in process, measured estimate at 50 Hz): horizontal tau = 0.106 s plus 0.043 s dead time
(first-order fit 0.145-0.147 s), vertical 0.010 s; tests/fly/test_actuator_identification.py repeats the
identification and checks the default against it. A model that is slower than the vehicle leaves a small
residual loop of phase-lead character and adds delay margin (linearised axis with K_p = 1, K_v = 1.8:
the delay margin grows from 0.23 s at tau_m = 0.15 to 0.32 s at tau_m = 0.25), so the defaults model
(0.25, 0.25, 0.1) s.

Flight defaults (tuned on sim_bridge, no plan overrides): k = 0.15 s, K_p = 1, K_v = 1.8, c_a = c_b = 0.25,
actuator_tau_s = (0.25, 0.25, 0.1). In-process: hover with default estimator noise, seeds 0-5, 0 envelope
violations, also with 60, 80 and 100 ms of added loop delay; figure-8 with the paper's d_v(t) rms error
0.20 m (was 0.29 m with the plans' former k = 1 s overrides), and still inside its envelope with 80 ms added;
without disturbance the lead (A5) halves the figure-8 and square errors (square rms 0.033 -> 0.020 m).
The offline paper examples (paper.py) have a lag-free plant and set tau = 0.

Flown code: ChainPositionController runs this whole step (three axes, limits, critic, outputs) as one
compiled numba kernel on float64 arrays (kernel.py, which documents the array layout). The functions below
(axis_pre, axis_post, limit_accel, and ReferenceChainController composing them) are the same step in readable
Python, the reference the kernel is tested against (tests/unit/control/test_flown_matches_reference.py);
offline tools (paper.py, Example 1) use them directly.

Non-finite input: a NaN or inf in p, v or the reference never reaches the filters, the critic or the
setpoint: ``step`` returns the last finite setpoint (zero = hover before the first one, and after
``NONFINITE_HOLD_S`` of non-finite input), with ``valid = False``, and leaves the state untouched.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple, Protocol

import numpy as np

from offboard.control import kernel as _k
from offboard.control.critic import (
    ZERO_SYM3,
    ZERO_VEC3,
    Sym3,
    Vec3,
    axis_weight_step,
    sym3_lambda_min,
)
from offboard.control.envelope import CLIP_FRAC, Envelope
from offboard.control.kernel import FF_LEAD_MAX
from offboard.errors import ConfigError
from offboard.trajectory import RefSample

G_MPS2 = 9.80665
VARIANTS = ("ppc", "paper", "wppc", "pid")


# --- Contract 2 -----------------------------------------------------------------------------------------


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


class PositionController(Protocol):
    variant: str

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None: ...

    def restart_envelope(self, t_s: float) -> None:
        """Restart the envelope time (eq. (4)-(5) run on t - t_s from now on), keeping the estimator, critic
        and filter state: a new trajectory segment mid-air, where a reset would drop what was learnt."""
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
    """A StepOutput whose arrays are views of ``buf`` in the kernel's O_* layout (kernel.py): applied and
    raw setpoint, u_d, u*, e_p, e_v, lower, upper, delta_hat, then ``n_weights`` critic weights."""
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

def _env_tuple(value: object, name: str) -> tuple[Envelope, ...]:
    if (
        not isinstance(value, tuple | list)
        or len(value) != 6
        or not all(isinstance(e, Envelope) for e in value)
    ):
        raise ConfigError(f"{name} must be 6 Envelope values (px, py, pz, vx, vy, vz)")
    return tuple(value)


def _f3(value: object, name: str, zero_ok: bool = False) -> tuple[float, float, float]:
    what = "non-negative" if zero_ok else "positive"
    if isinstance(value, int | float):
        t: tuple[float, ...] = (float(value),) * 3
    elif isinstance(value, tuple | list):
        t = tuple(float(v) for v in value)
    else:
        raise ConfigError(f"{name} must be 3 {what} numbers, got {value!r}")
    if len(t) != 3 or not all(math.isfinite(v) and (v >= 0 if zero_ok else v > 0) for v in t):
        raise ConfigError(f"{name} must be 3 {what} numbers, got {value!r}")
    return t[0], t[1], t[2]


# Safe defaults for a ~2 kg quadrotor at 50 Hz: the position envelope starts at 3 m and shrinks to 0.5 m
# within ~3 s, the velocity envelope from 4 m/s to 1.5 m/s. Plan files override them.
DEFAULT_ENVELOPES: tuple[Envelope, ...] = (
    Envelope(1.0, 1.0, 3.0, 0.5, 1.0),
    Envelope(1.0, 1.0, 3.0, 0.5, 1.0),
    Envelope(1.0, 1.0, 3.0, 0.5, 1.0),
    Envelope(1.0, 1.0, 4.0, 1.5, 1.0),
    Envelope(1.0, 1.0, 4.0, 1.5, 1.0),
    Envelope(1.0, 1.0, 4.0, 1.5, 1.0),
)


@dataclass(frozen=True)
class PositionControllerConfig:
    """Gains, envelopes and limits of the quadrotor position controller (all variants)."""

    variant: str = "ppc"
    envelopes: tuple[Envelope, ...] = DEFAULT_ENVELOPES  # px, py, pz, vx, vy, vz
    # corrected controller (ppc / wppc)
    k_p: tuple[float, float, float] = (1.0, 1.0, 1.0)  # K_a, 1/s
    k_v: tuple[float, float, float] = (1.8, 1.8, 1.8)  # K_b, 1/s
    # USDE filter time constant k, s (7.5 periods at 50 Hz). With the actuator model below, the lag no longer
    # closes a loop through the estimate, and k sets the trade between disturbance rejection and delay
    # margin (tuning on sim_bridge: module docstring, "Flight defaults").
    usde_k_s: float = 0.15
    # First-order model of the vehicle's response from the acceleration setpoint to the applied acceleration
    # (x, y, z), s; 0 disables it (the USDE then takes the command as applied, as the paper does). Identified
    # on sim_bridge: 0.15 s horizontal, 0.01 s vertical; the defaults deliberately model more lag (module
    # docstring, "Actuator model"), which buys delay margin.
    actuator_tau_s: tuple[float, float, float] = (0.25, 0.25, 0.1)
    cmd_filter_s: float = 0.05  # command-filter time constant for the virtual-velocity derivative, s
    barrier_gain_p: float = 0.25  # c_a, 1/s (slope of the barrier feedback at e = 0)
    barrier_gain_v: float = 0.25  # c_b, 1/s
    # caps on each level's secant gain G = -rate/e (linear plus barrier, also outside an envelope), 1/s
    barrier_max_gain_p: float = math.inf
    barrier_max_gain_v: float = math.inf
    virtual_margin: float = 0.03  # rho: keep cmd this fraction of the e_v envelope width inside it
    q_p: float = 1.0
    q_v: float = 1.0
    r: float = 1.0
    qc: float = 1.0
    critic_ell: float = 1.0  # ell, 1/s
    critic_ups: float = 5.0  # Upsilon
    weight_max: float = 20.0  # box |W_i| <= weight_max (square terms >= 0)
    learn_dt_max_s: float = 0.1  # longer gaps are not learnt from
    funnel_rate: float = 0.0  # ppc: funnel on the virtual-velocity error e_s, 1/s (0: off)
    funnel_inf: float = 0.3  # its final half-width, m/s
    funnel_pad: float = 0.5  # its initial half-width beyond |e_s(0)|, m/s
    max_decay_per_sample: float = 0.5  # feedback decays an error by at most exp(-this) per sample
    nominal_dt_s: float = 0.02  # sample period assumed on the first step after reset (50 Hz)
    # paper-literal variant (eq. (20), (35)-(42) with e = [e_p, e_v])
    paper_ups: float = 2.0
    paper_ell: float = 5.0
    # PX4-style cascade (pid); PX4 defaults
    mpc_xy_p: float = 0.95
    mpc_z_p: float = 1.0
    mpc_xy_vel_p_acc: float = 1.8
    mpc_xy_vel_i_acc: float = 0.4
    mpc_xy_vel_d_acc: float = 0.2
    mpc_z_vel_p_acc: float = 4.0
    mpc_z_vel_i_acc: float = 2.0
    mpc_z_vel_d_acc: float = 0.0
    mpc_xy_vel_max_mps: float = 12.0
    mpc_z_vel_max_up_mps: float = 3.0
    mpc_z_vel_max_dn_mps: float = 1.5
    vel_dot_filter_s: float = 0.02  # first-order filter on the velocity derivative (D term), s
    # acceleration limits the way PX4 applies them (mc_pos_control PositionControl::_accelerationControl)
    limits_enabled: bool = True
    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    hover_thrust: float = 0.5  # MPC_THR_HOVER
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    g_mps2: float = G_MPS2
    acc_decouple: bool = True  # MPC_ACC_DECOUPLE

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(
                f"controller variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}"
            )
        object.__setattr__(self, "envelopes", _env_tuple(self.envelopes, "envelopes"))
        object.__setattr__(self, "k_p", _f3(self.k_p, "k_p"))
        object.__setattr__(self, "k_v", _f3(self.k_v, "k_v"))
        object.__setattr__(self, "actuator_tau_s", _f3(self.actuator_tau_s, "actuator_tau_s", zero_ok=True))
        for name in (
            "usde_k_s",
            "cmd_filter_s",
            "r",
            "critic_ell",
            "critic_ups",
            "weight_max",
            "paper_ups",
            "paper_ell",
            "learn_dt_max_s",
            "hover_thrust",
            "thr_max",
            "g_mps2",
            "vel_dot_filter_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"controller {name} must be > 0, got {v!r}")
        for name in ("barrier_gain_p", "barrier_gain_v", "q_p", "q_v", "qc", "thr_min", "thr_xy_margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"controller {name} must be >= 0, got {v!r}")
        for name in ("barrier_max_gain_p", "barrier_max_gain_v"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and v == v):
                raise ConfigError(f"controller {name} must be > 0 (inf: no cap), got {v!r}")
        if not 0.0 < self.virtual_margin < 0.5:
            raise ConfigError(f"controller virtual_margin must be in (0, 0.5), got {self.virtual_margin!r}")
        for name in ("funnel_inf", "max_decay_per_sample", "nominal_dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"controller {name} must be > 0, got {v!r}")
        for name in ("funnel_rate", "funnel_pad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"controller {name} must be >= 0, got {v!r}")
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise ConfigError(f"controller tilt_max_rad must be in (0, pi/2), got {self.tilt_max_rad!r}")
        if not self.thr_min < self.hover_thrust < self.thr_max:
            raise ConfigError("controller thrust limits need thr_min < hover_thrust < thr_max")


def make_position_controller(cfg: PositionControllerConfig) -> PositionController:
    """The quadrotor position controller of ``cfg.variant`` (Contract 2)."""
    from offboard.control import baselines

    return baselines.make(cfg)


# --- acceleration limits (PX4 mc_pos_control) -----------------------------------------------------------


@dataclass(frozen=True)
class AccelLimits:
    tilt_max_rad: float = math.radians(45.0)
    hover_thrust: float = 0.5
    thr_min: float = 0.12
    thr_max: float = 1.0
    thr_xy_margin: float = 0.3
    g_mps2: float = G_MPS2
    decouple: bool = True

    @staticmethod
    def of(cfg: PositionControllerConfig) -> AccelLimits:
        return AccelLimits(
            cfg.tilt_max_rad,
            cfg.hover_thrust,
            cfg.thr_min,
            cfg.thr_max,
            cfg.thr_xy_margin,
            cfg.g_mps2,
            cfg.acc_decouple,
        )


def limit_accel(ax: float, ay: float, az: float, lim: AccelLimits) -> tuple[float, float, float, bool]:
    """The setpoint PX4 would not alter: tilt limit, minimum and maximum collective thrust with the
    horizontal margin, as in PositionControl::_accelerationControl / _velocityControl. NED, gravity excluded.
    Returns (ax, ay, az, saturated)."""
    g, th = lim.g_mps2, lim.hover_thrust
    ax0, ay0, az0 = ax, ay, az
    # thrust direction body_z ~ (-ax, -ay, g) (MPC_ACC_DECOUPLE=1) or (-ax, -ay, g - az)
    zs = g if lim.decouple else g - az
    if zs <= 1e-6:  # asked for more than free fall: the thrust cannot point down
        zs = 1e-6
    axy = math.hypot(ax, ay)
    xy_max = math.tan(lim.tilt_max_rad) * zs
    if axy > xy_max:  # limitTilt
        sc = xy_max / axy
        ax, ay, axy = ax * sc, ay * sc, xy_max
    norm = math.sqrt(axy * axy + zs * zs)
    bzx, bzy, bzz = -ax / norm, -ay / norm, zs / norm
    collective = min((az * th / g - th) / bzz, -lim.thr_min)
    tx, ty, tz = bzx * collective, bzy * collective, bzz * collective
    # prioritise vertical thrust while keeping a horizontal margin (MPC_THR_XY_MARG)
    txy = math.hypot(tx, ty)
    alloc = min(txy, lim.thr_xy_margin)
    tz = max(tz, -math.sqrt(max(lim.thr_max * lim.thr_max - alloc * alloc, 0.0)))
    txy_max = math.sqrt(max(lim.thr_max * lim.thr_max - tz * tz, 0.0))
    if txy > txy_max:
        sc = txy_max / txy
        tx, ty = tx * sc, ty * sc
    # the acceleration setpoint that produces exactly this thrust
    if lim.decouple:
        ax, ay = -g * tx / tz, -g * ty / tz
    else:
        ax, ay = tx * g / th, ty * g / th
    az = g * (tz / th + 1.0)
    sat = abs(ax - ax0) + abs(ay - ay0) + abs(az - az0) > 1e-9 * (1.0 + abs(ax0) + abs(ay0) + abs(az0))
    if not sat:
        return ax0, ay0, az0, False
    return ax, ay, az, True


# --- the corrected chain controller, one axis, plain floats --------------------------------------------


class AxisParams(NamedTuple):
    env_a: Envelope
    env_b: Envelope
    k_a: float
    k_b: float
    k_usde: float
    tau_cmd: float
    c_a: float  # barrier feedback gains (0 for wppc)
    c_b: float
    rho: float  # virtual-control margin in the e_b envelope; < 0: no clip (wppc)
    q_a: float
    q_s: float
    r: float
    qc: float  # barrier cost weight (0 for wppc)
    ell: float
    ups: float
    w_lo: Vec3
    w_hi: Vec3
    known_chain: bool  # f_a = 0 exactly (quadrotor: p' = v)
    b: float  # coupling B
    learn_dt_max_s: float
    fun_a: float = 0.0  # internal funnel on e_s (ppc): rate 1/s, 0 disables
    fun_inf: float = 0.1  # its final half-width
    fun_pad: float = 0.5  # its initial half-width beyond |e_s(0)|
    gdt_max: float = 0.5  # sampled feedback: at most a decay of exp(-gdt_max) per sample
    dt_nominal: float = 0.02  # sample period assumed when dt <= 0 (first step after reset)
    tau_act: float = 0.0  # actuator model: applied g u follows the command with this time constant, s
    gmax_a: float = math.inf  # cap on the secant gain of level 1 (linear + barrier), 1/s
    gmax_b: float = math.inf  # cap on the secant gain of level 2, 1/s


class AxisState(NamedTuple):
    xa: float  # last samples (for the first-order-hold USDE)
    xb: float
    xaf: float  # USDE filters
    xbf: float
    uf: float
    gu: float  # g_b u applied over the coming step
    cmd: float  # last virtual command and its filter state (nan: not initialised)
    cmdf: float
    n: Sym3
    s: Vec3
    w: Vec3
    clips: int
    fun0: float = math.nan  # initial half-width of the e_s funnel (set on the first step)
    am: float = 0.0  # modelled applied g u at the last sample (actuator model; = gu when tau_act = 0)
    adp: float = math.nan  # x_bd' at the last sample (feed-forward lead, eq. (A5)); nan: none yet


_new_tuple = tuple.__new__  # builds a NamedTuple from a plain tuple without its Python-level __new__


def axis_reset(xa: float, xb: float) -> AxisState:
    """Filter state at reset: xf = x, uf = 0 (paper-notes 2.8), critic W0 = 0, N(0) = S(0) = 0."""
    return AxisState(xa, xb, xa, xb, 0.0, 0.0, math.nan, math.nan, ZERO_SYM3, ZERO_VEC3, ZERO_VEC3, 0)


class AxisPre(NamedTuple):
    """Intermediate values of one axis step, before the input is limited."""

    e_a: float
    e_b: float
    e_s: float
    de_a: float
    xb_ref_dot: float
    dh_b: float
    u_d: float
    u_star: float
    lo_a: float
    up_a: float
    lo_b: float
    up_b: float
    xaf: float
    xbf: float
    uf: float
    cmd: float
    cmdf: float
    clips: int
    fun0: float
    am: float
    adp: float


# Sampled feedback (inlined in axis_pre as "exact rate"): Sampled form of the feedback e' = rate = -G e (G
# = -rate/e >= 0, the secant gain of the linear plus barrier terms): the rate that makes e decay by exactly
# exp(-G dt) over a held step. Equal to ``rate`` for G dt << 1, capped at a decay of exp(-gdt_max) per
# sample, so high barrier gains near a bound cannot make the sampled loop overshoot or chatter.


def axis_pre(
    p: AxisParams,
    st: AxisState,
    t_env: float,
    dt: float,
    xa: float,
    xb: float,
    xad: float,
    xad_dot: float,
    xbd: float,
    xbd_dot: float,
    g_b: float,
) -> AxisPre:
    """Steps 1-4 of the module docstring up to u = u_d + u* (before limiting)."""
    ea_env, eb_env = p.env_a, p.env_b
    te = t_env if t_env > 0.0 else 0.0
    th_a = (ea_env.th0 - ea_env.thinf) * math.exp(-ea_env.a * te) + ea_env.thinf  # eq. (4)-(5)
    th_b = (eb_env.th0 - eb_env.thinf) * math.exp(-eb_env.a * te) + eb_env.thinf
    tl_a, tu_a = ea_env.l_low * th_a, ea_env.l_up * th_a
    tl_b, tu_b = eb_env.l_low * th_b, eb_env.l_up * th_b
    e_a = xa - xad
    e_b = xb - xbd
    clips = st.clips
    k = p.k_usde
    h = dt if dt > 0.0 else p.dt_nominal  # the hold the feedback is designed for (first step: nominal)
    # 1. USDE, eq. (7)-(9), exact discretisation (usde.py: first-order hold on x, zero-order hold on g u)
    # with the actuator model (tau_act > 0), uf filters the modelled applied input, eq. (A1)-(A3) of the
    # module docstring, instead of the command
    am = st.am
    if dt > 0.0:
        phi = math.exp(-dt / k)
        xbf = xb - k * (1.0 - phi) * (xb - st.xb) / dt + phi * (st.xbf - st.xb)
        gu = st.gu
        uf = st.uf + (1.0 - phi) * (gu - st.uf)
        tau = p.tau_act
        if tau > 0.0:
            c = am - gu  # applied g u = gu + c exp(-s/tau) over the step, eq. (A1)
            pa = math.exp(-dt / tau)
            if abs(tau - k) > 1e-6 * k:  # eq. (A3): the exact response of the uf filter to it
                uf += c * tau * (pa - phi) / (tau - k)
            else:  # the limit tau -> k
                uf += c * dt / k * phi
            am = gu + c * pa  # eq. (A2)
        else:
            am = gu
        dh_b = (xb - xbf) / k - uf
    else:
        xbf, uf = st.xbf, st.uf
        dh_b = (st.xb - xbf) / k - uf
    if p.known_chain:
        xaf = st.xaf
        fa_hat = 0.0
    else:
        if dt > 0.0:
            xaf = xa - k * (1.0 - phi) * (xa - st.xa) / dt + phi * (st.xaf - st.xa)
            dh_a = (xa - xaf) / k
        else:
            xaf = st.xaf
            dh_a = (st.xa - xaf) / k
        fa_hat = dh_a - p.b * xb
    de_a = fa_hat + p.b * xb - xad_dot
    # 2. level 1: virtual velocity
    gdt_max = p.gdt_max
    gcap = p.gmax_a * h
    if gcap < gdt_max:
        gdt_max = gcap
    r_a = -p.k_a * e_a
    if p.c_a > 0.0:
        # beta(e_a) = b'(e_a) / b''(0), the normalised barrier gradient (envelope.barrier_feedback, inlined)
        d = CLIP_FRAC * (tu_a + tl_a)
        if e_a > tu_a - d or e_a < d - tl_a:  # outside: the barrier is infinite; fastest allowed decay
            clips += 1
            r_a = -gdt_max / h * e_a
        else:
            grad = e_a / (tu_a * (tu_a - e_a)) + e_a / (tl_a * (tl_a + e_a))
            r_a -= p.c_a * grad / (1.0 / (tu_a * tu_a) + 1.0 / (tl_a * tl_a))
    if e_a != 0.0:  # _exact_rate, inlined
        gdt = -r_a / e_a * h
        if gdt >= 1e-6:
            r_a = -(1.0 - math.exp(-(gdt if gdt < gdt_max else gdt_max))) / h * e_a
    cmd = (xad_dot - fa_hat + r_a) / p.b - xbd
    pinned = 0  # +1 / -1: cmd held at the upper / lower edge of the e_b envelope
    if p.rho >= 0.0:
        w = p.rho * (tu_b + tl_b)
        lo, hi = w - tl_b, tu_b - w
        if cmd < lo:
            cmd, pinned = lo, -1
        elif cmd > hi:
            cmd, pinned = hi, 1
    # command filter (exact, first-order hold): dcmd -> cmd'
    if st.cmdf != st.cmdf:  # nan: first step after reset
        cmdf, dcmd = cmd, 0.0
    elif dt > 0.0:
        fphi = math.exp(-dt / p.tau_cmd)
        cmdf = cmd - p.tau_cmd * (1.0 - fphi) * (cmd - st.cmd) / dt + fphi * (st.cmdf - st.cmd)
        dcmd = (cmd - cmdf) / p.tau_cmd
    else:
        cmd, cmdf = st.cmd, st.cmdf
        dcmd = (cmd - cmdf) / p.tau_cmd
    xb_ref_dot = xbd_dot + dcmd
    # 3. level 2, eq. (20)
    e_s = e_b - cmd
    gdt_max = p.gdt_max
    gcap = p.gmax_b * h
    if gcap < gdt_max:
        gdt_max = gcap
    r_b = -p.k_b * e_s
    fun0 = st.fun0
    if p.c_b > 0.0:
        # barrier on the e_b envelope re-centred on cmd, intersected (fun_a > 0) with a funnel
        # |e_s| < rho_s(t) = (rho_s0 - rho_inf) exp(-fun_a t) + rho_inf, the standard PPC treatment of the
        # virtual-control error: it supplies the gain the shrinking envelopes need, only when needed.
        tl2, tu2 = cmd + tl_b, tu_b - cmd
        if p.fun_a > 0.0:
            if fun0 != fun0:
                fun0 = max(abs(e_s) + p.fun_pad, p.fun_inf)
            rho_s = (fun0 - p.fun_inf) * math.exp(-p.fun_a * te) + p.fun_inf
            if pinned > 0 and rho_s < tl2:  # e_b must not lag below a command pinned at the top
                tl2 = rho_s
            elif pinned < 0 and rho_s < tu2:
                tu2 = rho_s
        d = CLIP_FRAC * (tu2 + tl2)
        if e_s > tu2 - d or e_s < d - tl2:
            clips += 1
            r_b = -gdt_max / h * e_s
        else:
            grad = e_s / (tu2 * (tu2 - e_s)) + e_s / (tl2 * (tl2 + e_s))
            r_b -= p.c_b * grad / (1.0 / (tu2 * tu2) + 1.0 / (tl2 * tl2))
    if e_s != 0.0:
        gdt = -r_b / e_s * h
        if gdt >= 1e-6:
            r_b = -(1.0 - math.exp(-(gdt if gdt < gdt_max else gdt_max))) / h * e_s
    # feed-forward through the actuator model, eq. (A5): the reference acceleration led by tau
    lead = 0.0
    if p.tau_act > 0.0 and dt > 0.0 and st.adp == st.adp:
        lead = p.tau_act * (xbd_dot - st.adp) / dt
        if lead > FF_LEAD_MAX:
            lead = FF_LEAD_MAX
        elif lead < -FF_LEAD_MAX:
            lead = -FF_LEAD_MAX
    u_d = (xb_ref_dot + lead - dh_b + r_b) / g_b
    # 4. optimal term, eq. (35)
    wts = st.w
    u_star = -0.5 * g_b / p.r * (wts[1] * e_a + 2.0 * wts[2] * e_s)  # critic.axis_policy, inlined
    return _new_tuple(  # AxisPre(...) without the slow NamedTuple __new__ (hot path)
        AxisPre,
        (
            e_a,
            e_b,
            e_s,
            de_a,
            xb_ref_dot,
            dh_b,
            u_d,
            u_star,
            -tl_a,
            tu_a,
            -tl_b,
            tu_b,
            xaf,
            xbf,
            uf,
            cmd,
            cmdf,
            clips,
            fun0,
            am,
            xbd_dot if dt > 0.0 else st.adp,
        ),
    )


def axis_post(
    p: AxisParams,
    st: AxisState,
    pre: AxisPre,
    dt: float,
    xa: float,
    xb: float,
    u_applied: float,
    g_b: float,
    learn: bool,
) -> tuple[AxisState, float]:
    """Critic update with the applied input; returns (new state, psi = the cost rate)."""
    gu = g_b * u_applied
    e_a, e_s = pre.e_a, pre.e_s
    psi = p.q_a * e_a * e_a + p.q_s * e_s * e_s + p.r * pre.u_star * pre.u_star  # eq. (22)-(23)
    clips = pre.clips
    if p.qc > 0.0:  # two-sided barrier b >= 0 in place of r_c (24) (envelope.barrier, inlined)
        e, tl, tu = e_a, -pre.lo_a, pre.up_a
        d = CLIP_FRAC * (tu + tl)
        if e > tu - d:
            e, clips = tu - d, clips + 1
        elif e < d - tl:
            e, clips = d - tl, clips + 1
        b = -math.log1p(-e / tu) - math.log1p(e / tl) - e * (1.0 / tu - 1.0 / tl)
        e, tl, tu = pre.e_b, -pre.lo_b, pre.up_b
        d = CLIP_FRAC * (tu + tl)
        if e > tu - d:
            e, clips = tu - d, clips + 1
        elif e < d - tl:
            e, clips = d - tl, clips + 1
        b += -math.log1p(-e / tu) - math.log1p(e / tl) - e * (1.0 / tu - 1.0 / tl)
        psi += p.qc * b
    n, s, w = st.n, st.s, st.w
    if learn and 0.0 < dt <= p.learn_dt_max_s:
        tau = p.tau_act  # the modelled applied g u, averaged over the coming step, eq. (A4)
        ga = gu + (pre.am - gu) * tau / dt * -math.expm1(-dt / tau) if tau > 0.0 else gu
        de_s = pre.dh_b + ga - pre.xb_ref_dot  # estimated e_s'
        de_a = pre.de_a
        phi = (2.0 * e_a * de_a, de_a * e_s + e_a * de_s, 2.0 * e_s * de_s)  # eq. (36), critic.axis_phi
        n, s, w = axis_weight_step(n, s, w, phi, psi, dt, p.ell, p.ups, p.w_lo, p.w_hi)
    if dt > 0.0 or st.cmdf != st.cmdf:
        new = _new_tuple(
            AxisState,
            (
                xa,
                xb,
                pre.xaf,
                pre.xbf,
                pre.uf,
                gu,
                pre.cmd,
                pre.cmdf,
                n,
                s,
                w,
                clips,
                pre.fun0,
                pre.am,
                pre.adp,
            ),
        )
    else:  # hold: keep the sample the filters describe
        new = st._replace(gu=gu, n=n, s=s, w=w, clips=clips, cmd=pre.cmd, cmdf=pre.cmdf, fun0=pre.fun0)
    return new, psi


def axis_params_from(cfg: PositionControllerConfig, axis: int, ppc: bool) -> AxisParams:
    wm = cfg.weight_max
    return AxisParams(
        env_a=cfg.envelopes[axis],
        env_b=cfg.envelopes[axis + 3],
        k_a=cfg.k_p[axis],
        k_b=cfg.k_v[axis],
        k_usde=cfg.usde_k_s,
        tau_cmd=cfg.cmd_filter_s,
        c_a=cfg.barrier_gain_p if ppc else 0.0,
        c_b=cfg.barrier_gain_v if ppc else 0.0,
        rho=cfg.virtual_margin if ppc else -1.0,
        q_a=cfg.q_p,
        q_s=cfg.q_v,
        r=cfg.r,
        qc=cfg.qc if ppc else 0.0,
        ell=cfg.critic_ell,
        ups=cfg.critic_ups,
        w_lo=(0.0, -wm, 0.0),
        w_hi=(wm, wm, wm),
        known_chain=True,
        b=1.0,
        learn_dt_max_s=cfg.learn_dt_max_s,
        fun_a=cfg.funnel_rate if ppc else 0.0,
        fun_inf=cfg.funnel_inf,
        fun_pad=cfg.funnel_pad,
        gdt_max=cfg.max_decay_per_sample,
        dt_nominal=cfg.nominal_dt_s,
        tau_act=cfg.actuator_tau_s[axis],
        gmax_a=cfg.barrier_max_gain_p,
        gmax_b=cfg.barrier_max_gain_v,
    )


# --- Contract 2 wrapper: the corrected quadrotor controller (ppc / wppc) -------------------------------

# Packing between the readable NamedTuples and the kernel's float64 arrays (kernel.py documents the layout).


def axis_params_values(p: AxisParams) -> list[float]:
    """AxisParams as one axis block of the kernel's ``par`` (kernel.P_*)."""
    v = [0.0] * _k.NPA
    ea, eb = p.env_a, p.env_b
    v[_k.P_EA_LLOW : _k.P_EA_A + 1] = [ea.l_low, ea.l_up, ea.th0, ea.thinf, ea.a]
    v[_k.P_EB_LLOW : _k.P_EB_A + 1] = [eb.l_low, eb.l_up, eb.th0, eb.thinf, eb.a]
    v[_k.P_K_A : _k.P_UPS + 1] = [
        p.k_a, p.k_b, p.k_usde, p.tau_cmd, p.c_a, p.c_b, p.rho, p.q_a, p.q_s, p.r, p.qc, p.ell, p.ups,
    ]  # fmt: skip
    v[_k.P_W_LO : _k.P_W_LO + 3] = p.w_lo
    v[_k.P_W_HI : _k.P_W_HI + 3] = p.w_hi
    v[_k.P_KNOWN : _k.P_GMAX_B + 1] = [
        1.0 if p.known_chain else 0.0, p.b, p.learn_dt_max_s, p.fun_a, p.fun_inf, p.fun_pad, p.gdt_max,
        p.dt_nominal, p.tau_act, p.gmax_a, p.gmax_b,
    ]  # fmt: skip
    v[_k.P_CLIP] = CLIP_FRAC
    v[_k.P_FFMAX] = FF_LEAD_MAX
    return [float(x) for x in v]


def limits_values(lim: AccelLimits | None) -> list[float]:
    """AccelLimits (None: off) as the controller-level block of the kernel's ``par`` (kernel.L_*)."""
    if lim is None:
        return [0.0, math.radians(45.0), 0.5, 0.12, 1.0, 0.3, G_MPS2, 1.0]
    v = [1.0, lim.tilt_max_rad, lim.hover_thrust, lim.thr_min, lim.thr_max, lim.thr_xy_margin, lim.g_mps2]
    return [float(x) for x in v] + [1.0 if lim.decouple else 0.0]


def axis_state_values(s: AxisState) -> list[float]:
    """AxisState as one axis block of the kernel's ``st`` (kernel.X_*, the AxisState fields in order)."""
    return [float(x) for x in (s.xa, s.xb, s.xaf, s.xbf, s.uf, s.gu, s.cmd, s.cmdf, *s.n, *s.s, *s.w)] + [
        float(s.clips),
        float(s.fun0),
        float(s.am),
        float(s.adp),
    ]


def axis_state_of(st: np.ndarray, so: int) -> AxisState:
    """The AxisState stored at st[so : so + kernel.NST]."""
    v = st[so : so + _k.NST].tolist()
    n0, n1, n2, n3, n4, n5 = v[_k.X_N : _k.X_S]
    s0, s1, s2 = v[_k.X_S : _k.X_W]
    w0, w1, w2 = v[_k.X_W : _k.X_CLIPS]
    return AxisState(
        v[_k.X_XA],
        v[_k.X_XB],
        v[_k.X_XAF],
        v[_k.X_XBF],
        v[_k.X_UF],
        v[_k.X_GU],
        v[_k.X_CMD],
        v[_k.X_CMDF],
        (n0, n1, n2, n3, n4, n5),
        (s0, s1, s2),
        (w0, w1, w2),
        int(v[_k.X_CLIPS]),
        v[_k.X_FUN0],
        v[_k.X_AM],
        v[_k.X_ADP],
    )


def axis_pre_of(pre: np.ndarray, qo: int = 0) -> AxisPre:
    """The AxisPre stored at pre[qo : qo + kernel.NPRE]."""
    v = pre[qo : qo + _k.NPRE].tolist()
    v[_k.Q_CLIPS] = int(v[_k.Q_CLIPS])
    return AxisPre(*v)


def axis_pre_flown(
    p: AxisParams,
    st: AxisState,
    t_env: float,
    dt: float,
    xa: float,
    xb: float,
    xad: float,
    xad_dot: float,
    xbd: float,
    xbd_dot: float,
    g_b: float,
) -> AxisPre:
    """axis_pre computed by the flown kernel (kernel.axis_pre_flown: the 3-axis step's inner function)."""
    pre = np.empty(_k.NPRE)
    _k.axis_pre_flown(
        np.array(axis_params_values(p)),
        0,
        np.array(axis_state_values(st)),
        0,
        pre,
        float(t_env),
        float(dt),
        float(xa),
        float(xb),
        float(xad),
        float(xad_dot),
        float(xbd),
        float(xbd_dot),
        float(g_b),
    )
    return axis_pre_of(pre)


def axis_post_flown(
    p: AxisParams,
    st: AxisState,
    pre: AxisPre,
    dt: float,
    xa: float,
    xb: float,
    u_applied: float,
    g_b: float,
    learn: bool,
) -> tuple[AxisState, float]:
    """axis_post computed by the flown kernel (kernel.axis_post_flown): (new state, psi)."""
    s = np.array(axis_state_values(st))
    psi = _k.axis_post_flown(
        np.array(axis_params_values(p)),
        0,
        s,
        0,
        np.array([float(x) for x in pre]),
        float(dt),
        float(xa),
        float(xb),
        float(u_applied),
        float(g_b),
        bool(learn),
    )
    return axis_state_of(s, 0), float(psi)


def _as_vec3(x: object) -> np.ndarray:
    return np.array(x, dtype=np.float64).reshape(-1)  # a fresh, writable, C-contiguous float64 copy


class KernelController:
    """What the compiled controllers share (ChainPositionController, baselines.PidPositionController): the
    parameter and state arrays, the kernel call (odd inputs converted, never compiled anew), its return
    codes, the non-finite hold and the StepOutput over the kernel's buffer. Subclasses set ``_par``,
    ``_st``, ``_kernel``, ``_out_size`` and ``_n_weights``, and may override ``_cost``."""

    _par: np.ndarray
    _st: np.ndarray
    _kernel: Callable[..., tuple[int, float, float, int, float, bool]]
    _out_size: int
    _n_weights: int
    _hold: NonFiniteHold

    def restart_envelope(self, t_s: float) -> None:
        self._st[_k.S_T0] = float(t_s)

    def _cost(self, out: np.ndarray, cost: float) -> float:
        """The cost rate StepOutput reports (the kernel's own by default)."""
        return cost

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput:
        out = np.empty(self._out_size)
        pd, vd, ad = ref.p_ned_m, ref.v_ned_mps, ref.a_ned_mps2
        try:
            code, margin, lam, clips, cost, sat = self._kernel(
                t_s, p_ned_m, v_ned_mps, pd, vd, ad, self._par, self._st, out
            )
        except TypeError:  # not float64 C-contiguous arrays (or t not a real number): convert, never compile
            vecs = (_as_vec3(a) for a in (p_ned_m, v_ned_mps, pd, vd, ad))
            code, margin, lam, clips, cost, sat = self._kernel(float(t_s), *vecs, self._par, self._st, out)
        if code != _k.STEP_OK:
            if code == _k.STEP_NONFINITE:
                return self._hold.output(float(t_s), float(self._st[_k.S_TPREV]))
            if code == _k.STEP_BAD_SHAPE:
                raise ValueError("p, v and the reference p, v, a must be 3-vectors")
            self._hold = NonFiniteHold()  # STEP_RESET: the first step reset the controller, as reset() does
        res = output_of(out, self._n_weights, margin, sat, lam, clips, self._cost(out, cost))
        self._hold.last = res
        return res


class ChainPositionController(KernelController):
    """ppc (default) and wppc for the quadrotor position loop: three chain axes, PX4 limits. The step runs
    the compiled kernel (kernel.py) on float64 arrays; ReferenceChainController is the same in Python."""

    def __init__(self, cfg: PositionControllerConfig) -> None:
        if cfg.variant not in ("ppc", "wppc"):
            raise ConfigError(f"ChainPositionController runs ppc or wppc, not {cfg.variant!r}")
        self.variant = cfg.variant
        self.cfg = cfg
        ppc = cfg.variant == "ppc"
        self._params = tuple(axis_params_from(cfg, i, ppc) for i in range(3))
        self._limits = AccelLimits.of(cfg) if cfg.limits_enabled else None
        par = limits_values(self._limits)
        for p in self._params:
            par += axis_params_values(p)
        self._par = np.array(par)
        st = [0.0, math.nan]  # t0, t_prev (nan: not reset yet; the first step resets)
        for _ in range(3):
            st += axis_state_values(axis_reset(0.0, 0.0))
        self._st = np.array(st)
        self._kernel = _k.step_kernel()  # compiled or loaded from the cache now, not on a flight's first step
        self._out_size = _k.OUT_SIZE
        self._n_weights = 9  # three axes of [W1, W2, W3]
        self._hold = NonFiniteHold()

    @property
    def states(self) -> tuple[AxisState, ...]:
        """A snapshot of the three axes' state (AxisState, as ReferenceChainController keeps it)."""
        return tuple(axis_state_of(self._st, _k.SAX + i * _k.NST) for i in range(3))

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        t = float(t_s)
        st = [t, t]
        for i in range(3):
            st += axis_state_values(axis_reset(float(p_ned_m[i]), float(v_ned_mps[i])))
        self._st[:] = st
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint


class ReferenceChainController:
    """The readable reference of ChainPositionController in pure Python (axis_pre -> limit_accel -> axis_post
    per step), the same interface and outputs; tests compare the flown kernel against it."""

    def __init__(self, cfg: PositionControllerConfig) -> None:
        if cfg.variant not in ("ppc", "wppc"):
            raise ConfigError(f"ReferenceChainController runs ppc or wppc, not {cfg.variant!r}")
        self.variant = cfg.variant
        self.cfg = cfg
        ppc = cfg.variant == "ppc"
        self._params = tuple(axis_params_from(cfg, i, ppc) for i in range(3))
        self._limits = AccelLimits.of(cfg) if cfg.limits_enabled else None
        self._t0 = 0.0
        self._t_prev = math.nan
        self._states: tuple[AxisState, ...] = tuple(axis_reset(0.0, 0.0) for _ in range(3))
        self._hold = NonFiniteHold()

    @property
    def states(self) -> tuple[AxisState, ...]:
        return self._states

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        self._t0 = float(t_s)
        self._t_prev = float(t_s)
        self._states = tuple(axis_reset(float(p_ned_m[i]), float(v_ned_mps[i])) for i in range(3))
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint

    def restart_envelope(self, t_s: float) -> None:
        self._t0 = float(t_s)

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput:
        t_s = float(t_s)
        p = p_ned_m.tolist()
        v = v_ned_mps.tolist()
        pd = ref.p_ned_m.tolist()
        vd = ref.v_ned_mps.tolist()
        ad = ref.a_ned_mps2.tolist()
        if not math.isfinite(t_s + sum(p) + sum(v) + sum(pd) + sum(vd) + sum(ad)):  # finite_inputs, inlined
            return self._hold.output(t_s, self._t_prev)
        if self._t_prev != self._t_prev:
            self.reset(t_s, p_ned_m, v_ned_mps, ref)
        dt = t_s - self._t_prev
        t_env = t_s - self._t0
        params, states = self._params, self._states
        pres = [
            axis_pre(params[i], states[i], t_env, dt, p[i], v[i], pd[i], vd[i], vd[i], ad[i], 1.0)
            for i in range(3)
        ]
        raw = [pr.u_d + pr.u_star for pr in pres]
        if self._limits is not None:
            ax, ay, az, sat = limit_accel(raw[0], raw[1], raw[2], self._limits)
            applied = [ax, ay, az]
        else:
            applied, sat = raw, False
        learn = not sat
        new_states = []
        cost = 0.0
        for i in range(3):
            st, psi = axis_post(params[i], states[i], pres[i], dt, p[i], v[i], applied[i], 1.0, learn)
            new_states.append(st)
            cost += psi
        self._states = tuple(new_states)
        if dt > 0.0:
            self._t_prev = t_s
        out = _chain_output(pres, raw, applied, sat, self._states, cost)
        self._hold.last = out
        return out


def _chain_output(
    pres: list[AxisPre],
    raw: list[float],
    applied: list[float],
    sat: bool,
    states: tuple[AxisState, ...],
    cost: float,
) -> StepOutput:
    a0, a1, a2 = pres
    buf = np.array(
        [
            applied[0],
            applied[1],
            applied[2],
            raw[0],
            raw[1],
            raw[2],
            a0.u_d,
            a1.u_d,
            a2.u_d,
            a0.u_star,
            a1.u_star,
            a2.u_star,
            a0.e_a,
            a1.e_a,
            a2.e_a,
            a0.e_b,
            a1.e_b,
            a2.e_b,
            a0.lo_a,
            a1.lo_a,
            a2.lo_a,
            a0.lo_b,
            a1.lo_b,
            a2.lo_b,
            a0.up_a,
            a1.up_a,
            a2.up_a,
            a0.up_b,
            a1.up_b,
            a2.up_b,
            a0.dh_b,
            a1.dh_b,
            a2.dh_b,
            *states[0].w,
            *states[1].w,
            *states[2].w,
        ]
    )
    m = 1.0
    for pr in pres:  # margin: distance to the nearer bound / width, minimum over the 6 channels
        e, lo, up = pr.e_a, pr.lo_a, pr.up_a
        mi = (e - lo if e - lo < up - e else up - e) / (up - lo)
        if mi < m:
            m = mi
        e, lo, up = pr.e_b, pr.lo_b, pr.up_b
        mi = (e - lo if e - lo < up - e else up - e) / (up - lo)
        if mi < m:
            m = mi
    lam = min(sym3_lambda_min(states[0].n), sym3_lambda_min(states[1].n), sym3_lambda_min(states[2].n))
    clips = states[0].clips + states[1].clips + states[2].clips
    return output_of(buf, 9, m, sat, lam, clips, cost)
