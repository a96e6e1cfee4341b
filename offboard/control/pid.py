"""The ``pid`` variant: PX4's mc_pos_control cascade (PositionControl.cpp) with PX4's default gains (pure).

The step is one copy, compiled: kernel/pid_step.py (its docstring has the cascade). This module packs the
config into the kernel's ``par`` and owns the state.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from offboard.control import kernel as _kernel
from offboard.control.compiled import KernelController
from offboard.control.config import PositionControllerConfig
from offboard.control.envelope import Envelope
from offboard.control.kernel import layout as _l
from offboard.control.limits import AccelLimits, limits_values
from offboard.control.output import NonFiniteHold
from offboard.trajectory import RefSample


class PidState(NamedTuple):
    vel_int: np.ndarray  # (3,) velocity integrator, m/s^2
    v_prev: np.ndarray
    vf: np.ndarray  # filter state of the velocity-derivative estimate
    vel_dot: np.ndarray


class PidGains(NamedTuple):
    kp: np.ndarray  # MPC_XY_P, MPC_XY_P, MPC_Z_P
    kvp: np.ndarray  # MPC_*_VEL_P_ACC
    kvi: np.ndarray  # MPC_*_VEL_I_ACC
    kvd: np.ndarray  # MPC_*_VEL_D_ACC

    @staticmethod
    def of(cfg: PositionControllerConfig) -> PidGains:
        return PidGains(
            np.array([cfg.mpc_xy_p, cfg.mpc_xy_p, cfg.mpc_z_p]),
            np.array([cfg.mpc_xy_vel_p_acc, cfg.mpc_xy_vel_p_acc, cfg.mpc_z_vel_p_acc]),
            np.array([cfg.mpc_xy_vel_i_acc, cfg.mpc_xy_vel_i_acc, cfg.mpc_z_vel_i_acc]),
            np.array([cfg.mpc_xy_vel_d_acc, cfg.mpc_xy_vel_d_acc, cfg.mpc_z_vel_d_acc]),
        )


def pid_reset(v_ned_mps: np.ndarray) -> PidState:
    v = np.array(v_ned_mps, float)
    return PidState(np.zeros(3), v.copy(), v.copy(), np.zeros(3))


def pid_params_values(cfg: PositionControllerConfig) -> list[float]:
    """The pid kernel's ``par`` (kernel/layout.py: the limits block L_*, then the D_* block)."""
    lim = AccelLimits.of(cfg) if cfg.limits_enabled else None
    k = PidGains.of(cfg)
    v = limits_values(lim) + k.kp.tolist() + k.kvp.tolist() + k.kvi.tolist() + k.kvd.tolist()
    v += [cfg.mpc_xy_vel_max_mps, cfg.mpc_z_vel_max_up_mps, cfg.mpc_z_vel_max_dn_mps, cfg.vel_dot_filter_s]
    v.append(cfg.g_mps2)
    for e in cfg.envelopes:
        v += [e.l_low, e.l_up, e.th0, e.thinf, e.a_per_s]
    assert len(v) == _l.PAX + _l.NPD
    return [float(x) for x in v]


class PidPositionController(KernelController):
    """Contract 2 pid: the compiled cascade (kernel/pid_step.py)."""

    variant = "pid"

    def __init__(self, cfg: PositionControllerConfig) -> None:
        self.cfg = cfg
        self._par = np.array(pid_params_values(cfg))
        self._st = np.zeros(_l.SAX + _l.NSY)
        self._st[_l.S_TPREV] = math.nan  # not reset yet; the first step resets
        # compiled or loaded from the cache now, not on a flight's first step
        self._kernel = _kernel.pid_kernel()
        self._out_size = _l.NOUT
        self._n_weights = 0  # no critic
        self._hold = NonFiniteHold()

    def set_usde_k(self, usde_k_s: float) -> None:
        """No take-off USDE constant here (the controller's own, if any, stays)."""

    def set_envelopes(self, envelopes: tuple[Envelope, ...]) -> None:
        self.cfg = replace(self.cfg, envelopes=tuple(envelopes))
        self._par[:] = pid_params_values(self.cfg)

    @property
    def state(self) -> PidState:
        """A snapshot of the cascade's state."""
        s = self._st[_l.SAX :]
        return PidState(s[0:3].copy(), s[3:6].copy(), s[6:9].copy(), s[9:12].copy())

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        st = pid_reset(v_ned_mps)
        t = float(t_s)
        self._st[:] = [t, t, *st.vel_int.tolist(), *st.v_prev.tolist(), *st.vf.tolist(), *st.vel_dot.tolist()]
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint

    def _cost(self, out: np.ndarray, cost: float) -> float:
        e = out[12:18]  # [e_p, e_v]
        return float(e @ e)  # pid minimises nothing: its "own" cost is e'Qe with Q = I (numpy's dot)
