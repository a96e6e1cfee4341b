"""What both programs share, importing nothing of either: PX4's mode names and their ``custom_mode``
encoding, and physical constants. ``offboard`` and ``sim_bridge`` meet only on the wire; this leaf is the
one place they may both import (docs/architecture.md, "The common leaf")."""
