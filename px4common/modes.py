"""PX4's flight modes on the wire: HEARTBEAT ``custom_mode = (sub << 24) | (main << 16)``
(``px4_custom_mode.h``; docs/px4.md §2). One name per (main, sub) pair, as the client reports them, and
named constants for the modes both programs use, so no module types a mode name as a string literal."""

from __future__ import annotations

MANUAL = "MANUAL"
ALTCTL = "ALTCTL"
POSCTL = "POSCTL"
AUTO_READY = "AUTO.READY"
AUTO_TAKEOFF = "AUTO.TAKEOFF"
AUTO_LOITER = "AUTO.LOITER"  # "Hold"
AUTO_MISSION = "AUTO.MISSION"
AUTO_RTL = "AUTO.RTL"
AUTO_LAND = "AUTO.LAND"
OFFBOARD = "OFFBOARD"
STABILIZED = "STABILIZED"

# (main, sub) -> name
PX4_MODES: dict[tuple[int, int], str] = {
    (1, 0): MANUAL,
    (2, 0): ALTCTL,
    (3, 0): POSCTL,
    (3, 1): "POSCTL.ORBIT",
    (3, 2): "POSCTL.SLOW",
    (4, 1): AUTO_READY,
    (4, 2): AUTO_TAKEOFF,
    (4, 3): AUTO_LOITER,
    (4, 4): AUTO_MISSION,
    (4, 5): AUTO_RTL,
    (4, 6): AUTO_LAND,
    (4, 8): "AUTO.FOLLOW_TARGET",
    (4, 9): "AUTO.PRECLAND",
    (5, 0): "ACRO",
    (6, 0): OFFBOARD,
    (7, 0): STABILIZED,
    (10, 0): "TERMINATION",
    (11, 0): "ALTITUDE_CRUISE",
}
MAIN_SUB: dict[str, tuple[int, int]] = {name: ms for ms, name in PX4_MODES.items()}


def custom_mode(main: int, sub: int) -> int:
    """HEARTBEAT / SET_MODE ``custom_mode`` of PX4's (main, sub) mode."""
    return ((sub & 0xFF) << 24) | ((main & 0xFF) << 16)


def main_sub(custom: int) -> tuple[int, int]:
    """(main, sub) of a ``custom_mode``."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


def mode_name(custom: int) -> str:
    """The mode's name, or ``MODE(main,sub)`` for a pair PX4 1.16 does not define."""
    main, sub = main_sub(custom)
    return PX4_MODES.get((main, sub), f"MODE({main},{sub})")


def custom_mode_of(name: str) -> int:
    """``custom_mode`` of a mode by name (KeyError for an unknown name)."""
    return custom_mode(*MAIN_SUB[name])
