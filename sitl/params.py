"""PX4-style parameter table of a simulated vehicle: defaults, types and PX4's bytewise int encoding."""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from swarmpilot.errors import InputError

# MAV_PARAM_TYPE values used by PX4.
PARAM_INT32 = 6
PARAM_REAL32 = 9


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (<= 16 chars), MAV_PARAM_TYPE and default value."""

    name: str
    type: int
    default: float


# PX4 v1.16 defaults (the reference page plus the controller gains PX4 ships).
_PX4_DEFAULTS: tuple[tuple[str, int, float], ...] = (
    ("COM_OF_LOSS_T", PARAM_REAL32, 1.0),
    ("COM_OBL_RC_ACT", PARAM_INT32, 0),
    ("COM_FAIL_ACT_T", PARAM_REAL32, 5.0),
    ("COM_DISARM_LAND", PARAM_REAL32, 2.0),
    ("COM_DISARM_PRFLT", PARAM_REAL32, 10.0),
    ("COM_RC_IN_MODE", PARAM_INT32, 3),
    ("NAV_RCL_ACT", PARAM_INT32, 2),
    ("NAV_DLL_ACT", PARAM_INT32, 0),
    ("MIS_TAKEOFF_ALT", PARAM_REAL32, 2.5),
    ("MPC_XY_VEL_MAX", PARAM_REAL32, 12.0),
    ("MPC_XY_CRUISE", PARAM_REAL32, 5.0),
    ("MPC_ACC_HOR", PARAM_REAL32, 3.0),
    ("MPC_ACC_HOR_MAX", PARAM_REAL32, 5.0),
    ("MPC_ACC_UP_MAX", PARAM_REAL32, 4.0),
    ("MPC_ACC_DOWN_MAX", PARAM_REAL32, 3.0),
    ("MPC_JERK_MAX", PARAM_REAL32, 8.0),
    ("MPC_JERK_AUTO", PARAM_REAL32, 4.0),
    ("MPC_XY_P", PARAM_REAL32, 0.95),
    ("MPC_XY_VEL_P_ACC", PARAM_REAL32, 1.8),
    ("MPC_XY_VEL_I_ACC", PARAM_REAL32, 0.4),
    ("MPC_XY_VEL_D_ACC", PARAM_REAL32, 0.2),
    ("MPC_Z_P", PARAM_REAL32, 1.0),
    ("MPC_Z_VEL_P_ACC", PARAM_REAL32, 4.0),
    ("MPC_Z_VEL_I_ACC", PARAM_REAL32, 2.0),
    ("MPC_Z_VEL_D_ACC", PARAM_REAL32, 0.0),
    ("MPC_Z_VEL_MAX_UP", PARAM_REAL32, 3.0),
    ("MPC_Z_VEL_MAX_DN", PARAM_REAL32, 1.5),
    ("MPC_Z_V_AUTO_UP", PARAM_REAL32, 3.0),
    ("MPC_Z_V_AUTO_DN", PARAM_REAL32, 1.5),
    ("MPC_TKO_SPEED", PARAM_REAL32, 1.5),
    ("MPC_LAND_SPEED", PARAM_REAL32, 0.7),
    ("MPC_TILTMAX_AIR", PARAM_REAL32, 45.0),
    ("MPC_THR_HOVER", PARAM_REAL32, 0.5),
    ("MPC_THR_MIN", PARAM_REAL32, 0.12),
    ("MPC_THR_MAX", PARAM_REAL32, 1.0),
    ("MPC_THR_XY_MARG", PARAM_REAL32, 0.3),
    ("MPC_YAWRAUTO_MAX", PARAM_REAL32, 45.0),
    ("MPC_POS_MODE", PARAM_INT32, 4),
    ("MC_ROLL_P", PARAM_REAL32, 6.5),
    ("MC_PITCH_P", PARAM_REAL32, 6.5),
    ("MC_YAW_P", PARAM_REAL32, 2.8),
    ("MC_YAW_WEIGHT", PARAM_REAL32, 0.4),
    ("MC_ROLLRATE_MAX", PARAM_REAL32, 220.0),
    ("MC_PITCHRATE_MAX", PARAM_REAL32, 220.0),
    ("MC_YAWRATE_MAX", PARAM_REAL32, 200.0),
    ("MC_ROLLRATE_P", PARAM_REAL32, 0.15),
    ("MC_ROLLRATE_I", PARAM_REAL32, 0.2),
    ("MC_ROLLRATE_D", PARAM_REAL32, 0.003),
    ("MC_PITCHRATE_P", PARAM_REAL32, 0.15),
    ("MC_PITCHRATE_I", PARAM_REAL32, 0.2),
    ("MC_PITCHRATE_D", PARAM_REAL32, 0.003),
    ("MC_YAWRATE_P", PARAM_REAL32, 0.2),
    ("MC_YAWRATE_I", PARAM_REAL32, 0.1),
    ("MC_YAWRATE_D", PARAM_REAL32, 0.0),
    ("SYS_AUTOSTART", PARAM_INT32, 10040),
    ("MAV_SYS_ID", PARAM_INT32, 1),
    ("MAV_TYPE", PARAM_INT32, 2),
    ("EKF2_GPS_CTRL", PARAM_INT32, 0),
    ("EKF2_OF_CTRL", PARAM_INT32, 1),
    ("EKF2_RNG_CTRL", PARAM_INT32, 1),
    ("BAT1_CAPACITY", PARAM_REAL32, 5000.0),
    ("BAT1_N_CELLS", PARAM_INT32, 4),
)

PX4_PARAM_DEFS: tuple[ParamDef, ...] = tuple(ParamDef(n, t, float(v)) for n, t, v in _PX4_DEFAULTS)


def int_to_bytewise_float(value: int) -> float:
    """PX4's encoding of an INT32 in PARAM_VALUE's float field: the same four bytes."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def bytewise_float_to_int(value: float) -> int:
    """Decode PX4's bytewise INT32 encoding (inverse of int_to_bytewise_float)."""
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


class ParamTable:
    """The vehicle's parameters; `on_change(name, value)` is called after every accepted set."""

    def __init__(self, defs: tuple[ParamDef, ...] = PX4_PARAM_DEFS,
                 overrides: dict[str, float] | None = None) -> None:
        self._defs = {d.name: d for d in defs}
        self._order = [d.name for d in defs]
        self._values: dict[str, float] = {d.name: d.default for d in defs}
        self.on_change: Callable[[str, float], None] | None = None
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def type_of(self, name: str) -> int:
        return self._defs[name].type

    def count(self) -> int:
        return len(self._order)

    def set(self, name: str, value: float) -> float:
        """Set a parameter by its real value; raises InputError for an unknown name."""
        if name not in self._defs:
            raise InputError(f"unknown parameter {name!r}")
        if self._defs[name].type == PARAM_INT32:
            value = float(int(round(value)))
        self._values[name] = float(value)
        if self.on_change is not None:
            self.on_change(name, self._values[name])
        return self._values[name]

    def wire_value(self, name: str) -> float:
        """The float sent in PARAM_VALUE (bytewise for integers, as PX4 does)."""
        v = self._values[name]
        if self._defs[name].type == PARAM_INT32:
            return int_to_bytewise_float(int(v))
        return v

    def set_from_wire(self, name: str, wire: float, wire_type: int) -> float:
        """Apply a PARAM_SET: integer params are decoded bytewise (float(5) stores 1084227584)."""
        if name not in self._defs:
            raise InputError(f"unknown parameter {name!r}")
        if self._defs[name].type == PARAM_INT32:
            return self.set(name, bytewise_float_to_int(wire))
        return self.set(name, wire)
