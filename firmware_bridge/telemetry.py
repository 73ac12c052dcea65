"""Typed, timestamped telemetry decoded from MAVLink, with latest-value access and callbacks.

t_s is the receive time on the bridge's monotonic clock; time_boot_s the autopilot's own stamp."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from firmware_bridge.modes import MAV_MODE_FLAG_SAFETY_ARMED, Autopilot, mode_name

SCHEMA_VERSION = 1
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Imu:
    t_s: float
    time_boot_s: float
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    source: str  # HIGHRES_IMU, SCALED_IMU, ...


@dataclass(frozen=True)
class OpticalFlow:
    t_s: float
    time_boot_s: float
    integration_time_s: float
    flow_xy_rad: tuple[float, float]  # integrated flow about the sensor's x and y axes
    gyro_xyz_rad: Vec3  # integrated gyro over the same interval
    distance_m: float  # NaN when the sensor reports none
    quality: int  # 0 bad .. 255 best


@dataclass(frozen=True)
class Rangefinder:
    t_s: float
    time_boot_s: float
    distance_m: float
    min_distance_m: float
    max_distance_m: float
    orientation: int  # MAV_SENSOR_ORIENTATION; 25 = downward
    signal_quality: int  # 0 unknown, 1 bad .. 100 good


@dataclass(frozen=True)
class Attitude:
    t_s: float
    time_boot_s: float
    roll_rad: float
    pitch_rad: float
    yaw_ned_rad: float
    rates_frd_rad_s: Vec3


@dataclass(frozen=True)
class LocalPosition:
    t_s: float
    time_boot_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3


@dataclass(frozen=True)
class LandedState:
    t_s: float
    state: str  # UNDEFINED, ON_GROUND, IN_AIR, TAKEOFF, LANDING

    @property
    def on_ground(self) -> bool:
        return self.state == "ON_GROUND"


@dataclass(frozen=True)
class ArmedMode:
    t_s: float
    armed: bool
    mode: str
    custom_mode: int
    base_mode: int
    system_status: int
    source: str  # HEARTBEAT or CURRENT_MODE


@dataclass(frozen=True)
class Battery:
    t_s: float
    voltage_v: float  # NaN if unknown
    current_a: float  # NaN if unknown
    remaining_frac: float  # 0..1, NaN if unknown


@dataclass(frozen=True)
class StatusText:
    t_s: float
    severity: int  # MAV_SEVERITY, 0 emergency .. 7 debug
    text: str


@dataclass(frozen=True)
class AutopilotInfo:
    t_s: float
    autopilot: Autopilot
    firmware_version: str  # "1.16.0" or "" before AUTOPILOT_VERSION arrives
    capabilities: int
    vehicle_type: int  # MAV_TYPE of the HEARTBEAT


_LANDED = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
_FW_TYPE = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: ""}


def firmware_version_string(flight_sw_version: int) -> str:
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    kind = _FW_TYPE.get(flight_sw_version & 0xFF, "")
    return f"{major}.{minor}.{patch}" + (f"-{kind}" if kind else "")


def _f(x: Any) -> float:
    return float(x)


def _nan_if(value: float, invalid: float) -> float:
    return math.nan if value == invalid else value


def decode(msg: Any, t_s: float, autopilot: Autopilot) -> Any | None:
    """One pymavlink message -> a telemetry dataclass, or None if it is not telemetry we model."""
    kind = msg.get_type()
    if kind == "HIGHRES_IMU":
        return Imu(
            t_s,
            msg.time_usec * 1e-6,
            (_f(msg.xacc), _f(msg.yacc), _f(msg.zacc)),
            (_f(msg.xgyro), _f(msg.ygyro), _f(msg.zgyro)),
            kind,
        )
    if kind in ("SCALED_IMU", "SCALED_IMU2", "RAW_IMU"):
        # RAW_IMU is ArduPilot's default IMU stream; it carries the same milli-g / milli-rad/s units.
        stamp = msg.time_usec * 1e-6 if kind == "RAW_IMU" else msg.time_boot_ms * 1e-3
        g = 9.80665e-3
        return Imu(
            t_s,
            stamp,
            (msg.xacc * g, msg.yacc * g, msg.zacc * g),
            (msg.xgyro * 1e-3, msg.ygyro * 1e-3, msg.zgyro * 1e-3),
            kind,
        )
    if kind == "OPTICAL_FLOW_RAD":
        return OpticalFlow(
            t_s,
            msg.time_usec * 1e-6,
            msg.integration_time_us * 1e-6,
            (_f(msg.integrated_x), _f(msg.integrated_y)),
            (_f(msg.integrated_xgyro), _f(msg.integrated_ygyro), _f(msg.integrated_zgyro)),
            _f(msg.distance) if msg.distance > 0 else math.nan,
            int(msg.quality),
        )
    if kind == "DISTANCE_SENSOR":
        return Rangefinder(
            t_s,
            msg.time_boot_ms * 1e-3,
            msg.current_distance * 0.01,
            msg.min_distance * 0.01,
            msg.max_distance * 0.01,
            int(msg.orientation),
            int(getattr(msg, "signal_quality", 0)),
        )
    if kind == "ATTITUDE":
        return Attitude(
            t_s,
            msg.time_boot_ms * 1e-3,
            _f(msg.roll),
            _f(msg.pitch),
            _f(msg.yaw),
            (_f(msg.rollspeed), _f(msg.pitchspeed), _f(msg.yawspeed)),
        )
    if kind == "LOCAL_POSITION_NED":
        return LocalPosition(
            t_s,
            msg.time_boot_ms * 1e-3,
            (_f(msg.x), _f(msg.y), _f(msg.z)),
            (_f(msg.vx), _f(msg.vy), _f(msg.vz)),
        )
    if kind == "EXTENDED_SYS_STATE":
        return LandedState(t_s, _LANDED.get(int(msg.landed_state), "UNDEFINED"))
    if kind == "SYS_STATUS":
        return Battery(
            t_s,
            _nan_if(msg.voltage_battery, 65535) * 1e-3,
            _nan_if(msg.current_battery, -1) * 1e-2,
            _nan_if(msg.battery_remaining, -1) * 1e-2,
        )
    if kind == "BATTERY_STATUS":
        cells = [c for c in msg.voltages if c != 65535]
        volts = sum(cells) * 1e-3 if cells else math.nan
        return Battery(
            t_s, volts, _nan_if(msg.current_battery, -1) * 1e-2, _nan_if(msg.battery_remaining, -1) * 1e-2
        )
    if kind == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        return StatusText(t_s, int(msg.severity), text.rstrip("\x00"))
    if kind == "HEARTBEAT":
        return ArmedMode(
            t_s,
            bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            mode_name(autopilot, msg.custom_mode),
            int(msg.custom_mode),
            int(msg.base_mode),
            int(msg.system_status),
            kind,
        )
    return None


T = TypeVar("T")


class TelemetryStore:
    """Thread-safe latest value per telemetry type, plus callbacks run on the receive thread."""

    def __init__(self) -> None:
        self._lock = threading.RLock()  # wait_for() predicates read latest() under the lock
        self._latest: dict[type, Any] = {}
        self._callbacks: dict[type, list[Callable[[Any], None]]] = {}
        self.callback_errors = 0
        self._changed = threading.Condition(self._lock)

    def put(self, value: Any) -> None:
        with self._lock:
            self._latest[type(value)] = value
            callbacks = list(self._callbacks.get(type(value), ()))
            self._changed.notify_all()
        for cb in callbacks:
            try:
                cb(value)
            except Exception:  # a user callback must never kill the receive thread
                self.callback_errors += 1

    def latest(self, kind: type[T]) -> T | None:
        with self._lock:
            return self._latest.get(kind)

    def subscribe(self, kind: type[T], callback: Callable[[T], None]) -> Callable[[], None]:
        """Call callback(value) for every new value of kind; returns an unsubscribe function."""
        with self._lock:
            self._callbacks.setdefault(kind, []).append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._callbacks.get(kind, []):
                    self._callbacks[kind].remove(callback)

        return unsubscribe

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Block until predicate() (evaluated after each new value) holds or timeout_s passes."""
        with self._changed:
            return self._changed.wait_for(predicate, timeout=timeout_s)
