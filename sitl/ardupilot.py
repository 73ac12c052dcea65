"""ArduPilot Copter personality (`--autopilot ardupilot`): Copter mode numbers, GUIDED semantics,
ArduPilot's command replies, GCS failsafe and acceleration/jerk-limited position control.

Checked against ArduCopter's source (mode.h numbers, mode_guided.cpp: GUID_TIMEOUT zeroes velocity and
acceleration targets, position targets never time out; AP_Arming_Copter: "Need Position Estimate";
events.cpp FS_GCS_ENABLE actions; AC_PosControl: sqrt controller with WPNAV_ACCEL and PSC_JERK_XY limits)
and the measured replies in shared/reference/arducopter-sitl-response.md. Parameters are ArduPilot's
names and units (cm, cm/s, cm/s^2), cast to float on the wire (no bytewise encoding). The airframe's
inner loops are the simulator's shared cascade, tuned by the PX4 gain table kept in `airframe`.

Simulator-only parameter: SIM_EKF_READY_S, the time after boot at which the position estimate is
ready (ARM and position modes fail before it; the reference measured ~41 s with simulated GPS,
a flow + rangefinder set-up converges faster; default 5 s).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sitl.link import Link, mavlink
from sitl.params import PARAM_INT32, PARAM_REAL32, ParamDef, ParamTable
from sitl.px4 import TM_AX, TM_AY, TM_AZ, TM_VX, TM_VY, TM_VZ, TM_X, TM_Y, TM_YAW, TM_Z, Px4FlightStack

if TYPE_CHECKING:
    from sitl.simulator import Plant

M = mavlink
PARAM_INT8, PARAM_INT16 = 2, 4

# ArduCopter/mode.h, enum class Mode::Number.
STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE, LAND = 0, 1, 2, 3, 4, 5, 6, 7, 9
POSHOLD, BRAKE, SMART_RTL = 16, 17, 21
COPTER_MODE_NUMBERS = {
    0,
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    9,
    11,
    13,
    14,
    15,
    16,
    17,
    18,
    19,
    20,
    21,
    22,
    23,
    24,
    25,
    26,
    27,
    28,
}
SIMULATED_MODES = {GUIDED, LOITER, RTL, LAND, BRAKE}
NEEDS_POSITION = {GUIDED, LOITER, RTL, BRAKE, AUTO, CIRCLE, POSHOLD, SMART_RTL}
MODE_TEXT = {GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}

# ArduCopter defaults (V4.7.0-dev), in ArduPilot's units.
_COPTER_DEFAULTS: tuple[tuple[str, int, float], ...] = (
    ("MAV_SYSID", PARAM_INT16, 1),
    ("MAV_GCS_SYSID", PARAM_INT16, 255),
    ("FS_GCS_ENABLE", PARAM_INT8, 0),
    ("FS_GCS_TIMEOUT", PARAM_REAL32, 5.0),
    ("FS_OPTIONS", PARAM_INT32, 0),
    ("GUID_TIMEOUT", PARAM_REAL32, 3.0),
    ("GUID_OPTIONS", PARAM_INT32, 0),
    ("WPNAV_SPEED", PARAM_REAL32, 1000.0),
    ("WPNAV_SPEED_UP", PARAM_REAL32, 250.0),
    ("WPNAV_SPEED_DN", PARAM_REAL32, 150.0),
    ("WPNAV_ACCEL", PARAM_REAL32, 250.0),
    ("WPNAV_ACCEL_Z", PARAM_REAL32, 100.0),
    ("PSC_JERK_XY", PARAM_REAL32, 5.0),
    ("PSC_JERK_Z", PARAM_REAL32, 5.0),
    ("PSC_POSXY_P", PARAM_REAL32, 1.0),
    ("PSC_POSZ_P", PARAM_REAL32, 1.0),
    ("LOIT_BRK_ACCEL", PARAM_REAL32, 250.0),
    ("LAND_SPEED", PARAM_INT16, 50),
    ("LAND_SPEED_HIGH", PARAM_INT16, 0),
    ("DISARM_DELAY", PARAM_INT8, 10),
    ("ATC_SLEW_YAW", PARAM_REAL32, 6000.0),
    ("WP_YAW_BEHAVIOR", PARAM_INT8, 2),
    ("ARMING_CHECK", PARAM_INT32, 1),
    ("SIM_EKF_READY_S", PARAM_REAL32, 5.0),
)
AIRFRAME_GAINS = {
    "MPC_XY_P": 1.0,
    "MPC_XY_VEL_P_ACC": 2.0,
    "MPC_XY_VEL_I_ACC": 0.3,
    "MPC_XY_VEL_D_ACC": 0.5,
    "MPC_Z_P": 1.0,
    "MPC_Z_VEL_P_ACC": 5.0,
}
COPTER_PARAM_DEFS = tuple(ParamDef(n, t, float(v)) for n, t, v in _COPTER_DEFAULTS)
_INT_TYPES = {1, PARAM_INT8, 3, PARAM_INT16, 5, PARAM_INT32}

# The velocity loop's input time constant (AC_PosControl input shaping): with WPNAV_ACCEL and
# PSC_JERK_XY it reproduces the measured 1 m/s step (t90 1.24 s) and the brake after GUID_TIMEOUT.
VEL_TC_S = 0.30
POS_TC_S = 0.55  # the same behind the sqrt controller of a position target (fits the 2 m step)
BRAKE_DECEL_M_S2 = 7.5  # BRAKE_MODE_DECEL_RATE 750 cm/s^2
SETPOINT_DELAY_S = 0.02  # MAVLink -> guided target -> position controller (the reference's ~0.3 s dead
# time is mostly the jerk ramp, which the shaper produces itself)


class CopterParamTable(ParamTable):
    """ArduPilot parameters: integers travel as float casts (no PX4 bytewise encoding)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        super().__init__(COPTER_PARAM_DEFS, None)
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def set(self, name: str, value: float) -> float:
        if name in self._defs and self._defs[name].type in _INT_TYPES:
            value = float(int(round(value)))
        if name in self._defs:
            self._values[name] = float(value)
            if self.on_change is not None:
                self.on_change(name, self._values[name])
            return self._values[name]
        return super().set(name, value)  # raises InputError for an unknown name

    def wire_value(self, name: str) -> float:
        return self._values[name]

    def set_from_wire(self, name: str, wire: float, wire_type: int) -> float:
        return self.set(name, wire)


