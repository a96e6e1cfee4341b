"""What the compiled controllers share (chain.ChainPositionController, pid.PidPositionController): the
parameter and state arrays, the kernel call, its return codes, the non-finite hold and the StepOutput over
the kernel's buffer (pure)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from offboard.control.kernel import layout as _l
from offboard.control.output import NonFiniteHold, StepOutput, output_of
from offboard.trajectory import RefSample


def _as_vec3(x: object) -> np.ndarray:
    return np.array(x, dtype=np.float64).reshape(-1)  # a fresh, writable, C-contiguous float64 copy


class KernelController:
    """The kernel call of a compiled variant (odd inputs converted, never compiled anew). Subclasses set
    ``_par``, ``_st``, ``_kernel``, ``_out_size`` and ``_n_weights``, and may override ``_cost``."""

    _par: np.ndarray
    _st: np.ndarray
    _kernel: Callable[..., tuple[int, float, float, int, float, bool]]
    _out_size: int
    _n_weights: int
    _hold: NonFiniteHold

    def restart_envelope(self, t_s: float) -> None:
        self._st[_l.S_T0] = float(t_s)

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
        if code != _l.STEP_OK:
            if code == _l.STEP_NONFINITE:
                return self._hold.output(float(t_s), float(self._st[_l.S_TPREV]))
            if code == _l.STEP_BAD_SHAPE:
                raise ValueError("p, v and the reference p, v, a must be 3-vectors")
            self._hold = NonFiniteHold()  # STEP_RESET: the first step reset the controller, as reset() does
        res = output_of(out, self._n_weights, margin, sat, lam, clips, self._cost(out, cost))
        self._hold.last = res
        return res
