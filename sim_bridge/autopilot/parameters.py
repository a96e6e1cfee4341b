"""PURE parameter cache of the autopilot: PX4 parameters (sim_bridge/params.py) read into attributes
and into the compiled loops' gain slots, again only when a PARAM_SET changed them."""

from __future__ import annotations

import math

import numpy as np

from sim_bridge import kernels as K
from sim_bridge.frames import Vec3
from sim_bridge.params import Px4Params


class ParameterCache:
    """The parameters every module reads (``p_*``, SI units: angles in rad) and ``_pv`` (all, by name)."""

    params: Px4Params
    _c: np.ndarray
    _cache_version: int
    _pv: dict[str, float]
    p_of_loss_s: float
    p_obl_act: int
    p_hover: float
    p_thr_min: float
    p_thr_max: float
    p_thr_xy_marg: float
    p_tilt_air: float
    p_tilt_lnd: float
    p_decouple: bool
    p_pos_p: Vec3
    p_vel_p: Vec3
    p_vel_i: Vec3
    p_vel_d: Vec3
    p_att_p: Vec3
    p_yaw_w: float
    p_rate_max: Vec3
    p_rate_p: Vec3
    p_rate_i: Vec3
    p_rate_d: Vec3
    p_rate_ilim: Vec3
    p_vlim: Vec3
    p_auto_lim: Vec3

    def _read_params(self) -> None:
        if self.params.version == self._cache_version:
            return
        self._cache_version = self.params.version
        self._pv = self.params.as_dict()
        p = self._pv
        d2r = math.pi / 180.0
        self.p_of_loss_s = p["COM_OF_LOSS_T"]
        self.p_obl_act = int(p["COM_OBL_RC_ACT"])
        self.p_hover = p["MPC_THR_HOVER"]
        self.p_thr_min = p["MPC_THR_MIN"]
        self.p_thr_max = p["MPC_THR_MAX"]
        self.p_thr_xy_marg = p["MPC_THR_XY_MARG"]
        self.p_tilt_air = p["MPC_TILTMAX_AIR"] * d2r
        self.p_tilt_lnd = p["MPC_TILTMAX_LND"] * d2r
        self.p_decouple = p["MPC_ACC_DECOUPLE"] >= 0.5
        self.p_pos_p = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        self.p_vel_p = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self.p_vel_i = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self.p_vel_d = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self.p_att_p = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self.p_yaw_w = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        self.p_rate_max = (p["MC_ROLLRATE_MAX"] * d2r, p["MC_PITCHRATE_MAX"] * d2r, p["MC_YAWRATE_MAX"] * d2r)
        self.p_rate_p = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self.p_rate_i = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self.p_rate_d = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], 0.0)
        self.p_rate_ilim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])
        self.p_vlim = (p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])
        self.p_auto_lim = (p["MPC_XY_CRUISE"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
        c = self._c
        c[K.C_ATT_P : K.C_ATT_P + 3] = self.p_att_p
        c[K.C_YAW_W] = self.p_yaw_w
        c[K.C_RATE_MAX : K.C_RATE_MAX + 3] = self.p_rate_max
        c[K.C_RATE_P : K.C_RATE_P + 3] = self.p_rate_p
        c[K.C_RATE_I : K.C_RATE_I + 3] = self.p_rate_i
        c[K.C_RATE_D : K.C_RATE_D + 2] = self.p_rate_d[:2]
        c[K.C_RATE_ILIM : K.C_RATE_ILIM + 3] = self.p_rate_ilim
