"""offboard: an offboard position controller for PX4 multicopters.

USDE + critic-only ADP under prescribed-performance envelopes (Gao & Liu, Electronics 2023), flown over
MAVLink in OFFBOARD mode, with every flight recorded to MCAP. See docs/architecture.md.
"""

from px4common.version import VERSION as __version__

__all__ = ["__version__"]
