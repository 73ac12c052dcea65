"""The ArduPilot Copter personality against the measured ArduCopter replies and responses
(shared/reference/arducopter-sitl-response.md), on in-memory links stepped in simulation time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.link import mavlink as M
from sitl.simulator import Simulator
from sitl.steptest import metrics
from sitl.vehicle_config import SimVehicleConfig

GUIDED, LOITER, BRAKE, LAND = 4, 5, 17, 9
MASK_POS = 3576  # position only (the reference's position steps)
MASK_VEL = 3527  # velocity only


class Pilot:
    """Sends like a companion and records what the vehicle sends back."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.link = sim.link(0)
        self.sysid = sim.stacks[0].sysid

    def cmd(self, command: int, *p: float) -> None:
        pp = list(p) + [0.0] * (7 - len(p))
        self.link.inject(M.MAVLink_command_long_message(self.sysid, 1, command, 0, *pp))

    def sp(self, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), yaw: float = 0.0) -> None:
        self.link.inject(
            M.MAVLink_set_position_target_local_ned_message(
                int(self.sim.t * 1000),
                self.sysid,
                1,
                M.MAV_FRAME_LOCAL_NED,
                mask,
                *pos,
                *vel,
                0,
                0,
                0,
                yaw,
                0.0,
            )
        )

    def run(self, seconds: float, send=None, period_s: float = 0.05, rec: list | None = None) -> None:
        sim = self.sim
        per = max(1, int(round(period_s / sim.dt)))
        per_rec = int(round(0.02 / sim.dt))
        for k in range(int(round(seconds / sim.dt))):
            if send is not None and k % per == 0:
                send()
            if rec is not None and k % per_rec == 0:
                s, d = sim.plant.sens, sim.plant.dyn
                rec.append((sim.t, s.pos_est[0].copy(), d.pos[0].copy(), d.vel[0].copy(), d.q[0].copy(),
                            s.raw_pos[0].copy()))
            sim.step()

    def acks(self, command: int) -> list[int]:
        return [m.result for m in self.link.outbox if m.get_type() == "COMMAND_ACK" and m.command == command]

    def texts(self) -> list[str]:
        return [m.text for m in self.link.outbox if m.get_type() == "STATUSTEXT"]

    def types(self) -> set[str]:
        return {m.get_type() for m in self.link.outbox}


# The reference's conditions: ArduPilot SITL's "+" copter has almost no drag at these speeds
# (quadratic, 45 deg at 15 m/s: ~0.06 m/s^2 per m/s at 1.3 m/s) and its EKF output, fed by simulated
# GPS, is within cm of the truth. Our default airframe is PX4 SIH's (1 N per m/s on 1 kg) with a
# drifting, lagging flow estimate; the autopilot personality is what the comparison is about.
REFERENCE_CONDITIONS = SimVehicleConfig(
    drag_n_per_m_s=0.06,
    est_flow_scale_error=0.0,
    est_vel_bias_walk_m_s_sqrt_s=0.0,
    est_attitude_bias_deg=0.0,
    est_lag_s=0.0,
)


def _sim(config: SimVehicleConfig | None = None, **params: float) -> Simulator:
    return Simulator(
        vehicles=[(0.0, 0.0, 0.0)],
        transport="loopback",
        gcs_link=False,
        personality="ardupilot",
        param_overrides=params or None,
        vehicle_config=config,
    )