def copter_params(overrides: dict[str, float] | None = None) -> CopterParamTable:
    return CopterParamTable(overrides)


def sqrt_controller(error: float, p: float, accel: float, dt: float) -> float:
    """AC_PosControl's sqrt_controller: linear near the target, constant-deceleration far from it."""
    if accel <= 0:
        out = error * p
    elif p <= 0:
        out = math.copysign(math.sqrt(2.0 * accel * abs(error)), error)
    else:
        linear = accel / (p * p)
        if abs(error) > linear:
            out = math.copysign(math.sqrt(2.0 * accel * (abs(error) - linear / 2.0)), error)
        else:
            out = error * p
    if dt > 0 and abs(out) > abs(error) / dt:
        out = error / dt  # never step past the target in one tick
    return out


class Shaper:
    """Kinematic reference (position, velocity, acceleration; NED) limited in speed, acceleration and
    jerk, horizontally and vertically: what ArduPilot's position controller hands its PID loops."""

    def __init__(self) -> None:
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)

    def reset(self, pos: np.ndarray, vel: np.ndarray | None = None) -> None:
        self.pos = np.array(pos, dtype=float)
        self.vel = np.zeros(3) if vel is None else np.array(vel, dtype=float)
        self.acc = np.zeros(3)

    def step(
        self,
        dt: float,
        lim: dict[str, float],
        pos_target: np.ndarray | None,
        vel_target: np.ndarray,
        acc_ff: np.ndarray,
    ) -> None:
        # velocity demand: from the position error (sqrt controller) plus feed-forward, or given
        v_des = np.array(vel_target, dtype=float)
        if pos_target is not None:
            e = pos_target - self.pos
            exy = math.hypot(e[0], e[1])
            if exy > 1e-9:
                s = sqrt_controller(exy, lim["p_xy"], lim["acc_xy"], dt)
                v_des[:2] += e[:2] / exy * s
            v_des[2] += sqrt_controller(float(e[2]), lim["p_z"], lim["acc_z"], dt)
        sxy = math.hypot(v_des[0], v_des[1])
        if sxy > lim["v_xy"]:
            v_des[:2] *= lim["v_xy"] / sxy
        v_des[2] = min(max(v_des[2], -lim["v_up"]), lim["v_dn"])
        # acceleration demand toward it (input time constant), limited, then jerk-limited
        a_des = (v_des - self.vel) / (POS_TC_S if pos_target is not None else VEL_TC_S) + acc_ff
        axy = math.hypot(a_des[0], a_des[1])
        a_xy_max = lim.get("brake_xy", lim["acc_xy"])
        if axy > a_xy_max:
            a_des[:2] *= a_xy_max / axy
        a_des[2] = min(max(a_des[2], -lim["acc_z"]), lim["acc_z"])
        da = a_des - self.acc
        dxy = math.hypot(da[0], da[1])
        jxy = lim["jerk_xy"] * dt * (a_xy_max / lim["acc_xy"])
        if dxy > jxy:
            da[:2] *= jxy / dxy
        jz = lim["jerk_z"] * dt
        da[2] = min(max(da[2], -jz), jz)
        self.acc = self.acc + da
        self.vel = self.vel + self.acc * dt
        self.pos = self.pos + self.vel * dt


