"""Typed inputs and outputs of the per-vehicle filter (map frame ENU, body frame FLU, seconds, metres).

The daemon maps firmware_bridge telemetry (FRD body, NED attitude) into these; `from_frd` helpers do the
body-axis flips so the mapping is one call. Construction validates shapes only: NaN, zero distances and
similar bad values are accepted here and rejected (and counted) by the filter, so nothing raises in the
daemon's sensor path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.errors import InputError

F64 = NDArray[np.float64]
Vec3 = tuple[float, float, float]


def _vec(name: str, v: ArrayLike, n: int) -> tuple[float, ...]:
    try:
        a = np.asarray(v, dtype=float).reshape(n)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {n} numbers") from None
    return tuple(float(x) for x in a)


def _mat3(name: str, m: ArrayLike) -> F64:
    try:
        a = np.array(m, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a 3x3 matrix") from None
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ImuSample:
    """HIGHRES_IMU plus the autopilot's attitude at the same time.

    accel_flu_m_s2: specific force in the body frame (what an accelerometer reads: +9.81 up at rest).
    q_map_from_body_wxyz: attitude, rotates body FLU vectors into map ENU (see
    swarmpilot.geometry.frames.quat_enu_flu_from_ned_frd for the autopilot's NED/FRD quaternion).
    """

    t_s: float
    accel_flu_m_s2: Vec3
    q_map_from_body_wxyz: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "accel_flu_m_s2", _vec("accel_flu_m_s2", self.accel_flu_m_s2, 3))
        q = _vec("q_map_from_body_wxyz", self.q_map_from_body_wxyz, 4)
        object.__setattr__(self, "q_map_from_body_wxyz", q)

    @classmethod
    def from_frd(cls, t_s: float, accel_frd_m_s2: ArrayLike, q_map_from_body_wxyz: ArrayLike) -> ImuSample:
        a = _vec("accel_frd_m_s2", accel_frd_m_s2, 3)
        return cls(t_s, (a[0], -a[1], -a[2]), tuple(q_map_from_body_wxyz))  # type: ignore[arg-type]


@dataclass(frozen=True)
class FlowSample:
    """OPTICAL_FLOW_RAD in body FLU axes (a downward sensor aligned with the body).

    flow_xy_flu_rad: integrated optical flow about body x and y over integration_time_s; for a pure
    translation over flat ground, flow_x = v_body_y * T / d and flow_y = -v_body_x * T / d.
    gyro_xy_flu_rad: the sensor's integrated gyro over the same interval (subtracted: rotation compensation).
    distance_m: ground distance along the sensor axis (NaN if the sensor has none: the filter then uses its
    own height and tilt). t_s is the end of the integration interval. quality: 0 (bad) .. 255.
    """

    t_s: float
    integration_time_s: float
    flow_xy_flu_rad: tuple[float, float]
    gyro_xy_flu_rad: tuple[float, float]
    distance_m: float
    quality: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "flow_xy_flu_rad", _vec("flow_xy_flu_rad", self.flow_xy_flu_rad, 2))
        object.__setattr__(self, "gyro_xy_flu_rad", _vec("gyro_xy_flu_rad", self.gyro_xy_flu_rad, 2))

    @classmethod
    def from_frd(cls, t_s: float, integration_time_s: float, flow_xy_frd_rad: ArrayLike,
                 gyro_xyz_frd_rad: ArrayLike, distance_m: float, quality: int) -> FlowSample:
        """From firmware_bridge.telemetry.OpticalFlow fields (MAVLink FRD convention): y axes flip."""
        f = _vec("flow_xy_frd_rad", flow_xy_frd_rad, 2)
        g = _vec("gyro_xyz_frd_rad", gyro_xyz_frd_rad, 3)
        return cls(t_s, integration_time_s, (f[0], -f[1]), (g[0], -g[1]), distance_m, quality)


@dataclass(frozen=True)
class RangeSample:
    """DISTANCE_SENSOR pointing down (body -z): slant distance to the floor, m."""

    t_s: float
    distance_m: float
    min_distance_m: float = 0.0
    max_distance_m: float = math.inf


@dataclass(frozen=True)
class GlobalFix:
    """An occasional imprecise absolute position (map-based localization of the mission), 1-sigma per axis."""

    t_s: float
    pos_map_m: Vec3
    sigma_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_map_m", _vec("pos_map_m", self.pos_map_m, 3))


@dataclass(frozen=True)
class NeighbourEstimate:
    """A neighbour's broadcast estimate (the fields of comms VehicleState the filter needs)."""

    id: int
    t_s: float
    pos_map_m: Vec3
    vel_map_m_s: Vec3
    pos_cov_m2: F64 = field(repr=False)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_map_m", _vec("pos_map_m", self.pos_map_m, 3))
        object.__setattr__(self, "vel_map_m_s", _vec("vel_map_m_s", self.vel_map_m_s, 3))
        object.__setattr__(self, "pos_cov_m2", _mat3("pos_cov_m2", self.pos_cov_m2))

    def predicted(self, t_s: float, vel_sigma_m_s: float = 0.3) -> tuple[F64, F64]:
        """Position and covariance extrapolated to t_s with the broadcast velocity."""
        dt = t_s - self.t_s
        p = np.asarray(self.pos_map_m) + np.asarray(self.vel_map_m_s) * dt
        return p, np.asarray(self.pos_cov_m2) + np.eye(3) * (vel_sigma_m_s * dt) ** 2


@dataclass(frozen=True)
class NeighbourObservation:
    """A camera measurement of a neighbour: its centre minus the observer's centre, map axes (already
    rotated by the observer's attitude, pattern-to-centre offset added), with its covariance."""

    t_s: float
    neighbour_id: int
    rel_pos_map_m: Vec3
    rel_cov_map_m2: F64 = field(repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rel_pos_map_m", _vec("rel_pos_map_m", self.rel_pos_map_m, 3))
        object.__setattr__(self, "rel_cov_map_m2", _mat3("rel_cov_map_m2", self.rel_cov_map_m2))


@dataclass(frozen=True)
class Estimate:
    """The filter's output at t_s (what the daemon broadcasts as VehicleState)."""

    t_s: float
    pos_map_m: Vec3
    vel_map_m_s: Vec3
    accel_bias_flu_m_s2: Vec3
    flow_scale_error: float  # the flow reads (1 + this) times the true velocity
    pos_cov_m2: F64 = field(repr=False)
    cov: F64 = field(repr=False)  # full 10x10 state covariance (position, velocity, accel bias, flow scale)
