"""The corrected chain controller (ppc, and wppc without its PPC term) for the quadrotor (pure).

The method, per axis and step, is in docs/controller.md (steps 1-5, the actuator model (A1)-(A5)); the
arithmetic is one copy, compiled: kernel/axis.py (one axis) and kernel/chain_step.py (three axes, PX4
limits, outputs). This module builds the kernel's arrays from a PositionControllerConfig and owns them:
ChainPositionController is the Contract 2 wrapper that flies; ``axis_pre`` / ``axis_post`` run one axis of
any chain (x_a' = f_a + B x_b, x_b' = f_b + g_b u + d) on the readable AxisParams / AxisState, which is how
Example 1 (offboard/paper.py) and the unit tests use it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from offboard.control import kernel as _kernel
from offboard.control.compiled import KernelController
from offboard.control.config import PositionControllerConfig
from offboard.control.critic import ZERO_SYM3, ZERO_VEC3, Sym3, Vec3
from offboard.control.envelope import CLIP_FRAC, Envelope
from offboard.control.gain import AxisLoop, Ceiling, gain_ceiling
from offboard.control.kernel import axis as _ka
from offboard.control.kernel import layout as _l
from offboard.control.kernel.layout import FF_LEAD_MAX
from offboard.control.limits import AccelLimits, limits_values
from offboard.control.output import NonFiniteHold
from offboard.errors import ConfigError
from offboard.trajectory import RefSample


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


def axis_reset(xa: float, xb: float) -> AxisState:
    """Filter state at reset: xf = x, uf = 0 (docs/method.md §2.8), critic W0 = 0, N(0) = S(0) = 0."""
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


def axis_loop_of(cfg: PositionControllerConfig, axis: int) -> AxisLoop:
    """The linearised loop of one axis (gain.py): the vehicle's lag vehicle_tau_s and dead_time_s, the
    control period nominal_dt_s, the USDE with its actuator model actuator_tau_s, the command filter."""
    return AxisLoop(
        cfg.vehicle_tau_s[axis],
        cfg.dead_time_s[axis],
        cfg.nominal_dt_s,
        cfg.usde_k_s,
        cfg.actuator_tau_s[axis],
        cfg.cmd_filter_s,
    )


def axis_ceiling(cfg: PositionControllerConfig, axis: int) -> Ceiling:
    """The gain ceiling of one axis: the most the barrier may raise K_p, K_v to (gain.py, (G5))."""
    return gain_ceiling(axis_loop_of(cfg, axis), cfg.k_p[axis], cfg.k_v[axis])


def axis_params_from(cfg: PositionControllerConfig, axis: int, ppc: bool) -> AxisParams:
    """One quadrotor axis (0, 1, 2 = x, y, z) of ``cfg``: ppc, or wppc (``ppc`` False: no PPC term). In ppc
    each level's secant gain is capped at the vehicle's gain ceiling (axis_ceiling) and the config's cap."""
    wm = cfg.weight_max
    gmax_a, gmax_b = cfg.barrier_max_gain_p, cfg.barrier_max_gain_v
    if ppc and cfg.barrier_gain_ceiling:
        ceil = axis_ceiling(cfg, axis)
        gmax_a, gmax_b = min(gmax_a, ceil.gmax_a), min(gmax_b, ceil.gmax_b)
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
        gmax_a=gmax_a,
        gmax_b=gmax_b,
    )


# --- the readable tuples as the kernel's float64 blocks (kernel/layout.py) -------------------------------


def axis_params_values(p: AxisParams) -> list[float]:
    """AxisParams as one axis block of the kernel's ``par`` (kernel/layout.py P_*)."""
    v = [0.0] * _l.NPA
    ea, eb = p.env_a, p.env_b
    v[_l.P_EA_LLOW : _l.P_EA_A + 1] = [ea.l_low, ea.l_up, ea.th0, ea.thinf, ea.a_per_s]
    v[_l.P_EB_LLOW : _l.P_EB_A + 1] = [eb.l_low, eb.l_up, eb.th0, eb.thinf, eb.a_per_s]
    v[_l.P_K_A : _l.P_UPS + 1] = [
        p.k_a, p.k_b, p.k_usde, p.tau_cmd, p.c_a, p.c_b, p.rho, p.q_a, p.q_s, p.r, p.qc, p.ell, p.ups,
    ]  # fmt: skip
    v[_l.P_W_LO : _l.P_W_LO + 3] = p.w_lo
    v[_l.P_W_HI : _l.P_W_HI + 3] = p.w_hi
    v[_l.P_KNOWN : _l.P_GMAX_B + 1] = [
        1.0 if p.known_chain else 0.0, p.b, p.learn_dt_max_s, p.fun_a, p.fun_inf, p.fun_pad, p.gdt_max,
        p.dt_nominal, p.tau_act, p.gmax_a, p.gmax_b,
    ]  # fmt: skip
    v[_l.P_CLIP] = CLIP_FRAC
    v[_l.P_FFMAX] = FF_LEAD_MAX
    return [float(x) for x in v]


def axis_state_values(s: AxisState) -> list[float]:
    """AxisState as one axis block of the kernel's ``st`` (layout X_*: the fields in order)."""
    return [float(x) for x in (s.xa, s.xb, s.xaf, s.xbf, s.uf, s.gu, s.cmd, s.cmdf, *s.n, *s.s, *s.w)] + [
        float(s.clips),
        float(s.fun0),
        float(s.am),
        float(s.adp),
    ]


