"""sim_bridge: a software quadrotor (6-DOF plant + PX4 stand-in autopilot) speaking MAVLink like PX4 SITL.

Imports nothing from ``offboard``: the plant must never borrow the controller's model.
"""

from px4common.version import VERSION as __version__

__all__ = ["__version__"]
