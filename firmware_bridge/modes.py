"""Flight-mode maps of PX4 (main/sub custom modes) and ArduPilot Copter (custom_mode numbers)."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from firmware_bridge.errors import BridgeInputError

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Autopilot(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    UNKNOWN = "unknown"

    @classmethod
    def from_heartbeat(cls, autopilot_field: int) -> Autopilot:
        if autopilot_field == MAV_AUTOPILOT_PX4:
            return cls.PX4
        if autopilot_field == MAV_AUTOPILOT_ARDUPILOTMEGA:
            return cls.ARDUPILOT
        return cls.UNKNOWN


# PX4: custom_mode = (sub_mode << 24) | (main_mode << 16)  (px4_custom_mode.h)
PX4_MAIN = {
    "MANUAL": 1,
    "ALTCTL": 2,
    "POSCTL": 3,
    "AUTO": 4,
    "ACRO": 5,
    "OFFBOARD": 6,
    "STABILIZED": 7,
    "RATTITUDE": 8,
}
PX4_AUTO_SUB = {
    "READY": 1,
    "TAKEOFF": 2,
    "LOITER": 3,
    "MISSION": 4,
    "RTL": 5,
    "LAND": 6,
    "FOLLOW_TARGET": 8,
    "PRECLAND": 9,
    "VTOL_TAKEOFF": 10,
}
PX4_POSCTL_SUB = {"ORBIT": 1, "SLOW": 2}
PX4_ALIASES = {
    "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER",
    "LAND": "AUTO.LAND",
    "RTL": "AUTO.RTL",
    "TAKEOFF": "AUTO.TAKEOFF",
    "MISSION": "AUTO.MISSION",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
}

# ArduPilot Copter custom_mode numbers (ArduCopter/mode.h, enum class Mode::Number).
COPTER_MODES = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "FLIP": 14,
    "AUTOTUNE": 15,
    "POSHOLD": 16,
    "BRAKE": 17,
    "THROW": 18,
    "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20,
    "SMART_RTL": 21,
    "FLOWHOLD": 22,
    "FOLLOW": 23,
    "ZIGZAG": 24,
    "SYSTEMID": 25,
    "AUTOROTATE": 26,
    "AUTO_RTL": 27,
    "TURTLE": 28,
}
COPTER_NAMES = {v: k for k, v in COPTER_MODES.items()}
COPTER_ALIASES = {"HOLD": "BRAKE", "OFFBOARD": "GUIDED", "POSITION": "LOITER"}


@dataclass(frozen=True)
class ModeCommand:
    """What DO_SET_MODE carries (param1..3) and what HEARTBEAT.custom_mode will show."""

    name: str
    custom_mode: int
    param1: float
    param2: float
    param3: float


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return ((sub & 0xFF) << 24) | ((main & 0xFF) << 16)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 custom_mode -> 'AUTO.LOITER', 'OFFBOARD', ...; unknown ones as 'PX4(main,sub)'."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    main_name = next((k for k, v in PX4_MAIN.items() if v == main), None)
    if main_name is None:
        return f"PX4({main},{sub})"
    if main_name == "AUTO":
        sub_name = next((k for k, v in PX4_AUTO_SUB.items() if v == sub), None)
        return f"AUTO.{sub_name}" if sub_name else f"AUTO({sub})"
    if main_name == "POSCTL" and sub:
        sub_name = next((k for k, v in PX4_POSCTL_SUB.items() if v == sub), None)
        return f"POSCTL.{sub_name}" if sub_name else f"POSCTL({sub})"
    return main_name


def copter_mode_name(custom_mode: int) -> str:
    return COPTER_NAMES.get(custom_mode, f"COPTER({custom_mode})")


def mode_name(autopilot: Autopilot, custom_mode: int) -> str:
    if autopilot is Autopilot.PX4:
        return px4_mode_name(custom_mode)
    if autopilot is Autopilot.ARDUPILOT:
        return copter_mode_name(custom_mode)
    return f"custom({custom_mode})"


def mode_command(autopilot: Autopilot, name: str, armed: bool = False) -> ModeCommand:
    """Resolve a mode name (or alias such as HOLD) to DO_SET_MODE parameters for this autopilot."""
    key = name.strip().upper()
    base = float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))
    if autopilot is Autopilot.PX4:
        key = PX4_ALIASES.get(key, key)
        main_s, _, sub_s = key.partition(".")
        if main_s not in PX4_MAIN:
            raise BridgeInputError(f"unknown PX4 mode {name!r}")
        main = PX4_MAIN[main_s]
        sub = 0
        if sub_s:
            table = PX4_AUTO_SUB if main_s == "AUTO" else PX4_POSCTL_SUB if main_s == "POSCTL" else {}
            if sub_s not in table:
                raise BridgeInputError(f"unknown PX4 mode {name!r}")
            sub = table[sub_s]
        elif main_s == "AUTO":
            raise BridgeInputError(f"PX4 mode {name!r} needs a sub mode, e.g. AUTO.LOITER")
        return ModeCommand(
            px4_mode_name(px4_custom_mode(main, sub)),
            px4_custom_mode(main, sub),
            base,
            float(main),
            float(sub),
        )
    if autopilot is Autopilot.ARDUPILOT:
        key = COPTER_ALIASES.get(key, key)
        if key not in COPTER_MODES:
            raise BridgeInputError(f"unknown ArduPilot Copter mode {name!r}")
        num = COPTER_MODES[key]
        return ModeCommand(key, num, base, float(num), 0.0)
    raise BridgeInputError(f"no mode map for autopilot {autopilot.value!r}")


# Roles the bridge needs, per autopilot.
OFFBOARD_MODE = {Autopilot.PX4: "OFFBOARD", Autopilot.ARDUPILOT: "GUIDED"}
HOLD_MODE = {Autopilot.PX4: "AUTO.LOITER", Autopilot.ARDUPILOT: "BRAKE"}
LAND_MODE = {Autopilot.PX4: "AUTO.LAND", Autopilot.ARDUPILOT: "LAND"}
