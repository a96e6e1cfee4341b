"""PositionControllerConfig: gains, envelopes and limits of the quadrotor position controller, all variants
(pure). Tuning record: docs/controller.md, "Flight defaults". The variant name is checked by the registry
(controller.py), which knows the variants; this module sits below them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.control.envelope import Envelope
from offboard.errors import ConfigError

G_MPS2 = 9.80665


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
    # margin (tuning on sim_bridge: docs/controller.md, "Flight defaults").
    usde_k_s: float = 0.15
    # First-order model of the vehicle's response from the acceleration setpoint to the applied acceleration
    # (x, y, z), s; 0 disables it (the USDE then takes the command as applied, as the paper does). Identified
    # on sim_bridge: 0.15 s horizontal, 0.01 s vertical; the defaults deliberately model more lag
    # (docs/controller.md, "The actuator model"), which buys delay margin.
    actuator_tau_s: tuple[float, float, float] = (0.25, 0.25, 0.1)
    # The vehicle itself (x, y, z), s: the lag and the dead time from the acceleration setpoint to the applied
    # acceleration. With the control period they set the ceiling of the barrier's gain (gain.py,
    # docs/controller.md "The gain ceiling"). The model actuator_tau_s above is deliberately slower than the
    # vehicle; the ceiling needs the vehicle's own lag. Identified on sim_bridge: 0.106 s + 0.043 s dead time
    # horizontal, 0.010 s + ~0.01 s vertical (tests/fly/test_actuator_identification.py).
    vehicle_tau_s: tuple[float, float, float] = (0.106, 0.106, 0.01)
    dead_time_s: tuple[float, float, float] = (0.04, 0.04, 0.01)
    cmd_filter_s: float = 0.05  # command-filter time constant for the virtual-velocity derivative, s
    # velocity made consistent with position before the step (velocity.py, eq. (V1)-(V3)): the time
    # constant of the bias estimate, s; 0 disables it (the paper's examples, whose plant has no estimator)
    velocity_consistency_tau_s: float = 0.5
    barrier_gain_p: float = 0.25  # c_a, 1/s (slope of the barrier feedback at e = 0)
    barrier_gain_v: float = 0.25  # c_b, 1/s
    # caps on each level's secant gain G = -rate/e (linear plus barrier, also outside an envelope), 1/s; ppc
    # also caps it at the gain ceiling the vehicle allows (gain.py), whichever is lower
    barrier_max_gain_p: float = math.inf
    barrier_max_gain_v: float = math.inf
    barrier_gain_ceiling: bool = True  # ppc: cap them at the vehicle's gain ceiling too (gain.py)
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
        # which names exist is the registry's to say (controller.VARIANTS, make_position_controller)
        if not (isinstance(self.variant, str) and self.variant):
            raise ConfigError(f"controller variant must be a variant's name, got {self.variant!r}")
        object.__setattr__(self, "envelopes", _env_tuple(self.envelopes, "envelopes"))
        object.__setattr__(self, "k_p", _f3(self.k_p, "k_p"))
        object.__setattr__(self, "k_v", _f3(self.k_v, "k_v"))
        object.__setattr__(self, "actuator_tau_s", _f3(self.actuator_tau_s, "actuator_tau_s", zero_ok=True))
        object.__setattr__(self, "vehicle_tau_s", _f3(self.vehicle_tau_s, "vehicle_tau_s", zero_ok=True))
        object.__setattr__(self, "dead_time_s", _f3(self.dead_time_s, "dead_time_s", zero_ok=True))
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
        for name in (
            "barrier_gain_p",
            "barrier_gain_v",
            "q_p",
            "q_v",
            "qc",
            "thr_min",
            "thr_xy_margin",
            "velocity_consistency_tau_s",
        ):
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
