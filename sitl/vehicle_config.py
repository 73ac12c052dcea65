"""Physical and sensor description of a simulated vehicle (config/vehicles/*.yaml)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from swarmpilot.errors import ConfigError, InputError


@dataclass(frozen=True)
class SimVehicleConfig:
    """One airframe. Defaults are PX4 SIH's quadrotor (airframe 10040)."""

    name: str = "sih-quadx"
    mass_kg: float = 1.0
    inertia_kg_m2: tuple[float, float, float] = (0.025, 0.025, 0.030)  # Ixx, Iyy, Izz (FRD body)
    motor_max_thrust_n: float = 5.0  # per motor (SIH_T_MAX)
    motor_max_torque_nm: float = 0.1  # per motor yaw reaction torque (SIH_Q_MAX)
    motor_tau_s: float = 0.05  # first-order motor time constant (SIH_T_TAU)
    arm_length_m: float = 0.2  # roll/pitch moment arm (SIH_L_ROLL, SIH_L_PITCH)
    drag_n_per_m_s: float = 1.0  # linear drag against air-relative velocity (SIH_KDV)
    angular_drag_nm_per_rad_s: float = 0.025  # angular damper (SIH_KDW)
    radius_m: float = 0.15  # collision radius (sphere around the centre)
    # Sensors (1-sigma white noise unless named bias).
    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: float = 0.02
    gyro_noise_rad_s: float = 0.003
    gyro_bias_rad_s: float = 0.001
    flow_rate_hz: float = 15.0  # PX4Flow integration rate (10-20 Hz)
    flow_noise_rad_s: float = 0.02  # noise on the integrated flow rate
    range_noise_m: float = 0.01
    range_min_m: float = 0.05
    range_max_m: float = 8.0
    # Emulated onboard estimate (EKF2 on flow + range, no GPS).
    est_vel_bias_walk_m_s_sqrt_s: float = 0.006  # random walk of the flow velocity bias
    est_flow_scale_error: float = 0.02  # 1-sigma scale error of flow velocity (per vehicle, fixed)
    est_attitude_bias_deg: float = 0.7  # tilt error of the attitude estimate (makes level drift)
    est_z_noise_m: float = 0.01
    # First-order lag of the horizontal position estimate behind the integrated flow (EKF2 fuses flow
    # late and corrects its output with a time constant); it is what gives the measured PX4 step
    # response its overshoot (tests/unit/sitl/test_step_response.py).
    est_lag_s: float = 0.18
    est_z_lag_s: float = 0.0  # the same for the height estimate (rangefinder)
    # Flight-stack timing.
    boot_ready_s: float = 2.0  # arming checks pass this long after boot (reference: ~1.5-3 s)
    setpoint_latency_s: float = 0.005  # MAVLink -> trajectory_setpoint -> controller delay
    # Battery.
    battery_capacity_mah: float = 5000.0
    battery_cells: int = 4
    hover_current_a: float = 10.0  # current at hover thrust; scales with thrust

    def __post_init__(self) -> None:
        positives = ("mass_kg", "motor_max_thrust_n", "motor_max_torque_nm", "motor_tau_s", "arm_length_m",
                     "radius_m", "flow_rate_hz", "range_max_m", "battery_capacity_mah")
        for name in positives:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"vehicle {self.name}: {name} must be a positive number, got {v!r}")
        if len(self.inertia_kg_m2) != 3 or any(not (i > 0) for i in self.inertia_kg_m2):
            raise InputError(f"vehicle {self.name}: inertia_kg_m2 must be three positive numbers")
        if 4 * self.motor_max_thrust_n <= self.mass_kg * 9.81:
            raise InputError(f"vehicle {self.name}: 4 x motor_max_thrust_n cannot lift mass_kg")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and (not math.isfinite(v) or v < 0):
                raise InputError(f"vehicle {self.name}: {f.name} must be finite and >= 0, got {v!r}")

    @property
    def hover_thrust(self) -> float:
        """Normalized per-motor command that hovers (PX4's hover thrust)."""
        return self.mass_kg * 9.81 / (4 * self.motor_max_thrust_n)

    def with_(self, **changes: Any) -> SimVehicleConfig:
        return replace(self, **changes)


@dataclass(frozen=True)
class Wind:
    """Steady wind plus gusts, in the map frame (ENU). Gusts: first-order filtered noise."""

    mean_map_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 2.0

    def __post_init__(self) -> None:
        if len(self.mean_map_m_s) != 3 or self.gust_sigma_m_s < 0 or self.gust_tau_s <= 0:
            raise InputError("wind: mean_map_m_s needs 3 numbers, gust_sigma_m_s >= 0, gust_tau_s > 0")


_FIELDS = {f.name: f for f in fields(SimVehicleConfig)}
_DEFAULT_DIR = Path(__file__).resolve().parent.parent / "config" / "vehicles"


def vehicle_from_mapping(data: Any, name: str) -> SimVehicleConfig:
    """Build a SimVehicleConfig from a parsed vehicle file (version 1)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: a vehicle file must be a mapping")
    if data.get("version") != 1:
        raise ConfigError(f"{name}: version must be 1, got {data.get('version')!r}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "version":
            continue
        if key not in _FIELDS:
            raise ConfigError(f"{name}: unknown key {key!r}")
        if key == "inertia_kg_m2":
            if not isinstance(value, list | tuple) or len(value) != 3:
                raise ConfigError(f"{name}: inertia_kg_m2 must be a list of 3 numbers")
            value = tuple(float(v) for v in value)
        elif key == "name":
            value = str(value)
        elif key == "battery_cells":
            value = int(value)
        else:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{name}: {key} must be a number, got {value!r}")
            value = float(value)
        kwargs[key] = value
    try:
        return SimVehicleConfig(**kwargs)
    except InputError as exc:
        raise ConfigError(f"{name}: {exc}") from None


def load_vehicle(path: str | os.PathLike[str]) -> SimVehicleConfig:
    """Load a vehicle file; a bare name like 'sih-quadx' is looked up in config/vehicles/."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = _DEFAULT_DIR / f"{p.name}.yaml"
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read vehicle file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: invalid YAML ({str(exc).splitlines()[0]})") from None
    return vehicle_from_mapping(data, str(p))


__all__ = ["SimVehicleConfig", "Wind", "load_vehicle", "vehicle_from_mapping", "field"]
