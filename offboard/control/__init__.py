"""Pure control math (numpy/scipy/stdlib only): envelopes, USDE, critic, controller composition, baselines."""

from offboard.control.controller import (
    VARIANTS,
    PositionController,
    PositionControllerConfig,
    StepOutput,
    make_position_controller,
)
from offboard.control.envelope import Envelope

__all__ = [
    "VARIANTS",
    "Envelope",
    "PositionController",
    "PositionControllerConfig",
    "StepOutput",
    "make_position_controller",
]