def _airborne_in_guided(settle_s: float, config: SimVehicleConfig | None = None) -> tuple[Simulator, Pilot]:
    """Boot (estimate ready at 1 s), GUIDED, arm, NAV_TAKEOFF to 2 m and settle_s to get there."""
    sim = _sim(config, SIM_EKF_READY_S=1.0)
    pilot = Pilot(sim)
    pilot.run(1.2)
    pilot.cmd(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    pilot.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    pilot.run(0.5)
    pilot.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    pilot.run(settle_s)
    return sim, pilot


def test_ardupilot_heartbeat_and_command_replies_before_the_position_estimate_match_arducopter() -> None:
    sim = _sim(SIM_EKF_READY_S=30.0)
    pilot = Pilot(sim)
    pilot.run(2.5)
    hb = [m for m in pilot.link.outbox if m.get_type() == "HEARTBEAT"][-1]
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == 0  # STABILIZE at boot
    # Nothing but HEARTBEAT and TIMESYNC without SET_MESSAGE_INTERVAL.
    assert pilot.types() <= {"HEARTBEAT", "TIMESYNC"}
    pilot.cmd(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    pilot.run(0.1)
    assert pilot.acks(M.MAV_CMD_DO_SET_MODE) == [0]  # one ACK (PX4 sends two), GUIDED accepted disarmed
    pilot.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    pilot.run(0.1)
    assert pilot.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_FAILED]
    assert any("Need Position Estimate" in t for t in pilot.texts())
    pilot.cmd(M.MAV_CMD_DO_SET_MODE, 1, 99)
    pilot.run(0.1)
    assert pilot.acks(M.MAV_CMD_DO_SET_MODE)[-1] == M.MAV_RESULT_FAILED
    assert any("No such mode 99" in t for t in pilot.texts())
    pilot.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    pilot.run(0.1)
    assert pilot.acks(M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_FAILED]  # disarmed
    assert not sim.stacks[0].armed and sim.stacks[0].custom_mode() == GUIDED
    # Parameters travel as float casts (ArduPilot), not PX4's bytewise integers.
    pilot.link.inject(M.MAVLink_param_set_message(pilot.sysid, 1, b"FS_GCS_ENABLE", 7.0, 2))
    pilot.run(0.05)
    pv = [m for m in pilot.link.outbox if m.get_type() == "PARAM_VALUE"][-1]
    assert pv.param_id == "FS_GCS_ENABLE" and pv.param_value == 7.0 and pv.param_type == 2


def test_a_setpoint_outside_guided_is_dropped_silently_and_never_applied_later() -> None:
    sim, pilot = _airborne_in_guided(7.0)
    assert -sim.plant.dyn.pos[0, 2] == pytest.approx(2.0, abs=0.15)
    pilot.cmd(M.MAV_CMD_DO_SET_MODE, 1, LOITER)
    pilot.run(1.0)
    here = sim.plant.dyn.pos[0].copy()
    n_out = len(pilot.link.outbox)
    pilot.run(2.0, lambda: pilot.sp(MASK_POS, (here[0] + 2.0, here[1], -2.0)))
    assert not any(m.get_type() == "COMMAND_ACK" for m in pilot.link.outbox[n_out:])
    assert np.linalg.norm(sim.plant.dyn.pos[0, :2] - here[:2]) < 0.1
    assert sim.stacks[0].counters["dropped_outside_guided"] >= 39
    pilot.cmd(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    pilot.run(3.0)
    assert np.linalg.norm(sim.plant.dyn.pos[0, :2] - here[:2]) < 0.15  # holds: the old target is gone


@pytest.fixture(scope="module")
def flown() -> dict:
    """GUIDED takeoff to 2 m, a 2 m position step, then 1 m/s velocity setpoints that stop."""
    sim, pilot = _airborne_in_guided(8.0, REFERENCE_CONDITIONS)
    out: dict = {"takeoff_alt_m": -float(sim.plant.dyn.pos[0, 2])}
    est = sim.plant.sens.pos_est[0].copy()
    t0 = sim.t
    rec: list = []
    pilot.run(8.0, lambda: pilot.sp(MASK_POS, (est[0] + 2.0, est[1], -2.0)), rec=rec)
    # Measured on the true position: the reference's LOCAL_POSITION_NED is ArduPilot's EKF output
    # (output predictor, cm from the truth in SITL), while our emulated estimate lags by est_lag_s.
    x0 = float(rec[0][2][0])
    out["step"] = metrics(
        [(r[0], r[2][0], float(np.linalg.norm(r[3][:2])), _tilt_deg(r[4])) for r in rec], t0, x0, 2.0
    )
    rec = []
    pilot.run(5.0, lambda: pilot.sp(MASK_VEL, vel=(1.0, 0.0, 0.0)), period_s=0.1, rec=rec)
    pilot.run(6.0, rec=rec)
    t_last = sim.stacks[0].t_vel_update  # when the last velocity setpoint reached the vehicle
    t = np.array([r[0] for r in rec]) - t_last
    speed = np.array([np.linalg.norm(r[3][:2]) for r in rec])
    pos = np.array([r[2] for r in rec])
    after = t >= 0
    v_before = float(speed[np.nonzero(after)[0][0]])
    out["cruise_m_s"] = v_before
    out["braking_visible_s"] = float(t[np.nonzero(after & (speed < 0.95 * v_before))[0][0]])
    out["stopped_s"] = float(t[np.nonzero(after & (speed < 0.05))[0][0]])
    out["travel_after_last_m"] = float(np.linalg.norm(pos[-1, :2] - pos[np.nonzero(after)[0][0], :2]))
    return out


def _tilt_deg(q: np.ndarray) -> float:
    w, x, y, z = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def _within(value: float, ref: float, frac: float = 0.30) -> bool:
    return abs(value - ref) <= frac * abs(ref)


@pytest.mark.slow
def test_guided_2m_step_matches_arducopter_within_30_percent(flown: dict) -> None:
    s = flown["step"]
    assert flown["takeoff_alt_m"] == pytest.approx(2.0, abs=0.1)
    # Reference: t10 0.73 s, t90 2.19 s, overshoot 3.9-6.8 %, peak speed 1.3 m/s, peak tilt 14.5 deg.
    assert _within(s.t10_s, 0.73), s
    assert _within(s.t90_s, 2.19), s
    assert _within(s.peak_speed_m_s, 1.3), s
    assert _within(s.peak_tilt_deg, 14.5), s
    assert _within(s.dead_time_s, 0.33), s
    assert 0.7 * 0.039 <= s.overshoot <= 1.3 * 0.068, s


@pytest.mark.slow
def test_guided_2m_step_on_the_default_airframe_and_flow_estimate_stays_arducopter_like() -> None:
    """The same step on PX4 SIH's draggy airframe with the emulated flow estimate, measured on the
    current (integrated-flow) estimate the step was commanded in: the personality hides the estimate's
    0.18 s fusion lag and the drag, so timing and overshoot stay in the band. Peak tilt is left out:
    flying the same path against 1 N per m/s of drag takes ~4 deg more."""
    sim, pilot = _airborne_in_guided(8.0)
    sens = sim.plant.sens
    x0 = float(sens.raw_pos[0, 0])
    target = (float(sens.pos_est[0, 0]) + 2.0, float(sens.pos_est[0, 1]), -2.0)
    t0 = sim.t
    rec: list = []
    pilot.run(8.0, lambda: pilot.sp(MASK_POS, target), rec=rec)
    # r[5]: the integrated flow, i.e. the estimate before its fusion lag
    s = metrics([(r[0], r[5][0], float(np.linalg.norm(r[3][:2])), _tilt_deg(r[4])) for r in rec], t0, x0, 2.0)
    assert _within(s.dead_time_s, 0.33), s
    assert _within(s.t10_s, 0.73), s
    assert _within(s.t90_s, 2.19), s
    assert _within(s.peak_speed_m_s, 1.3), s
    assert 0.7 * 0.039 <= s.overshoot <= 1.3 * 0.068, s


@pytest.mark.slow
def test_velocity_target_times_out_after_3_s_and_brakes_to_a_stop_like_arducopter(flown: dict) -> None:
    assert flown["cruise_m_s"] == pytest.approx(1.0, abs=0.1)
    # Reference (0 = last setpoint): braking visible 3.24 s, below 0.05 m/s at 4.4 s, 3.7 m travelled.
    assert _within(flown["braking_visible_s"], 3.24), flown
    assert flown["braking_visible_s"] > 3.0, flown  # not before GUID_TIMEOUT
    assert _within(flown["stopped_s"], 4.4), flown
    assert _within(flown["travel_after_last_m"], 3.7), flown
