"""Step-response experiments in OFFBOARD over the loopback link, measured as the reference page does."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.link import mavlink as M
from sitl.simulator import Simulator
from sitl.vehicle_config import SimVehicleConfig

MASK_POS_YAW = 2552  # position + yaw (what MAVSDK sends)
DEAD_BAND_M = 0.02  # a move smaller than this is still "dead" (the estimate's noise is ~1 cm)


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one step, as in shared/reference/px4-sitl-behaviour.md (time 0 = setpoint sent)."""

    dead_time_s: float  # first move by more than 2 cm (1 % of the reference's 2 m step) towards the target
    t10_s: float
    t90_s: float
    rise_s: float
    overshoot: float  # fraction of the step
    peak_speed_m_s: float
    peak_tilt_deg: float


def _cmd(sim: Simulator, command: int, *params: float) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    sim.link(0).inject(M.MAVLink_command_long_message(1, 1, command, 0, *p))


def _sp(sim: Simulator, n: float, e: float, d: float, yaw: float, mask: int = MASK_POS_YAW,
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    sim.link(0).inject(M.MAVLink_set_position_target_local_ned_message(
        int(sim.t * 1000), 1, 1, M.MAV_FRAME_LOCAL_NED, mask, n, e, d, *vel, 0, 0, 0, yaw, 0.0))


def _fly(sim: Simulator, seconds: float, sp: tuple, rec: list | None, axis: int) -> None:
    """Stream `sp` at 20 Hz for `seconds`, recording (t, estimate[axis], speed, tilt) at 50 Hz."""
    steps = int(round(seconds / sim.dt))
    per_sp = int(round(0.05 / sim.dt))
    per_rec = int(round(0.02 / sim.dt))
    from sitl.dynamics import quat_to_euler

    for k in range(steps):
        if k % per_sp == 0:
            _sp(sim, *sp)
        if rec is not None and k % per_rec == 0:
            s = sim.plant.sens
            r, p, _ = quat_to_euler(sim.plant.dyn.q[0])
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p)))))
            spd = abs(float(s.vel_est[0, 2])) if axis == 2 else float(np.linalg.norm(s.vel_est[0, :2]))
            rec.append((sim.t, float(s.pos_est[0, axis]), spd, tilt))
        sim.step()


def position_step(distance_m: float, axis: int = 0, config: SimVehicleConfig | None = None, seed: int = 0,
                  settle_s: float = 5.0, record_s: float = 6.0, alt_m: float = 2.0) -> StepMetrics:
    """Arm in OFFBOARD at alt_m, then step the LOCAL_NED setpoint along `axis` (0 north, 2 down) by
    distance_m (mask 2552, 20 Hz), recording the estimate as LOCAL_POSITION_NED reports it."""
    sim = Simulator(vehicles=[(0.0, 0.0, 0.0)], vehicle_config=config, transport="loopback", seed=seed,
                    gcs_link=False)
    sim.run_for(2.5)
    hover = (0.0, 0.0, -alt_m, 0.0)
    _fly(sim, 1.0, hover, None, axis)
    _cmd(sim, M.MAV_CMD_DO_SET_MODE, 1, 6)
    _cmd(sim, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    _fly(sim, settle_s, hover, None, axis)
    est = sim.plant.sens.pos_est[0]
    target = [float(est[0]), float(est[1]), -alt_m]
    x0 = float(est[axis])
    target[axis] = x0 + distance_m
    t0 = sim.t
    rec: list = []
    _fly(sim, record_s, (*target, 0.0), rec, axis)
    return metrics(rec, t0, x0, distance_m)


def horizontal_step(distance_m: float, config: SimVehicleConfig | None = None, seed: int = 0,
                    settle_s: float = 5.0, record_s: float = 6.0) -> StepMetrics:
    """The reference page's horizontal step: north by distance_m at 2 m altitude."""
    return position_step(distance_m, 0, config, seed, settle_s, record_s)


def metrics(rec: list, t0: float, x0: float, step: float) -> StepMetrics:
    t = np.array([r[0] for r in rec]) - t0
    x = (np.array([r[1] for r in rec]) - x0) / step
    spd = np.array([r[2] for r in rec])
    tilt = np.array([r[3] for r in rec])

    def first(level: float) -> float:
        """First time x reaches level, interpolated between the 50 Hz samples."""
        idx = np.nonzero(x >= level)[0]
        if not len(idx):
            return math.nan
        k = int(idx[0])
        if k == 0 or x[k] == x[k - 1]:
            return float(t[k])
        return float(t[k - 1] + (t[k] - t[k - 1]) * (level - x[k - 1]) / (x[k] - x[k - 1]))

    dead = first(DEAD_BAND_M / abs(step))
    t10 = first(0.1)
    t90 = first(0.9)
    return StepMetrics(dead, t10, t90, t90 - t10, max(0.0, float(x.max()) - 1.0), float(spd.max()),
                       float(tilt.max()))
