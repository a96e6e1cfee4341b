"""The MAVLink parameter protocol's encoding as PX4 speaks it (PARAM_ENCODE_BYTEWISE: integer parameters
travel byte-wise in the float field)."""

from __future__ import annotations

import struct
from typing import Any

from sim_bridge.params import SPEC_BY_NAME, Px4Params

# MAV_PARAM_TYPE
PARAM_INT32, PARAM_REAL32 = 6, 9
_INT_TYPES = (1, 2, 3, 4, 5, 6)


def f2i_bytewise(value: float) -> float:
    """PX4 sends integer parameters byte-wise in the float field (PARAM_ENCODE_BYTEWISE)."""
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def i_from_bytewise(value: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0]


def param_value_msg(tx: Any, params: Px4Params, name: str) -> Any:
    """PARAM_VALUE for one parameter (index and count over the whole set)."""
    spec = SPEC_BY_NAME[name]
    names = params.names()
    value = params[name]
    if spec.is_int:
        return tx.param_value_encode(
            name.encode(), f2i_bytewise(value), PARAM_INT32, len(names), names.index(name)
        )
    return tx.param_value_encode(name.encode(), value, PARAM_REAL32, len(names), names.index(name))


def param_set_value(name: str, raw_value: float, param_type: int) -> float:
    """The value a PARAM_SET carries for this parameter."""
    if SPEC_BY_NAME[name].is_int and param_type in _INT_TYPES:
        return float(i_from_bytewise(raw_value))
    return float(raw_value)
