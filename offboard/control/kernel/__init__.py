"""The compiled control steps (numba, pure): one copy of the ppc / wppc and pid steps, the code that flies.

The same source runs as plain Python under ``NUMBA_DISABLE_JIT=1`` (tests compare the two:
tests/unit/control/test_kernels_jit.py). Files: layout.py (the float64 array layouts), common.py (the
first-order filter, the input checks, limits, barrier, eigenvalue), axis.py (one chain axis as small
helpers: envelope, USDE rows, one barrier level, command filter, funnel, optimal term), chain_step.py (the
3-axis ppc / wppc step), pid_step.py (the PX4-style cascade). Every function is compiled without fastmath
(no reassociation, no fused multiply-add). The wrappers that own the arrays and build StepOutput are
chain.py and pid.py one level up.
"""

from offboard.control.kernel.chain_step import step_kernel
from offboard.control.kernel.pid_step import pid_kernel

__all__ = ["pid_kernel", "step_kernel"]