class CopterFlightStack(Px4FlightStack):
    """One vehicle's ArduCopter. Reuses the PX4 personality's plumbing (links, streams, telemetry
    builders, land detector, battery) and replaces modes, commands, setpoints and navigation."""

    personality = "ardupilot"

    @classmethod
    def make_params(cls, overrides: dict[str, float] | None) -> CopterParamTable:
        return CopterParamTable(overrides)

    def set_system_id(self, sysid: int) -> None:
        self.sysid = sysid
        self.params.set("MAV_SYSID", sysid)

    def __init__(self, index: int, plant: Plant, params: CopterParamTable | None = None) -> None:
        # The shared cascade in the PX4-named gain table it reads, with ArduCopter's PSC_POSXY_P 1.0,
        # PSC_VELXY_P 2.0, D 0.5, PSC_VELZ_P 5.0; I lowered from 1.0 to 0.3 because the drag is fed
        # forward (below) and a larger I overshot the measured 2 m step.
        super().__init__(index, plant, ParamTable(overrides=AIRFRAME_GAINS))
        self.airframe = self.params
        self.params = params or CopterParamTable()
        self.params.set("MAV_SYSID", self.sysid)
        self.params.on_change = None
        self.copter_mode = STABILIZE  # ArduCopter boots in STABILIZE
        self.shaper = Shaper()
        self._ref_pos_lag = np.zeros(3)  # the shaper's position through the estimator's lag
        self._prev_ref_acc = np.zeros(3)
        self.pos_target: np.ndarray | None = None
        self.vel_target = np.zeros(3)
        self.acc_target = np.zeros(3)
        self.yaw_target: float | None = None
        self.t_vel_update = -math.inf  # last setpoint carrying velocity/acceleration
        self.vel_timed_out = False
        self.takeoff_target_z: float | None = None
        self.t_last_gcs_hb: float | None = None
        self.gcs_failsafe = False
        self.yaw_ref = 0.0
        self.counters["dropped_outside_guided"] = 0

    # ---------- wiring ----------
    def add_link(self, link: Link, kind: str, t: float) -> None:
        # ArduPilot streams nothing unasked but HEARTBEAT (and TIMESYNC); companions must request.
        from sitl.px4 import _LinkState

        self.links.append(
            _LinkState(link, {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_TIMESYNC: 1.0}, t)
        )

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith(("MPC_", "MC_")):
            self.plant.ctrl.gains.load(self.i, self.airframe)

    # ---------- state ----------
    @property
    def mode(self) -> tuple[int, int]:
        return (self.copter_mode, 0)  # the land detector and emit() compare modes by value

    def ekf_ready(self, t: float) -> bool:
        return t >= self.params["SIM_EKF_READY_S"]

    def custom_mode(self) -> int:
        return self.copter_mode

    def base_mode(self) -> int:
        bm = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.copter_mode in (GUIDED, AUTO, RTL, LAND, BRAKE, SMART_RTL):
            bm |= M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_AUTO_ENABLED
        else:
            bm |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        return bm

    def system_status(self, t: float) -> int:
        if self.crashed:
            return M.MAV_STATE_EMERGENCY
        if self.gcs_failsafe:
            return M.MAV_STATE_CRITICAL
        if self.armed:
            return M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        if self.landed or (self.t_landed_since is not None and not self.armed):
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.takeoff_target_z is not None and self.armed:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.copter_mode == LAND and self.armed:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    # ---------- incoming ----------
    def handle(self, msg: mavlink.MAVLink_message, link: Link, t: float) -> None:
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.get_srcSystem() == int(self.params["MAV_GCS_SYSID"]):
                self.t_last_gcs_hb = t
            return
        tgt = getattr(msg, "target_system", None)
        if tgt not in (None, 0, self.sysid):
            return
        if mid == M.MAVLINK_MSG_ID_PARAM_SET:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            if name in self.params and math.isfinite(msg.param_value):
                self.params.set_from_wire(name, msg.param_value, msg.param_type)
                link.send(self._param_value(name))
            return  # ArduPilot ignores unknown names
        if mid == M.MAVLINK_MSG_ID_SET_MODE:
            if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._try_copter_mode(int(msg.custom_mode), t)
            return
        super().handle(msg, link, t)

    def _param_value(self, name: str) -> mavlink.MAVLink_message:
        return M.MAVLink_param_value_message(
            name.encode(),
            self.params.wire_value(name),
            self.params.type_of(name),
            self.params.count(),
            self.params.index(name),
        )

    def _command(self, cmd: int, p: list[float], link: Link, t: float, msg: mavlink.MAVLink_message) -> None:
        res = M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            res = self._arm_disarm(p[0] > 0.5, abs(p[1] - 21196) < 0.5, t)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            # One ACK (ArduPilot), unlike PX4's two.
            if int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                res = self._try_copter_mode(int(p[1]), t)
            else:
                res = M.MAV_RESULT_FAILED
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            res = self._takeoff(p[6], t)
        elif cmd == M.MAV_CMD_NAV_LAND:
            res = self._try_copter_mode(LAND, t)
        elif cmd in (
            M.MAV_CMD_SET_MESSAGE_INTERVAL,
            M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            M.MAV_CMD_DO_SET_HOME,
        ):
            super()._command(cmd, p, link, t, msg)
            return
        else:
            self.counters["unsupported_commands"] += 1
            res = M.MAV_RESULT_UNSUPPORTED
        self._ack(link, cmd, res, msg)

    def _set_interval(self, mid: int, interval_us: float, link: Link, t: float) -> int:
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            for ls in self.links:
                if ls.link is link and interval_us > 0.5:
                    ls.streams[mid].interval = interval_us * 1e-6
            return M.MAV_RESULT_ACCEPTED
        return super()._set_interval(mid, interval_us, link, t)

    def _arm_disarm(self, arm: bool, force: bool, t: float) -> int:
        if arm:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            if self.crashed:
                return M.MAV_RESULT_FAILED
            if not force and self.params["ARMING_CHECK"] != 0:
                if self.copter_mode in NEEDS_POSITION and not self.ekf_ready(t):
                    self._statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
                    return M.MAV_RESULT_FAILED
                if self.copter_mode not in SIMULATED_MODES - {RTL, BRAKE}:
                    self._statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                    return M.MAV_RESULT_FAILED
            self.armed = True
            self.t_arm = t
            self.took_off = False
            pos, _, yaw = self._est()
            self.shaper.reset(pos)
            self.pos_target = pos.copy()
            self.yaw_ref = yaw
            self.yaw_target = yaw
            self.plant.ctrl.reset(self.i)
            self._statustext(M.MAV_SEVERITY_INFO, "Arming motors")
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Disarm: not landed")
            return M.MAV_RESULT_FAILED
        self._disarm()
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        self.takeoff_target_z = None
        self.gcs_failsafe = False
        self._statustext(M.MAV_SEVERITY_INFO, "Disarming motors")

    def _try_copter_mode(self, number: int, t: float) -> int:
        if number not in COPTER_MODE_NUMBERS:
            self._statustext(M.MAV_SEVERITY_WARNING, f"No such mode {number}")
            return M.MAV_RESULT_FAILED
        if self.crashed:
            return M.MAV_RESULT_FAILED
        if number not in SIMULATED_MODES:
            self._statustext(
                M.MAV_SEVERITY_WARNING, f"Flight mode change failed (mode {number} not simulated)"
            )
            return M.MAV_RESULT_FAILED
        # GUIDED is accepted while disarmed before the EKF is ready (reference); position modes
        # that must act at once (LOITER, BRAKE, RTL) need the estimate.
        if number in NEEDS_POSITION and number != GUIDED and not self.ekf_ready(t):
            self._statustext(
                M.MAV_SEVERITY_WARNING, f"Mode change to {MODE_TEXT[number]} failed: requires position"
            )
            return M.MAV_RESULT_FAILED
        self._enter(number, t)
        return M.MAV_RESULT_ACCEPTED

    def _enter(self, number: int, t: float) -> None:
        if number == self.copter_mode:
            return
        pos, _, yaw = self._est()
        if not self.armed or self.landed:
            self.shaper.reset(pos)
        self.copter_mode = number
        self.takeoff_target_z = None
        self.yaw_target = None
        # new mode starts from the stopping point of the reference, as ArduPilot's modes do
        self.pos_target = None if number in (BRAKE, LOITER, LAND) else self._stopping_point()
        self.vel_target = np.zeros(3)
        self.acc_target = np.zeros(3)
        self.vel_timed_out = False

    def _stopping_point(self) -> np.ndarray:
        s = self.shaper
        lim = self._limits()
        out = s.pos.copy()
        sp = math.hypot(s.vel[0], s.vel[1])
        if sp > 1e-6:
            d = sp * sp / (2 * lim["acc_xy"])
            out[:2] += s.vel[:2] / sp * d
        return out

    def _takeoff(self, alt_m: float, t: float) -> int:
        # ArduPilot: do_user_takeoff fails unless armed, on the ground and in a takeoff-capable mode.
        if not self.armed or self.copter_mode != GUIDED or not self.landed or not (alt_m > 0):
            return M.MAV_RESULT_FAILED
        pos, _, _ = self._est()
        self.takeoff_target_z = float(pos[2] - alt_m)
        self.pos_target = np.array([pos[0], pos[1], self.takeoff_target_z])
        self.shaper.reset(pos)
        return M.MAV_RESULT_ACCEPTED

    def _setpoint(self, msg: mavlink.MAVLink_message, t: float) -> None:
        if self.copter_mode != GUIDED:
            self.counters["dropped_outside_guided"] += 1  # silently: no ACK, not applied later
            return
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            self.counters["ignored_setpoints"] += 1
            return
        tm = msg.type_mask
        use_pos = not (tm & (TM_X | TM_Y | TM_Z))
        use_vel = not (tm & (TM_VX | TM_VY | TM_VZ))
        use_acc = not (tm & (TM_AX | TM_AY | TM_AZ))
        vals = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
        if not all(math.isfinite(v) for v in vals):
            self.counters["ignored_setpoints"] += 1
            return
        if not (use_pos or use_vel or use_acc):
            self.counters["ignored_setpoints"] += 1  # ArduPilot: "Ignoring ... no position, velocity..."
            return
        pos = np.array([msg.x, msg.y, msg.z])
        if msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = pos + self._est()[0]
        self.t_last_sp = t
        self.sp_queue.append(
            (
                t + SETPOINT_DELAY_S,
                (
                    pos if use_pos else None,
                    np.array([msg.vx, msg.vy, msg.vz]) if use_vel else None,
                    np.array([msg.afx, msg.afy, msg.afz]) if use_acc else None,
                    None if tm & TM_YAW else float(msg.yaw),
                ),
            )
        )

    def _apply_setpoint(self, sp: tuple, t: float) -> None:
        pos, vel, acc, yaw = sp
        if self.copter_mode != GUIDED:
            return
        self.takeoff_target_z = None  # a new target ends a guided takeoff, as in ArduPilot
        self.pos_target = pos
        if pos is None and vel is None:
            self.pos_target = None
        self.vel_target = vel if vel is not None else np.zeros(3)
        self.acc_target = acc if acc is not None else np.zeros(3)
        if vel is not None or acc is not None:
            self.t_vel_update = t
            self.vel_timed_out = False
        if yaw is not None:
            self.yaw_target = yaw

    # ---------- periodic ----------
    def update(self, t: float, dt: float) -> None:
        ctrl = self.plant.ctrl
        dyn = self.plant.dyn
        i = self.i
        while self.sp_queue and self.sp_queue[0][0] <= t:
            self._apply_setpoint(self.sp_queue.popleft()[1], t)
        pos, vel, yaw = self._est()
        if dyn.grounded[i]:
            if self.t_landed_since is None:
                self.t_landed_since = t
        else:
            self.t_landed_since = None
            if self.armed:
                self.took_off = True
        thrust_low = ctrl.thr_sp[i, 2] > -0.9 * ctrl.hover[i] or not ctrl.active[i]
        self.landed = self.t_landed_since is not None and (t - self.t_landed_since) >= 0.3 and thrust_low
        if t - self.last_commander_t >= 0.1 - 1e-9:
            self.last_commander_t = t
            self._copter_checks(t)
        self._fly(t, dt, pos, yaw)
        if self.armed:
            thr = float(np.linalg.norm(ctrl.thr_sp[i])) if ctrl.active[i] else 0.05
            amps = self.cfg.hover_current_a * (thr / max(ctrl.hover[i], 1e-3)) ** 1.5
        else:
            amps = 0.3
        self.battery_mah += amps * dt / 3.6
        self.battery_amps = amps

    def _copter_checks(self, t: float) -> None:
        if self.crashed or not self.armed:
            return
        # GUIDED velocity/acceleration targets time out (mode_guided.cpp, GUID_TIMEOUT).
        if (
            self.copter_mode == GUIDED
            and not self.vel_timed_out
            and math.isfinite(self.t_vel_update)
            and t - self.t_vel_update > self.params["GUID_TIMEOUT"]
        ):
            self.vel_target = np.zeros(3)
            self.acc_target = np.zeros(3)
            self.vel_timed_out = True
        # GCS failsafe: our companion's HEARTBEAT (MAV_GCS_SYSID) lost for FS_GCS_TIMEOUT.
        fs = int(self.params["FS_GCS_ENABLE"])
        if (
            fs
            and not self.gcs_failsafe
            and self.t_last_gcs_hb is not None
            and t - self.t_last_gcs_hb > self.params["FS_GCS_TIMEOUT"]
        ):
            self.gcs_failsafe = True
            if self.landed:
                self._statustext(M.MAV_SEVERITY_WARNING, "GCS Failsafe - Disarming")
                self._disarm()
                return
            action = BRAKE if fs == 7 else LAND  # no RTL/SmartRTL without a home: they land
            self._statustext(M.MAV_SEVERITY_WARNING, f"GCS Failsafe - {MODE_TEXT[action].capitalize()}")
            self._enter(action, t)
        if self.gcs_failsafe and self.t_last_gcs_hb is not None and t - self.t_last_gcs_hb < 1.0:
            self.gcs_failsafe = False  # cleared, mode is not restored (as ArduPilot)
        # Land complete in LAND: disarm. Armed on the ground without taking off: DISARM_DELAY.
        if self.landed:
            if self.copter_mode == LAND and self.took_off:
                self._disarm()
            elif (
                not self.took_off
                and self.takeoff_target_z is None
                and t - self.t_arm >= self.params["DISARM_DELAY"] > 0
            ):
                self._disarm()

    def _limits(self) -> dict[str, float]:
        p = self.params
        return {
            "p_xy": p["PSC_POSXY_P"],
            "p_z": p["PSC_POSZ_P"],
            "acc_xy": p["WPNAV_ACCEL"] / 100.0,
            "acc_z": p["WPNAV_ACCEL_Z"] / 100.0,
            "jerk_xy": p["PSC_JERK_XY"],
            "jerk_z": p["PSC_JERK_Z"],
            "v_xy": p["WPNAV_SPEED"] / 100.0,
            "v_up": p["WPNAV_SPEED_UP"] / 100.0,
            "v_dn": p["WPNAV_SPEED_DN"] / 100.0,
        }

    def _fly(self, t: float, dt: float, pos: np.ndarray, yaw: float) -> None:
        ctrl = self.plant.ctrl
        i = self.i
        ctrl.armed[i] = self.armed and not self.crashed
        if not ctrl.armed[i]:
            ctrl.active[i] = False
            self.shaper.reset(pos)
            self.yaw_ref = yaw
            return
        lim = self._limits()
        mode = self.copter_mode
        pos_target = self.pos_target
        vel_target = self.vel_target.copy()
        acc_ff = self.acc_target.copy()
        if mode in (BRAKE, LOITER):
            pos_target = None
            vel_target = np.zeros(3)
            acc_ff = np.zeros(3)
            if mode == BRAKE:
                lim["brake_xy"] = BRAKE_DECEL_M_S2
        elif mode == LAND:
            pos_target = None
            vel_target = np.array([0.0, 0.0, self.params["LAND_SPEED"] / 100.0])
            acc_ff = np.zeros(3)
            lim["v_dn"] = max(lim["v_dn"], vel_target[2])
        elif mode == RTL:
            home = np.array([0.0, 0.0, min(self.shaper.pos[2], -1.0)])
            pos_target = home
            if math.hypot(*(self.shaper.pos[:2] - home[:2])) < 0.2 and np.linalg.norm(self.shaper.vel) < 0.1:
                self._enter(LAND, t)
        # On the ground the motors idle until a target asks to climb (takeoff).
        wants_up = (
            self.takeoff_target_z is not None
            or (pos_target is not None and pos_target[2] < pos[2] - 0.2)
            or vel_target[2] < -0.1
        )
        if self.landed and not (wants_up and t - self.t_arm >= 0.5):
            ctrl.active[i] = False
            self.shaper.reset(pos)
            self.yaw_ref = yaw
            return
        if not ctrl.active[i]:
            ctrl.reset(i)
            self.shaper.reset(pos)
            self._ref_pos_lag = np.array(pos, dtype=float)
            self._prev_ref_acc = np.zeros(3)
        if self.takeoff_target_z is not None and abs(self.shaper.pos[2] - self.takeoff_target_z) < 0.02:
            self.takeoff_target_z = None  # takeoff complete: hold the position target
        self.shaper.step(dt, lim, pos_target, vel_target, acc_ff)
        ctrl.active[i] = True
        # ArduPilot's EKF output predictor hands its controller a current estimate; our plant's
        # position estimate trails the truth through a first-order lag (est_lag_s, est_z_lag_s) while
        # its velocity is current. Pass the reference position through the same lag, so the position
        # error is the lagged error of the truth, and keep velocity and acceleration current: the
        # estimator lag then turns into neither dead time nor overshoot.
        sh = self.shaper
        for k, lag in ((slice(0, 2), self.cfg.est_lag_s), (slice(2, 3), self.cfg.est_z_lag_s)):
            gain = min(dt / lag, 1.0) if lag > 0 else 1.0
            self._ref_pos_lag[k] += gain * (sh.pos[k] - self._ref_pos_lag[k])
        # The reference airframe (ArduPilot SITL "+") has far less drag than ours; with ArduPilot's
        # velocity gains our drag would leave a slow integral tail (as PX4's SIH has). Feed the
        # airframe's own linear drag forward so the response is ArduPilot's, not our airframe's.
        drag_ff = sh.vel * (self.cfg.drag_n_per_m_s / self.cfg.mass_kg)
        drag_ff[2] = 0.0
        ctrl.pos_sp[i] = self._ref_pos_lag
        ctrl.vel_sp[i] = sh.vel
        # ArduPilot's attitude controller feeds the target's angular rate forward (ATC_RATE_FF_ENAB 1),
        # so the tilt follows the acceleration target without the first-order lag (1/attitude P) of
        # the shared PX4 attitude loop: lead the acceleration target by that lag to get the same.
        jerk = (sh.acc - self._prev_ref_acc) / dt if dt > 0 else np.zeros(3)
        self._prev_ref_acc = sh.acc.copy()
        lead_s = 1.0 / max(float(ctrl.gains.att_p[i, 0]), 1e-3)
        jerk[2] = 0.0
        # AC_PID differentiates the velocity error, PX4 the measured velocity only: adding D times the
        # target's acceleration makes the shared loop's D term ArduPilot's (zero while on track).
        d_ff = sh.acc * ctrl.gains.vel_d[i]
        ctrl.acc_sp[i] = sh.acc + drag_ff + jerk * lead_s + d_ff
        # yaw: commanded heading, slew-limited (ATC_SLEW_YAW); else face the direction of travel.
        target = self.yaw_target
        if target is None and self.params["WP_YAW_BEHAVIOR"] != 0:
            v = self.shaper.vel
            if math.hypot(v[0], v[1]) > 0.5:
                target = math.atan2(v[1], v[0])
        if target is not None:
            err = (target - self.yaw_ref + math.pi) % (2 * math.pi) - math.pi
            step = math.radians(self.params["ATC_SLEW_YAW"] / 100.0) * dt
            self.yaw_ref += min(max(err, -step), step)
        ctrl.yaw_sp[i] = self.yaw_ref
        ctrl.yawrate_sp[i] = 0.0

    # ---------- outgoing ----------
    def _make(self, mid: int, t: float, link: Link) -> mavlink.MAVLink_message | None:
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAVLink_heartbeat_message(
                M.MAV_TYPE_QUADROTOR,
                M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                self.base_mode(),
                self.custom_mode(),
                self.system_status(t),
                3,
            )
        if mid in (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_CURRENT_MODE, M.MAVLINK_MSG_ID_ODOMETRY):
            return None  # not streamed by ArduCopter's default build
        if mid == M.MAVLINK_MSG_ID_RAW_IMU:
            acc, gyr = self.plant.sens.imu(self.i, self.plant.dyn)
            mg = [int(round(a / 9.80665e-3)) for a in acc]
            mrad = [int(round(g * 1e3)) for g in gyr]
            return M.MAVLink_raw_imu_message(int(t * 1e6), *mg, *mrad, 0, 0, 0, 0, 25)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION

            )
            ver = (4 << 24) | (7 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_DEV
            return M.MAVLink_autopilot_version_message(
                caps, ver, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5740, 1000 + self.sysid, [0] * 18
            )
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            m = super()._make(mid, t, link)
            if m is not None and not self.ekf_ready(t):
                m.onboard_control_sensors_health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
            return m
        return super()._make(mid, t, link)


FLIGHT_STACK = CopterFlightStack  # Simulator(personality="ardupilot") / swarmpilot-sitl --autopilot ardupilot
