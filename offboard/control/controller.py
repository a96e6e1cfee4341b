"""The registry of controller variants (name -> factory) and the factory of Contract 2
(docs/architecture.md) (pure).

A plan's ``[controller] variant`` names one entry of ``VARIANTS``; offboard/config.py validates the name
against it, ``make_position_controller`` builds it. Adding a variant is one file (a class taking a
PositionControllerConfig and keeping the PositionController protocol of output.py) and one line here.
This module sits above the variants and imports them; none of them imports it.

Variants: ``ppc`` (default) the corrected controller under prescribed-performance envelopes, ``wppc`` the
same without the PPC term (chain.py, docs/controller.md); ``paper`` the method as printed (literal.py);
``pid`` PX4's own cascade with PX4's default gains (pid.py); ``px4`` PX4's own position controller on
the vehicle, flying the reference sent as its position setpoint (px4.py).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from offboard.control.chain import ChainPositionController
from offboard.control.config import PositionControllerConfig
from offboard.control.literal import PaperPositionController
from offboard.control.output import PositionController, StepOutput
from offboard.control.pid import PidPositionController
from offboard.control.px4 import Px4PositionController
from offboard.errors import ConfigError

__all__ = [
    "VARIANTS",
    "PositionController",
    "PositionControllerConfig",
    "StepOutput",
    "make_position_controller",
]

Factory = Callable[[PositionControllerConfig], PositionController]

VARIANTS: Mapping[str, Factory] = MappingProxyType(
    {
        "ppc": ChainPositionController,
        "paper": PaperPositionController,
        "wppc": ChainPositionController,
        "pid": PidPositionController,
        "px4": Px4PositionController,
    }
)


def make_position_controller(cfg: PositionControllerConfig) -> PositionController:
    """The quadrotor position controller of ``cfg.variant`` (Contract 2)."""
    factory = VARIANTS.get(cfg.variant)
    if factory is None:
        raise ConfigError(f"controller variant must be one of {', '.join(VARIANTS)}, got {cfg.variant!r}")
    return factory(cfg)
