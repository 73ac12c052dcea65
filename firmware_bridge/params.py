"""Parameter value encodings: PX4 puts integers byte-for-byte into PARAM_SET's float field,
ArduPilot casts them to float."""

from __future__ import annotations

import struct

from firmware_bridge.modes import Autopilot

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, UINT64, INT64, REAL32, REAL64 = range(1, 11)
_INT_TYPES = {UINT8, INT8, UINT16, INT16, UINT32, INT32}


def encode(autopilot: Autopilot, value: float, param_type: int) -> float:
    """The float to put in PARAM_SET.param_value."""
    if param_type in _INT_TYPES and autopilot is Autopilot.PX4:
        fmt = "<I" if param_type in (UINT8, UINT16, UINT32) else "<i"
        return struct.unpack("<f", struct.pack(fmt, int(value)))[0]
    return float(value)


def decode(autopilot: Autopilot, param_value: float, param_type: int) -> float:
    """PARAM_VALUE.param_value -> the parameter's numeric value."""
    if param_type in _INT_TYPES and autopilot is Autopilot.PX4:
        fmt = "<I" if param_type in (UINT8, UINT16, UINT32) else "<i"
        return float(struct.unpack(fmt, struct.pack("<f", param_value))[0])
    return float(param_value)
