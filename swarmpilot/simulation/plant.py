"""Follower plant: second-order point-mass vehicles tracking setpoints with velocity/acceleration limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmpilot.errors import InputError


@dataclass(frozen=True)
class PlantParams:
    """Tracking controller and limits of every simulated follower.

    Acceleration command: a = a_ff + kp * (p_d - p) + kd * (v_d - v) + noise, then limited.
    kp_1_s2, kd_1_s: position / velocity gains (1/s^2, 1/s; the defaults are critically damped at
    2 rad/s); v_h_max_m_s, v_v_max_m_s: speed limits (m/s); a_h_max_m_s2, a_v_max_m_s2: acceleration
    limits (m/s^2); accel_noise_m_s2: 1-sigma white acceleration disturbance (m/s^2, wind and
    turbulence); yaw_rate_max_rad_s: yaw slew limit; yaw_gain_1_s: yaw tracking gain.
    """

    kp_1_s2: float = 4.0
    kd_1_s: float = 4.0
    v_h_max_m_s: float = 2.0
    v_v_max_m_s: float = 1.0
    a_h_max_m_s2: float = 3.0
    a_v_max_m_s2: float = 2.0
    accel_noise_m_s2: float = 0.05
    yaw_gain_1_s: float = 4.0
    yaw_rate_max_rad_s: float = 2.0

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if not math.isfinite(v) or v < 0.0:
                raise InputError(f"plant: {name} must be a finite number >= 0, got {v!r}")
        for name in ("v_h_max_m_s", "v_v_max_m_s", "a_h_max_m_s2", "a_v_max_m_s2"):
            if getattr(self, name) <= 0.0:
                raise InputError(f"plant: {name} must be > 0")


def _limit_horizontal(v: np.ndarray, vmax: float) -> np.ndarray:
    n = np.linalg.norm(v[:, :2], axis=1)
    scale = np.where(n > vmax, vmax / np.maximum(n, 1e-12), 1.0)
    out = v.copy()
    out[:, :2] *= scale[:, None]
    return out


class FollowerPlant:
    """n followers; step(dt, setpoints) advances them by semi-implicit Euler. Deterministic per seed."""

    def __init__(self, pos_map_m: np.ndarray, yaw_rad: np.ndarray, params: PlantParams | None = None,
                 seed: int = 0) -> None:
        pos = np.array(pos_map_m, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise InputError("plant: positions must be (n, 3)")
        self.params = params or PlantParams()
        self.pos_map_m = pos
        self.vel_map_m_s = np.zeros_like(pos)
        self.yaw_rad = np.array(yaw_rad, dtype=float).reshape(pos.shape[0])
        self._rng = np.random.default_rng(seed)

    def step(self, dt_s: float, pos_d: np.ndarray, vel_d: np.ndarray, acc_d: np.ndarray,
             yaw_d: np.ndarray) -> None:
        p = self.params
        a = acc_d + p.kp_1_s2 * (pos_d - self.pos_map_m) + p.kd_1_s * (vel_d - self.vel_map_m_s)
        if p.accel_noise_m_s2 > 0.0:
            a = a + self._rng.normal(0.0, p.accel_noise_m_s2, a.shape)
        a = _limit_horizontal(a, p.a_h_max_m_s2)
        a[:, 2] = np.clip(a[:, 2], -p.a_v_max_m_s2, p.a_v_max_m_s2)
        v = _limit_horizontal(self.vel_map_m_s + a * dt_s, p.v_h_max_m_s)
        v[:, 2] = np.clip(v[:, 2], -p.v_v_max_m_s, p.v_v_max_m_s)
        self.vel_map_m_s = v
        self.pos_map_m = self.pos_map_m + v * dt_s
        err = (np.asarray(yaw_d, dtype=float) - self.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        rate = np.clip(p.yaw_gain_1_s * err, -p.yaw_rate_max_rad_s, p.yaw_rate_max_rad_s)
        self.yaw_rad = self.yaw_rad + rate * dt_s
