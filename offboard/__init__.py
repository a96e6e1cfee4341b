"""offboard: an offboard position controller for PX4 multicopters.

USDE + critic-only ADP under prescribed-performance envelopes (Gao & Liu, Electronics 2023), flown over
MAVLink in OFFBOARD mode, with every flight recorded to MCAP. See docs/architecture.md.

As a library in one's own MAVLink loop (docs/library.md)::

    from offboard import Controller
    ctl = Controller.from_plan("flights/square.toml")        # variant "ppc"
    out = ctl.step(t_s, p_ned_m, v_ned_mps)                    # per LOCAL_POSITION_NED, vehicle time
    send(out.accel_sp_ned_mps2)                                # NED, gravity excluded; land when out.done

``Controller`` and ``ControllerStep`` are imported on first use, so ``import offboard`` (and the CLI)
stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from px4common.version import VERSION as __version__

__all__ = ["Controller", "ControllerStep", "__version__"]

if TYPE_CHECKING:
    from offboard.library import Controller, ControllerStep


def __getattr__(name: str) -> Any:
    if name in ("Controller", "ControllerStep"):
        from offboard import library

        return getattr(library, name)
    raise AttributeError(f"module 'offboard' has no attribute {name!r}")
