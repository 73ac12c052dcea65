"""Map (ENU) <-> autopilot LOCAL_NED conversion and SET_POSITION_TARGET type_mask construction."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_bridge.errors import BridgeInputError
from swarmpilot.geometry import frames as geo

Vec3 = tuple[float, float, float]

# POSITION_TARGET_TYPEMASK bits (MAVLink common.xml).
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
IGNORE_POS = IGNORE_PX | IGNORE_PY | IGNORE_PZ
IGNORE_VEL = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACC = IGNORE_AX | IGNORE_AY | IGNORE_AZ

MASK_POSITION_YAW = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE  # 2552
MASK_POSITION = MASK_POSITION_YAW | IGNORE_YAW  # 3576
MASK_VELOCITY = IGNORE_POS | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE  # 3527


# Scalar versions of swarmpilot.geometry.frames for one vector: the daemon converts every telemetry
# sample and setpoint, and numpy on a 3-vector cost ~10 us a call (a quarter of a ten-vehicle daemon's
# loop, /tmp/v4d.raw). tests/unit/firmware_bridge/test_frames.py checks them against geo.

_TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi) (geo.wrap_angle_rad)."""
    return (float(a) + math.pi) % _TWO_PI - math.pi


def _vec3(name: str, v: Sequence[float]) -> Vec3:
    try:
        x, y, z = (float(c) for c in v)
    except (TypeError, ValueError):
        raise BridgeInputError(f"{name} must be three numbers, got {v!r}") from None
    if not all(math.isfinite(c) for c in (x, y, z)):
        raise BridgeInputError(f"{name} must be finite, got {v!r}")
    return (x, y, z)


def _swap(v: Sequence[float], name: str) -> Vec3:
    """(a, b, c) -> (b, a, -c): ENU <-> NED, its own inverse."""
    if len(v) != 3:
        raise geo.GeometryError(f"{name}: expected shape (..., 3), got ({len(v)},)")
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise geo.GeometryError(f"{name}: must be finite")
    return (y, x, -z)


def enu_to_ned(v: Sequence[float]) -> Vec3:
    return _swap(v, "v")


def ned_to_enu(v: Sequence[float]) -> Vec3:
    return _swap(v, "v")


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (CCW from east) -> NED yaw (CW from north)."""
    return wrap_pi(math.pi / 2.0 - float(yaw_enu_rad))


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - float(yaw_ned_rad))


@dataclass(frozen=True)
class MapSetpoint:
    """A setpoint in the map frame (ENU). Position is required; yaw None keeps the autopilot's
    heading; velocity and acceleration are optional feed-forward terms."""

    pos_map_m: Vec3
    yaw_map_rad: float | None = None
    vel_map_m_s: Vec3 | None = None
    acc_map_m_s2: Vec3 | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_map_m", _vec3("pos_map_m", self.pos_map_m))
        if self.vel_map_m_s is not None:
            object.__setattr__(self, "vel_map_m_s", _vec3("vel_map_m_s", self.vel_map_m_s))
        if self.acc_map_m_s2 is not None:
            object.__setattr__(self, "acc_map_m_s2", _vec3("acc_map_m_s2", self.acc_map_m_s2))
        if self.yaw_map_rad is not None:
            if not isinstance(self.yaw_map_rad, int | float) or not math.isfinite(self.yaw_map_rad):
                raise BridgeInputError(f"yaw_map_rad must be a finite number, got {self.yaw_map_rad!r}")
            object.__setattr__(self, "yaw_map_rad", float(self.yaw_map_rad))


@dataclass(frozen=True)
class LocalNedSetpoint:
    """What goes into SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED); ignored fields are 0."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    acc_ned_m_s2: Vec3
    yaw_ned_rad: float
    type_mask: int

    def holding(self) -> LocalNedSetpoint:
        """Same position and yaw, zero velocity and acceleration: a stop-and-hold setpoint."""
        mask = self.type_mask & (IGNORE_YAW | IGNORE_YAW_RATE)
        return LocalNedSetpoint(self.pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw_ned_rad, mask)


def type_mask_for(has_vel: bool, has_acc: bool, has_yaw: bool) -> int:
    mask = IGNORE_YAW_RATE
    if not has_vel:
        mask |= IGNORE_VEL
    if not has_acc:
        mask |= IGNORE_ACC
    if not has_yaw:
        mask |= IGNORE_YAW
    return mask


@dataclass(frozen=True)
class MapLocalFrame:
    """Where the autopilot's LOCAL_NED origin (its boot/spawn point) sits in the map (DESIGN 3).

    origin_map_m: the local origin in map coordinates, m. local_yaw_in_map_rad: rotation of the
    local frame's east axis from the map's x axis, CCW, rad (0 when the map is aligned with ENU)."""

    origin_map_m: Vec3 = (0.0, 0.0, 0.0)
    local_yaw_in_map_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin_map_m", _vec3("origin_map_m", self.origin_map_m))
        if not math.isfinite(self.local_yaw_in_map_rad):
            raise BridgeInputError("local_yaw_in_map_rad must be finite")

    def _rot(self, v: Sequence[float], angle: float) -> Vec3:
        c, s = math.cos(angle), math.sin(angle)
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))

    def map_to_ned(self, p_map_m: Sequence[float]) -> Vec3:
        d = (
            p_map_m[0] - self.origin_map_m[0],
            p_map_m[1] - self.origin_map_m[1],
            p_map_m[2] - self.origin_map_m[2],
        )
        return enu_to_ned(self._rot(d, -self.local_yaw_in_map_rad))

    def ned_to_map(self, p_ned_m: Sequence[float]) -> Vec3:
        d = self._rot(ned_to_enu(p_ned_m), self.local_yaw_in_map_rad)
        return (d[0] + self.origin_map_m[0], d[1] + self.origin_map_m[1], d[2] + self.origin_map_m[2])

    def map_vec_to_ned(self, v_map: Sequence[float]) -> Vec3:
        return enu_to_ned(self._rot(v_map, -self.local_yaw_in_map_rad))

    def ned_vec_to_map(self, v_ned: Sequence[float]) -> Vec3:
        return self._rot(ned_to_enu(v_ned), self.local_yaw_in_map_rad)

    def yaw_map_to_ned(self, yaw_map_rad: float) -> float:
        return yaw_enu_to_ned(yaw_map_rad - self.local_yaw_in_map_rad)

    def yaw_ned_to_map(self, yaw_ned_rad: float) -> float:
        return wrap_pi(yaw_ned_to_enu(yaw_ned_rad) + self.local_yaw_in_map_rad)

    def to_local(self, sp: MapSetpoint) -> LocalNedSetpoint:
        zero = (0.0, 0.0, 0.0)
        vel = self.map_vec_to_ned(sp.vel_map_m_s) if sp.vel_map_m_s is not None else zero
        acc = self.map_vec_to_ned(sp.acc_map_m_s2) if sp.acc_map_m_s2 is not None else zero
        yaw = self.yaw_map_to_ned(sp.yaw_map_rad) if sp.yaw_map_rad is not None else 0.0
        mask = type_mask_for(
            sp.vel_map_m_s is not None, sp.acc_map_m_s2 is not None, sp.yaw_map_rad is not None
        )
        return LocalNedSetpoint(self.map_to_ned(sp.pos_map_m), vel, acc, yaw, mask)
