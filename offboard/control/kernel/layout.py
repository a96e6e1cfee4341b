"""The array layouts the compiled steps work on: index constants into float64 arrays (pure).

- ``par`` (parameters, never written by a step): ``NPL`` controller-level values (PX4 acceleration limits,
  ``L_*``), then, for ppc / wppc, 3 axis blocks of ``NPA`` values (``P_*``) at ``PAX + i * NPA``,
  i = x, y, z; for pid one block of ``NPD`` values (``D_*``) at ``PAX``.
- ``st`` (state, written by the step): ``NSC`` controller-level values (``S_T0``, ``S_TPREV``), then 3 axis
  blocks of ``NST`` values (``X_*``, the fields of chain.AxisState in order) at ``SAX + i * NST`` (pid: one
  block of ``NSY`` values, ``Y_*``). Integer counts (clips) are stored as float64 (exact below 2**53);
  nan marks "not initialised".
- ``pre`` (scratch of one axis step, the fields of chain.AxisPre in order, ``Q_*``), ``NPRE`` per axis.
- ``out`` (``NOUT`` values, ``O_*``): the StepOutput's array fields, sliced into the StepOutput by the
  wrapper (output.output_of); for ppc / wppc the scratch ``pre`` of the three axes follows them. The
  scalar fields are returned in a tuple.
CLIP_FRAC and FF_LEAD_MAX are passed in ``par`` (``P_CLIP``, ``P_FFMAX``), not read as globals of a module
outside this package.
"""

from __future__ import annotations

from numba import types

FF_LEAD_MAX = 2.0  # bound on the feed-forward lead tau x_bd'' of eq. (A5) (a jump in x_bd' is one spike)

# --- par: controller-level block (PX4 acceleration limits, limits.AccelLimits) -----------------------
L_ON = 0  # 1.0: limits enabled
L_TILT = 1  # tilt_max_rad
L_HOVER = 2  # hover_thrust
L_THR_MIN = 3
L_THR_MAX = 4
L_XY_MARG = 5  # thr_xy_margin
L_G = 6  # g_mps2
L_DECOUPLE = 7  # 1.0: MPC_ACC_DECOUPLE
NPL = 8
PAX = NPL  # first axis block

# --- par: one axis block (chain.AxisParams) ----------------------------------------------------------
P_EA_LLOW = 0  # envelope of e_a: l_low, l_up, th0, thinf, a (eq. (3)-(5))
P_EA_LUP = 1
P_EA_TH0 = 2
P_EA_THINF = 3
P_EA_A = 4
P_EB_LLOW = 5  # envelope of e_b
P_EB_LUP = 6
P_EB_TH0 = 7
P_EB_THINF = 8
P_EB_A = 9
P_K_A = 10
P_K_B = 11
P_K_USDE = 12
P_TAU_CMD = 13
P_C_A = 14
P_C_B = 15
P_RHO = 16
P_Q_A = 17
P_Q_S = 18
P_R = 19
P_QC = 20
P_ELL = 21
P_UPS = 22
P_W_LO = 23  # 3 values
P_W_HI = 26  # 3 values
P_KNOWN = 29  # 1.0: known chain (f_a = 0)
P_B = 30
P_LEARN_DT_MAX = 31
P_FUN_A = 32
P_FUN_INF = 33
P_FUN_PAD = 34
P_GDT_MAX = 35
P_DT_NOM = 36
P_TAU_ACT = 37
P_GMAX_A = 38
P_GMAX_B = 39
P_CLIP = 40  # envelope.CLIP_FRAC
P_FFMAX = 41  # FF_LEAD_MAX
NPA = 42

# --- st: controller-level block, then one axis block (chain.AxisState, in order) --------------------
S_T0 = 0  # time of the reset (envelopes run on t - t0)
S_TPREV = 1  # time of the last sample with dt > 0 (nan: never reset)
NSC = 2
SAX = NSC
X_XA = 0
X_XB = 1
X_XAF = 2
X_XBF = 3
X_UF = 4
X_GU = 5
X_CMD = 6
X_CMDF = 7
X_N = 8  # 6 values (n00, n01, n02, n11, n12, n22)
X_S = 14  # 3 values
X_W = 17  # 3 values
X_CLIPS = 20
X_FUN0 = 21
X_AM = 22
X_ADP = 23
NST = 24

# --- pre: one axis (chain.AxisPre, in order) --------------------------------------------------------
Q_E_A = 0
Q_E_B = 1
Q_E_S = 2
Q_DE_A = 3
Q_XB_REF_DOT = 4
Q_DH_B = 5
Q_U_D = 6
Q_U_STAR = 7
Q_LO_A = 8
Q_UP_A = 9
Q_LO_B = 10
Q_UP_B = 11
Q_XAF = 12
Q_XBF = 13
Q_UF = 14
Q_CMD = 15
Q_CMDF = 16
Q_CLIPS = 17
Q_FUN0 = 18
Q_AM = 19
Q_ADP = 20
NPRE = 21

# --- out: the StepOutput fields ----------------------------------------------------------------------------
O_ACCEL_SP = 0  # (3,) each
O_ACCEL_RAW = 3
O_U_D = 6
O_U_STAR = 9
O_E_P = 12
O_E_V = 15
O_LOWER = 18  # (6,) [lo_a x3, lo_b x3]
O_UPPER = 24  # (6,)
O_DELTA_HAT = 30  # (3,)
O_WEIGHTS = 33  # (9,) W of x, y, z
NOUT = 42  # the scalar fields (margin, lambda_min_N, clip_count, cost_rate, saturated) are returned

# step return codes
STEP_OK = 1
STEP_RESET = 2  # ok, and the state was reset first (first step, or after reset at a nan time)
STEP_NONFINITE = 0  # non-finite input: nothing written, the wrapper returns the held setpoint
STEP_BAD_SHAPE = -1  # an input vector is not of length 3

# --- pid: the PX4-style cascade (pid_step.pid_step, pid.PidPositionController) -----------------------
# par: the limits block (L_*), then one block at PAX (D_*); st: S_T0, S_TPREV, then one block at SAX (Y_*);
# out: the chain's O_* layout (u_star and delta_hat zero, no weights).
D_KP = 0  # (3,) MPC_XY_P, MPC_XY_P, MPC_Z_P
D_KVP = 3  # (3,) MPC_*_VEL_P_ACC
D_KVI = 6  # (3,) MPC_*_VEL_I_ACC
D_KVD = 9  # (3,) MPC_*_VEL_D_ACC
D_XY_VEL_MAX = 12
D_Z_VEL_UP = 13
D_Z_VEL_DN = 14
D_VDOT_TAU = 15  # vel_dot_filter_s
D_G = 16  # g_mps2 (bound on the vertical integrator)
D_ENV = 17  # 6 envelopes (px, py, pz, vx, vy, vz) of 5 values: l_low, l_up, th0, thinf, a
NPD = D_ENV + 30
Y_VEL_INT = 0  # (3,) velocity integrator, m/s^2
Y_V_PREV = 3  # (3,)
Y_VF = 6  # (3,) filter state of the velocity-derivative estimate
Y_VEL_DOT = 9  # (3,)
NSY = 12

_VEC = types.Array(types.float64, 1, "C")
_RESULT = types.Tuple((types.int64, types.float64, types.float64, types.int64, types.float64, types.boolean))
STEP_SIGNATURE = _RESULT(types.float64, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC)
OUT_SIZE = NOUT + 3 * NPRE  # the out buffer the chain step needs: outputs, then the scratch of the three axes
