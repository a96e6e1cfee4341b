"""Pure control math (numpy/scipy/stdlib, numba-compiled steps): envelopes, USDE, critic, the variants.

Layout (docs/controller.md): output.py (StepOutput, the protocol), config.py (PositionControllerConfig),
limits.py (PX4's acceleration limits), chain.py (ppc / wppc), literal.py (paper), pid.py, compiled.py (the
wrapper the compiled variants share), kernel/ (the compiled steps, one copy), controller.py (the registry
VARIANTS and make_position_controller, above the variants).
"""

from offboard.control.config import PositionControllerConfig
from offboard.control.controller import VARIANTS, make_position_controller
from offboard.control.envelope import Envelope
from offboard.control.output import PositionController, StepOutput

__all__ = [
    "VARIANTS",
    "Envelope",
    "PositionController",
    "PositionControllerConfig",
    "StepOutput",
    "make_position_controller",
]