def axis_state_of(st: np.ndarray, so: int) -> AxisState:
    """The AxisState stored at st[so : so + layout.NST]."""
    v = st[so : so + _l.NST].tolist()
    n0, n1, n2, n3, n4, n5 = v[_l.X_N : _l.X_S]
    s0, s1, s2 = v[_l.X_S : _l.X_W]
    w0, w1, w2 = v[_l.X_W : _l.X_CLIPS]
    return AxisState(
        v[_l.X_XA],
        v[_l.X_XB],
        v[_l.X_XAF],
        v[_l.X_XBF],
        v[_l.X_UF],
        v[_l.X_GU],
        v[_l.X_CMD],
        v[_l.X_CMDF],
        (n0, n1, n2, n3, n4, n5),
        (s0, s1, s2),
        (w0, w1, w2),
        int(v[_l.X_CLIPS]),
        v[_l.X_FUN0],
        v[_l.X_AM],
        v[_l.X_ADP],
    )


def axis_pre_of(pre: np.ndarray, qo: int = 0) -> AxisPre:
    """The AxisPre stored at pre[qo : qo + layout.NPRE]."""
    v = pre[qo : qo + _l.NPRE].tolist()
    v[_l.Q_CLIPS] = int(v[_l.Q_CLIPS])
    return AxisPre(*v)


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
    """Steps 1-4 of docs/controller.md for one axis, up to u = u_d + u* (before limiting): kernel/axis.py."""
    pre = np.empty(_l.NPRE)
    _ka.axis_pre(
        np.array(axis_params_values(p)),
        0,
        np.array(axis_state_values(st)),
        0,
        pre,
        0,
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
    """Critic update with the applied input (step 4-5 of docs/controller.md): kernel/axis.py. Returns
    (new state, psi = the cost rate)."""
    s = np.array(axis_state_values(st))
    psi = _ka.axis_post(
        np.array(axis_params_values(p)),
        0,
        s,
        0,
        np.array([float(x) for x in pre]),
        0,
        float(dt),
        float(xa),
        float(xb),
        float(u_applied),
        float(g_b),
        bool(learn),
    )
    return axis_state_of(s, 0), float(psi)


class ChainPositionController(KernelController):
    """ppc (default) and wppc for the quadrotor position loop: three chain axes, PX4 limits. The step runs
    the compiled kernel (kernel/chain_step.py) on float64 arrays."""

    def __init__(self, cfg: PositionControllerConfig) -> None:
        if cfg.variant not in ("ppc", "wppc"):
            raise ConfigError(f"ChainPositionController runs ppc or wppc, not {cfg.variant!r}")
        self.variant = cfg.variant
        self.cfg = cfg
        self._par = np.array(self._par_values(cfg))
        st = [0.0, math.nan]  # t0, t_prev (nan: not reset yet; the first step resets)
        for _ in range(3):
            st += axis_state_values(axis_reset(0.0, 0.0))
        self._st = np.array(st)
        # compiled or loaded from the cache now, not on a flight's first step
        self._kernel = _kernel.step_kernel()
        self._out_size = _l.OUT_SIZE
        self._n_weights = 9  # three axes of [W1, W2, W3]
        self._hold = NonFiniteHold()

    def _par_values(self, cfg: PositionControllerConfig) -> list[float]:
        """The kernel's ``par`` of ``cfg``: the limits block, then the three axes."""
        ppc = cfg.variant == "ppc"
        self._params = tuple(axis_params_from(cfg, i, ppc) for i in range(3))
        self._limits = AccelLimits.of(cfg) if cfg.limits_enabled else None
        par = limits_values(self._limits)
        for p in self._params:
            par += axis_params_values(p)
        return par

    def set_envelopes(self, envelopes: tuple[Envelope, ...]) -> None:
        self.cfg = replace(self.cfg, envelopes=tuple(envelopes))
        self._par[:] = self._par_values(self.cfg)

    def set_usde_k(self, usde_k_s: float) -> None:
        """The new constant k' keeps delta_hat continuous: (x - xf)/k is the USDE's derivative estimate,
        eq. (9), so each filter state moves to x - (k'/k)(x - xf); the gain ceilings follow k'."""
        k_old, k_new = self.cfg.usde_k_s, float(usde_k_s)
        if k_new == k_old:
            return
        st = self._st
        for i in range(3):
            so = _l.SAX + i * _l.NST
            for x, xf in ((_l.X_XA, _l.X_XAF), (_l.X_XB, _l.X_XBF)):
                st[so + xf] = st[so + x] - (k_new / k_old) * (st[so + x] - st[so + xf])
        self.cfg = replace(self.cfg, usde_k_s=k_new)
        self._par[:] = self._par_values(self.cfg)

    @property
    def states(self) -> tuple[AxisState, ...]:
        """A snapshot of the three axes' state."""
        return tuple(axis_state_of(self._st, _l.SAX + i * _l.NST) for i in range(3))

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        t = float(t_s)
        st = [t, t]
        for i in range(3):
            st += axis_state_values(axis_reset(float(p_ned_m[i]), float(v_ned_mps[i])))
        self._st[:] = st
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint
