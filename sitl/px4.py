"""PX4 v1.16 personality: modes, commands, offboard rules, failsafes, parameters and streams over MAVLink.

Reproduces the measured behaviour in shared/reference/px4-sitl-behaviour.md, quirks included (double
DO_SET_MODE ACK, offboard pre-stream rules, bytewise integer parameters, CURRENT_MODE at 2 Hz, ...).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sitl.dynamics import rotate_to_body
from sitl.flightstack import FlightStack
from sitl.link import Link, mavlink
from sitl.params import PARAM_INT32, PARAM_REAL32, ParamTable

if TYPE_CHECKING:
    from sitl.simulator import Plant

M = mavlink
# PX4 custom main modes and auto sub modes.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STAB = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

MODE_NAMES = {
    (MAIN_MANUAL, 0): "Manual", (MAIN_ALTCTL, 0): "Altitude", (MAIN_POSCTL, 0): "Position",
    (MAIN_AUTO, SUB_TAKEOFF): "Takeoff", (MAIN_AUTO, SUB_LOITER): "Hold", (MAIN_AUTO, SUB_MISSION): "Mission",
    (MAIN_AUTO, SUB_RTL): "Return", (MAIN_AUTO, SUB_LAND): "Land", (MAIN_OFFBOARD, 0): "Offboard",
    (MAIN_STAB, 0): "Stabilized", (MAIN_ACRO, 0): "Acro",
}
HOLD = (MAIN_AUTO, SUB_LOITER)
LAND = (MAIN_AUTO, SUB_LAND)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
OFFBOARD = (MAIN_OFFBOARD, 0)
POSCTL = (MAIN_POSCTL, 0)

# MAV_STANDARD_MODE as PX4 maps its modes in CURRENT_MODE.
STANDARD_MODE = {POSCTL: 1, (MAIN_ALTCTL, 0): 4, (MAIN_AUTO, SUB_RTL): 5, (MAIN_AUTO, SUB_MISSION): 6,
                 LAND: 7, TAKEOFF: 8}

# SET_POSITION_TARGET type_mask bits.
TM_X, TM_Y, TM_Z, TM_VX, TM_VY, TM_VZ, TM_AX, TM_AY, TM_AZ = 1, 2, 4, 8, 16, 32, 64, 128, 256
TM_FORCE, TM_YAW, TM_YAW_RATE = 512, 1024, 2048

SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW | M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
                   | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)

# Default stream rates (Hz) on the companion (onboard) link, from the reference page.
COMPANION_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0, M.MAVLINK_MSG_ID_ALTITUDE: 10.0, M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    M.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0, M.MAVLINK_MSG_ID_OPTICAL_FLOW_RAD: 15.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_CURRENT_MODE: 0.5, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
GCS_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
CURRENT_MODE_MAX_HZ = 2.0
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
ARM_DENIED_TEXT = "Arming denied: Resolve system health failures first"


@dataclass
class OffboardSetpoint:
    """One decoded SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED (NaN = not set)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float
    yaw_rate: float


class _Stream:
    __slots__ = ("interval", "next_t")

    def __init__(self, interval: float, next_t: float) -> None:
        self.interval = interval
        self.next_t = next_t


class _LinkState:
    def __init__(self, link: Link, rates: dict[int, float], t: float) -> None:
        self.link = link
        self.defaults = {mid: 1.0 / hz for mid, hz in rates.items()}
        self.streams = {mid: _Stream(iv, t) for mid, iv in self.defaults.items()}
        self.next_due = t
        self.param_queue: deque[str] = deque()


class Px4FlightStack(FlightStack):
    """One vehicle's PX4: call handle() for each received message and update() at the control rate."""

    personality = "px4"

    def __init__(self, index: int, plant: Plant, params: ParamTable | None = None,
                 wall_clock: callable = time.time) -> None:
        self.i = index
        self.sysid = index + 1
        self.plant = plant
        self.cfg = plant.configs[index]
        self.params = params or ParamTable()
        self.params.set("MAV_SYS_ID", self.sysid)
        self.params.on_change = self._on_param
        plant.ctrl.gains.load(index, self.params)
        self.links: list[_LinkState] = []
        self.wall_clock = wall_clock
        self.armed = False
        self.user_mode = HOLD  # PX4 boots into Hold (AUTO_LOITER) without RC
        self.failsafe_mode: tuple[int, int] | None = None
        self.failsafe_descend = False  # Position-without-RC: level descent
        self.terminated = False
        self.crashed = False
        self.crash_reason = ""
        self.t_arm = -1.0
        self.t_landed_since: float | None = 0.0
        self.landed = True
        self.took_off = False
        self.sp_queue: deque[tuple[float, OffboardSetpoint]] = deque()
        self.sp_current: OffboardSetpoint | None = None
        self.t_last_sp = -math.inf
        self.hold_pos = np.zeros(3)
        self.hold_yaw = 0.0
        self.takeoff_alt = 2.5
        self.yaw_lock = 0.0
        # (due t, command, result, link, requester sysid, requester compid)
        self.pending_acks: deque[tuple[float, int, int, Link, int, int]] = deque()
        self.statustexts: deque[tuple[int, str]] = deque()
        self._text_id = 0  # MAVLink 2 STATUSTEXT chunk sequence id
        self._emit_due = -math.inf  # earliest time any link has something to send
        self.battery_mah = 0.0
        self.last_mode_sent: tuple[int, int] | None = None
        self.t_last_cm = -math.inf
        self.last_commander_t = 0.0
        self.counters = {"ignored_setpoints": 0, "unsupported_commands": 0}

    def set_system_id(self, sysid: int) -> None:
        self.sysid = sysid
        self.params.set("MAV_SYS_ID", sysid)

    # ---------- wiring ----------
    def add_link(self, link: Link, kind: str, t: float) -> None:
        rates = COMPANION_RATES_HZ if kind == "companion" else GCS_RATES_HZ
        self.links.append(_LinkState(link, rates, t))

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith(("MPC_", "MC_")):
            self.plant.ctrl.gains.load(self.i, self.params)

    # ---------- state helpers ----------
    @property
    def mode(self) -> tuple[int, int]:
        return self.failsafe_mode if self.failsafe_mode is not None else self.user_mode

    def ready(self, t: float) -> bool:
        return t >= self.cfg.boot_ready_s

    def offboard_signal(self, t: float) -> bool:
        return (t - self.t_last_sp) <= self.params["COM_OF_LOSS_T"]

    def _est(self) -> tuple[np.ndarray, np.ndarray, float]:
        s = self.plant.sens
        return s.pos_est[self.i].copy(), s.vel_est[self.i].copy(), float(s.euler_est()[self.i, 2])

    def _statustext(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))

    def mark_crashed(self, reason: str) -> None:
        """Collision detected by the world: motors stop for good, state EMERGENCY, STATUSTEXT."""
        if self.crashed:
            return
        self.crashed = True
        self.crash_reason = reason
        self.armed = False
        self._statustext(M.MAV_SEVERITY_EMERGENCY, f"Crash detected: {reason}")

    # ---------- incoming ----------
    def handle(self, msg: mavlink.MAVLink_message, link: Link, t: float) -> None:
        mid = msg.get_msgId()
        tgt = getattr(msg, "target_system", None)
        if tgt not in (None, 0, self.sysid):
            return
        if mid == M.MAVLINK_MSG_ID_COMMAND_LONG:
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                        msg.param6, msg.param7], link, t, msg)
        elif mid == M.MAVLINK_MSG_ID_COMMAND_INT:
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                                        float(msg.y), msg.z], link, t, msg)
        elif mid == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            self._setpoint(msg, t)
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for ls in self.links:
                if ls.link is link:
                    ls.param_queue.extend(self.params.names())
                    self._emit_due = -math.inf
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index) or ""
            if name in self.params:
                link.send(self._param_value(name))
        elif mid == M.MAVLINK_MSG_ID_PARAM_SET:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            if name in self.params and math.isfinite(msg.param_value):
                self.params.set_from_wire(name, msg.param_value, msg.param_type)
                link.send(self._param_value(name))
        elif mid == M.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                link.send(M.MAVLink_timesync_message(int(t * 1e9), msg.ts1))
        elif mid == M.MAVLINK_MSG_ID_SET_MODE:
            if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                main = (msg.custom_mode >> 16) & 0xFF
                sub = (msg.custom_mode >> 24) & 0xFF
                self._try_mode(main, sub, t)

    def _ack(self, link: Link, cmd: int, result: int, msg: mavlink.MAVLink_message) -> None:
        link.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, cmd: int, p: list[float], link: Link, t: float, msg: mavlink.MAVLink_message) -> None:
        res = M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            res = self._arm_disarm(p[0] > 0.5, abs(p[1] - 21196) < 0.5, t)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            # The MAVLink layer ACKs at once; the commander's real answer follows (PX4 quirk).
            self._ack(link, cmd, M.MAV_RESULT_ACCEPTED, msg)
            if int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                r = self._try_mode(int(p[1]), int(p[2]), t)
            else:
                r = M.MAV_RESULT_UNSUPPORTED
            self.pending_acks.append((t + 0.01, cmd, r, link, msg.get_srcSystem(), msg.get_srcComponent()))
            return
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            res = self._takeoff(p[6], t)
        elif cmd == M.MAV_CMD_NAV_LAND:
            res = self._set_user_mode(LAND, t)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            res = self._set_interval(int(p[0]), p[1], link, t)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            m = self._make(int(p[0]), t, link)
            if m is None:
                res = M.MAV_RESULT_FAILED
            else:
                self._ack(link, cmd, res, msg)
                link.send(m)
                return
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link, cmd, res, msg)
            link.send(self._make(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, t, link))
            return
        elif cmd == M.MAV_CMD_DO_SET_HOME:
            res = M.MAV_RESULT_ACCEPTED
        else:
            self.counters["unsupported_commands"] += 1
            res = M.MAV_RESULT_UNSUPPORTED
        self._ack(link, cmd, res, msg)

    def _arm_disarm(self, arm: bool, force: bool, t: float) -> int:
        if arm:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            if self.crashed or self.terminated:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Arming denied: vehicle crashed")
                return M.MAV_RESULT_DENIED
            if not self.ready(t) and not force:
                self._statustext(M.MAV_SEVERITY_CRITICAL, ARM_DENIED_TEXT)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if self.mode == OFFBOARD and not self.offboard_signal(t) and not force:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Arming denied: offboard control lost")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.armed = True
            self.t_arm = t
            self.took_off = False
            self.battery_start_t = t
            pos, _, yaw = self._est()
            self.hold_pos = pos
            self.hold_yaw = yaw
            self.yaw_lock = yaw
            self.plant.ctrl.reset(self.i)
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return M.MAV_RESULT_DENIED
        self._disarm()
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        self.failsafe_mode = None
        self.failsafe_descend = False

    def _try_mode(self, main: int, sub: int, t: float) -> int:
        if self.crashed:
            return M.MAV_RESULT_DENIED
        if main == MAIN_AUTO and sub in (SUB_LOITER, SUB_LAND, SUB_TAKEOFF):
            if sub == SUB_TAKEOFF:
                return self._takeoff(math.nan, t)
            return self._set_user_mode((main, sub), t)
        if main == MAIN_AUTO and sub == SUB_RTL:
            return self._set_user_mode(LAND, t)  # no home position without GPS: PX4 lands
        if main == MAIN_OFFBOARD:
            if self.armed and not self.offboard_signal(t):
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if not self.armed and not self.offboard_signal(t):
                self.user_mode = OFFBOARD  # accepted; ARM then waits for setpoints
                return M.MAV_RESULT_ACCEPTED
            return self._set_user_mode(OFFBOARD, t)
        if main in (MAIN_POSCTL, MAIN_ALTCTL, MAIN_MANUAL, MAIN_STAB, MAIN_ACRO):
            return M.MAV_RESULT_TEMPORARILY_REJECTED  # no RC: the mode cannot run
        return M.MAV_RESULT_UNSUPPORTED

    def _set_user_mode(self, mode: tuple[int, int], t: float) -> int:
        if self.crashed:
            return M.MAV_RESULT_DENIED
        pos, _, yaw = self._est()
        if mode == HOLD or mode == LAND:
            self.hold_pos = pos
            self.hold_yaw = yaw
        self.user_mode = mode
        self.failsafe_mode = None
        self.failsafe_descend = False
        return M.MAV_RESULT_ACCEPTED

    def _takeoff(self, alt_amsl: float, t: float) -> int:
        if self.crashed:
            return M.MAV_RESULT_DENIED
        pos, _, yaw = self._est()
        rel = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(alt_amsl):
            rel = alt_amsl - HOME_ALT_M
        self.takeoff_alt = max(rel, 0.5)
        self.hold_pos = np.array([pos[0], pos[1], -self.takeoff_alt])
        self.hold_yaw = yaw
        self.user_mode = TAKEOFF
        self.failsafe_mode = None
        self.failsafe_descend = False
        return M.MAV_RESULT_ACCEPTED

    def _set_interval(self, mid: int, interval_us: float, link: Link, t: float) -> int:
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_FAILED
        if mid not in M.mavlink_map or self._make(mid, t, link) is None:
            return M.MAV_RESULT_FAILED
        for ls in self.links:
            if ls.link is link:
                if interval_us < -0.5:
                    ls.streams.pop(mid, None)
                elif interval_us < 0.5:
                    if mid in ls.defaults:
                        ls.streams[mid] = _Stream(ls.defaults[mid], t)
                    else:
                        ls.streams.pop(mid, None)
                else:
                    iv = interval_us * 1e-6
                    if mid == M.MAVLINK_MSG_ID_CURRENT_MODE:
                        iv = max(iv, 1.0 / CURRENT_MODE_MAX_HZ)
                    ls.streams[mid] = _Stream(iv, t)
                ls.next_due = t
                self._emit_due = -math.inf
        return M.MAV_RESULT_ACCEPTED

    def _setpoint(self, msg: mavlink.MAVLink_message, t: float) -> None:
        tm = msg.type_mask
        frame = msg.coordinate_frame
        nan = math.nan
        pos = np.array([nan if tm & TM_X else msg.x, nan if tm & TM_Y else msg.y, nan if tm & TM_Z else msg.z])
        vel = np.array([nan if tm & TM_VX else msg.vx, nan if tm & TM_VY else msg.vy,
                        nan if tm & TM_VZ else msg.vz])
        acc = np.array([nan if tm & TM_AX else msg.afx, nan if tm & TM_AY else msg.afy,
                        nan if tm & TM_AZ else msg.afz])
        yaw = nan if tm & TM_YAW else msg.yaw
        yaw_rate = nan if tm & TM_YAW_RATE else msg.yaw_rate
        if tm & TM_FORCE:
            acc[:] = nan  # PX4 does not support force setpoints
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                         M.MAV_FRAME_BODY_OFFSET_NED):
            self.counters["ignored_setpoints"] += 1
            return
        cur, _, cur_yaw = self._est()
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            c, s = math.cos(cur_yaw), math.sin(cur_yaw)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            pos = rot @ np.nan_to_num(pos, nan=0.0) + cur if np.isfinite(pos).any() else pos
            vel = rot @ vel if np.isfinite(vel).all() else np.where(np.isfinite(vel), rot @ np.nan_to_num(vel), nan)
            acc = rot @ acc if np.isfinite(acc).all() else np.where(np.isfinite(acc), rot @ np.nan_to_num(acc), nan)
            if math.isfinite(yaw):
                yaw = cur_yaw + yaw
        elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = pos + cur
        # PX4's PositionControl needs each horizontal pair and z to be set by pos, vel or acc.
        ok_xy = (all(np.isfinite(pos[:2])) or all(np.isfinite(vel[:2])) or all(np.isfinite(acc[:2])))
        ok_z = math.isfinite(pos[2]) or math.isfinite(vel[2]) or math.isfinite(acc[2])
        values = np.concatenate((pos, vel, acc))
        if not (ok_xy and ok_z) or np.isinf(values).any():
            self.counters["ignored_setpoints"] += 1
            return
        self.t_last_sp = t
        self.sp_queue.append((t + self.cfg.setpoint_latency_s, OffboardSetpoint(pos, vel, acc, yaw, yaw_rate)))

    # ---------- periodic ----------
    def update(self, t: float, dt: float) -> None:
        """Commander + navigator + land detector: write this vehicle's setpoints into the controller."""
        ctrl = self.plant.ctrl
        dyn = self.plant.dyn
        i = self.i
        while self.sp_queue and self.sp_queue[0][0] <= t:
            self.sp_current = self.sp_queue.popleft()[1]
        while self.pending_acks and self.pending_acks[0][0] <= t:
            _, cmd, res, link, ss, sc = self.pending_acks.popleft()
            link.send(M.MAVLink_command_ack_message(cmd, res, 0, 0, ss, sc))
        pos, vel, yaw = self._est()
        # Land detector.
        if dyn.grounded[i]:
            if self.t_landed_since is None:
                self.t_landed_since = t
        else:
            self.t_landed_since = None
            if self.armed:
                self.took_off = True
        thrust_low = ctrl.thr_sp[i, 2] > -0.9 * ctrl.hover[i] or not ctrl.active[i]
        self.landed = self.t_landed_since is not None and (t - self.t_landed_since) >= 0.3 and thrust_low
        # Commander at 10 Hz: offboard loss, auto-disarm.
        if t - self.last_commander_t >= 0.1 - 1e-9:
            self.last_commander_t = t
            self._commander(t, pos, yaw)
        self._navigate(t, pos, vel, yaw)
        # Battery drain.
        if self.armed:
            thr = float(np.linalg.norm(ctrl.thr_sp[i])) if ctrl.active[i] else 0.05
            amps = self.cfg.hover_current_a * (thr / max(ctrl.hover[i], 1e-3)) ** 1.5
        else:
            amps = 0.3
        self.battery_mah += amps * dt / 3.6
        self.battery_amps = amps

    def _commander(self, t: float, pos: np.ndarray, yaw: float) -> None:
        if self.crashed:
            return
        if self.armed and self.user_mode == OFFBOARD and self.failsafe_mode is None and not self.offboard_signal(t):
            act = int(self.params["COM_OBL_RC_ACT"])
            self.hold_pos = pos
            self.hold_yaw = yaw
            if act in (0, 1, 2):  # Position / Altitude / Manual: without RC PX4 descends level
                self.failsafe_mode = {0: POSCTL, 1: (MAIN_ALTCTL, 0), 2: (MAIN_MANUAL, 0)}[act]
                self.failsafe_descend = True
            elif act in (3, 4):
                self.failsafe_mode = LAND
            elif act == 5:
                self.failsafe_mode = HOLD
            elif act == 6:
                self.terminated = True
                self.armed = False
            elif act == 7:
                self._disarm()
        if self.armed and self.landed:
            if self.took_off:
                if self._landed_for(t) >= self.params["COM_DISARM_LAND"] > 0:
                    self._disarm()
            elif (t - self.t_arm) >= self.params["COM_DISARM_PRFLT"] > 0 and self._landed_for(t) > 0:
                self._disarm()

    def _landed_for(self, t: float) -> float:
        return 0.0 if self.t_landed_since is None else t - self.t_landed_since - 0.3

    def _navigate(self, t: float, pos: np.ndarray, vel: np.ndarray, yaw: float) -> None:
        ctrl = self.plant.ctrl
        i = self.i
        nan3 = np.full(3, math.nan)
        ctrl.armed[i] = self.armed and not self.terminated and not self.crashed
        psp, vsp, asp = nan3.copy(), nan3.copy(), nan3.copy()
        ysp, yr = self.hold_yaw, 0.0
        mode = self.mode
        if not ctrl.armed[i]:
            ctrl.active[i] = False
            return
        if self.failsafe_descend:
            vsp[2] = self.params["MPC_LAND_SPEED"]
            asp[:2] = 0.0
        elif mode == OFFBOARD:
            sp = self.sp_current
            if sp is None:
                psp = self.hold_pos.copy()
            else:
                psp, vsp, asp = sp.pos.copy(), sp.vel.copy(), sp.acc.copy()
                if math.isfinite(sp.yaw):
                    ysp = sp.yaw
                    self.yaw_lock = ysp
                elif math.isfinite(sp.yaw_rate):
                    yr = sp.yaw_rate
                    self.yaw_lock = yaw
                    ysp = math.nan
                else:
                    ysp = self.yaw_lock
        elif mode == TAKEOFF:
            psp = self.hold_pos.copy()
            vmax = self.params["MPC_TKO_SPEED"]
            dz = psp[2] - pos[2]
            if abs(dz) < 0.15:
                self.user_mode = HOLD
            elif dz < 0:
                psp[2] = math.nan
                vsp[2] = -min(vmax, max(0.4, abs(dz) * self.params["MPC_Z_P"]))
        elif mode == LAND:
            psp = self.hold_pos.copy()
            psp[2] = math.nan
            vsp[2] = self.params["MPC_LAND_SPEED"]
        else:  # Hold and anything else
            psp = self.hold_pos.copy()
        # Takeoff handling: on the ground the cascade only starts when the setpoint asks to climb.
        if self.landed or (self.t_landed_since is not None and not self.took_off):
            wants_up = ((math.isfinite(psp[2]) and psp[2] < pos[2] - 0.2)
                        or (math.isfinite(vsp[2]) and vsp[2] < -0.1)
                        or (math.isfinite(asp[2]) and asp[2] < -0.5))
            spooled = (t - self.t_arm) >= 1.0
            if not (wants_up and spooled):
                ctrl.active[i] = False
                return
            if not ctrl.active[i]:
                self.plant.ctrl.reset(i)
        ctrl.active[i] = True
        ctrl.pos_sp[i] = psp
        ctrl.vel_sp[i] = vsp
        ctrl.acc_sp[i] = asp
        if math.isfinite(ysp):
            ctrl.yaw_sp[i] = ysp
        else:
            ctrl.yaw_sp[i] = yaw + yr * 0.05  # yaw-rate only: follow the current heading
        ctrl.yawrate_sp[i] = yr

    # ---------- outgoing ----------
    def emit(self, t: float) -> None:
        """Send due stream messages, STATUSTEXTs, parameter list chunks and mode changes."""
        mode = self.mode
        mode_changed = mode != self.last_mode_sent
        # Called every physics step for every vehicle: leave at once when nothing is due.
        if t < self._emit_due and not mode_changed and not self.statustexts:
            return
        self._emit_due = math.inf
        for ls in self.links:
            link = ls.link
            if ls.param_queue:
                for _ in range(min(20, len(ls.param_queue))):
                    link.send(self._param_value(ls.param_queue.popleft()))
            if mode_changed and M.MAVLINK_MSG_ID_CURRENT_MODE in ls.streams:
                link.send(self._make(M.MAVLINK_MSG_ID_CURRENT_MODE, t, link))
                ls.streams[M.MAVLINK_MSG_ID_CURRENT_MODE].next_t = t + 1.0 / CURRENT_MODE_MAX_HZ
            if t < ls.next_due:
                continue
            nxt = math.inf
            for mid, st in ls.streams.items():
                if t >= st.next_t:
                    m = self._make(mid, t, link)
                    if m is not None:
                        link.send(m)
                    st.next_t += st.interval
                    if st.next_t <= t:
                        st.next_t = t + st.interval
                if st.next_t < nxt:
                    nxt = st.next_t
            ls.next_due = nxt
        for ls in self.links:
            self._emit_due = min(self._emit_due, -math.inf if ls.param_queue else ls.next_due)
        if mode_changed:
            self.last_mode_sent = mode
        while self.statustexts:
            sev, text = self.statustexts.popleft()
            raw = text.encode()
            # Longer than 50 bytes: MAVLink 2 chunks with a common id (PX4 does the same).
            chunks = [raw[k:k + 50] for k in range(0, len(raw), 50)] or [b""]
            if len(chunks) > 1:
                self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id if len(chunks) > 1 else 0
            if len(raw) % 50 == 0 and len(chunks) > 1:
                chunks.append(b"")
            for ls in self.links:
                for seq, ch in enumerate(chunks):
                    ls.link.send(M.MAVLink_statustext_message(sev, ch, text_id, seq))

    def _param_value(self, name: str) -> mavlink.MAVLink_message:
        ptype = self.params.type_of(name)
        return M.MAVLink_param_value_message(name.encode(), self.params.wire_value(name),
                                             PARAM_INT32 if ptype == PARAM_INT32 else PARAM_REAL32,
                                             self.params.count(), self.params.index(name))

    def custom_mode(self) -> int:
        main, sub = self.mode
        return (main << 16) | (sub << 24)

    def base_mode(self) -> int:
        bm = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        main, _ = self.mode
        if main == MAIN_POSCTL:
            bm |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        elif main in (MAIN_AUTO, MAIN_OFFBOARD):
            bm |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            bm |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        return bm

    def system_status(self, t: float) -> int:
        if self.crashed or self.terminated:
            return M.MAV_STATE_EMERGENCY
        if self.failsafe_mode is not None:
            return M.MAV_STATE_CRITICAL
        if self.armed:
            return M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY if self.ready(t) else M.MAV_STATE_UNINIT

    def landed_state(self) -> int:
        if self.landed or (self.t_landed_since is not None and not self.armed):
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.mode == TAKEOFF and self.armed:
            return M.MAV_LANDED_STATE_TAKEOFF
        if (self.mode == LAND or self.failsafe_descend) and self.armed:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def _make(self, mid: int, t: float, link: Link) -> mavlink.MAVLink_message | None:
        """Build message `mid` from the current state (None if this vehicle cannot produce it)."""
        i = self.i
        boot_ms = int(t * 1000) & 0xFFFFFFFF
        usec = int(t * 1e6)
        p = self.plant
        s = p.sens
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, self.base_mode(),
                                               self.custom_mode(), self.system_status(t), 3)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            r, pi, y = s.euler_est()[i].tolist()
            return M.MAVLink_attitude_message(boot_ms, r, pi, y, *s.rate_est[i].tolist())
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = s.q_est[i]
            w = s.rate_est[i]
            return M.MAVLink_attitude_quaternion_message(boot_ms, *map(float, q), *map(float, w), [0.0] * 4)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            pe, ve = s.pos_est[i], s.vel_est[i]
            return M.MAVLink_local_position_ned_message(boot_ms, *map(float, pe), *map(float, ve))
        if mid == M.MAVLINK_MSG_ID_ODOMETRY:
            pe, ve = s.pos_est[i], s.vel_est[i]
            q = s.q_est[i]
            vb = rotate_to_body(q, ve)
            nanc = [math.nan] * 21
            return M.MAVLink_odometry_message(usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
                                              *map(float, pe), [float(x) for x in q], *map(float, vb),
                                              *map(float, s.rate_est[i]), nanc, nanc, 0, M.MAV_ESTIMATOR_TYPE_VIO, 50)
        if mid == M.MAVLINK_MSG_ID_HIGHRES_IMU:
            acc, gyr = s.imu(i, p.dyn)
            alt = -float(p.dyn.pos[i, 2]) + HOME_ALT_M
            return M.MAVLink_highres_imu_message(usec, *map(float, acc), *map(float, gyr), 0.2, 0.0, 0.4,
                                                 1013.25 - alt * 0.12, 0.0, alt, 25.0, 0x1FFF, 0)
        if mid == M.MAVLINK_MSG_ID_ALTITUDE:
            z = float(s.pos_est[i, 2])
            return M.MAVLink_altitude_message(usec, HOME_ALT_M - z, HOME_ALT_M - z, -z, -z,
                                              -z, max(s.range_m(i, p.dyn), 0.0))
        if mid == M.MAVLINK_MSG_ID_DISTANCE_SENSOR:
            d = s.range_m(i, p.dyn)
            cfg = self.cfg
            cm = int(round(min(max(d, cfg.range_min_m), cfg.range_max_m + 0.01) * 100))
            return M.MAVLink_distance_sensor_message(boot_ms, int(cfg.range_min_m * 100), int(cfg.range_max_m * 100),
                                                     cm, M.MAV_DISTANCE_SENSOR_LASER, 0,
                                                     M.MAV_SENSOR_ROTATION_PITCH_270, 0, 0.0, 0.0, [0.0] * 4, 100)
        if mid == M.MAVLINK_MSG_ID_OPTICAL_FLOW_RAD:
            f = s.flow_last[i]
            if f is None:
                f = {"integration_time_us": 0, "integrated_x": 0.0, "integrated_y": 0.0,
                     "integrated_xgyro": 0.0, "integrated_ygyro": 0.0, "integrated_zgyro": 0.0,
                     "quality": 0, "distance": -1.0}
            return M.MAVLink_optical_flow_rad_message(usec, 0, f["integration_time_us"], f["integrated_x"],
                                                      f["integrated_y"], f["integrated_xgyro"],
                                                      f["integrated_ygyro"], f["integrated_zgyro"], 2500,
                                                      f["quality"], 0, f["distance"])
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            health = SENSORS_PRESENT
            if not self.ready(t) or self.crashed:
                health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
            v, rem = self._battery()
            return M.MAVLink_sys_status_message(SENSORS_PRESENT, SENSORS_PRESENT, health, 200, int(v * 1000),
                                                int(self.battery_amps_now() * 100), rem, 0, 0, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state())
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            v, rem = self._battery()
            n = self.cfg.battery_cells
            cells = [int(v / n * 1000)] * n + [65535] * (10 - n)
            return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                                    cells, int(self.battery_amps_now() * 100), int(self.battery_mah),
                                                    -1, rem)
        if mid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return M.MAVLink_system_time_message(int(self.wall_clock() * 1e6), boot_ms)
        if mid == M.MAVLINK_MSG_ID_TIMESYNC:
            return M.MAVLink_timesync_message(0, int(t * 1e9))
        if mid == M.MAVLINK_MSG_ID_CURRENT_MODE:
            cm = self.custom_mode()
            um = (self.user_mode[0] << 16) | (self.user_mode[1] << 24)
            return M.MAVLink_current_mode_message(STANDARD_MODE.get(self.mode, 0), cm, um)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            return M.MAVLink_home_position_message(int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7),
                                                   int(HOME_ALT_M * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                   0.0, 0.0, 0.0, usec)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
            ver = (1 << 24) | (16 << 16) | (0 << 8) | 0xFF
            return M.MAVLink_autopilot_version_message(caps, ver, ver, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                       0x26AC, 0x0011, 1000 + self.sysid, [0] * 18)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            q = p.ctrl.q_sp[i]
            r = p.ctrl.rate_sp[i]
            return M.MAVLink_attitude_target_message(boot_ms, 0, [float(x) for x in q], *map(float, r),
                                                     float(np.linalg.norm(p.ctrl.thr_sp[i])))
        if mid == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            c = p.ctrl
            ps = np.nan_to_num(c.pos_sp[i])
            vs = c.vel_sp_out[i]
            a = np.nan_to_num(c.acc_sp[i])
            return M.MAVLink_position_target_local_ned_message(boot_ms, M.MAV_FRAME_LOCAL_NED, 0, *map(float, ps),
                                                               *map(float, vs), *map(float, a),
                                                               float(c.yaw_sp[i]), float(c.yawrate_sp[i]))
        return None

    def battery_amps_now(self) -> float:
        return getattr(self, "battery_amps", 0.3)

    def _battery(self) -> tuple[float, int]:
        cap = self.cfg.battery_capacity_mah
        soc = max(0.0, 1.0 - self.battery_mah / cap)
        cell = 3.5 + 0.7 * soc - 0.002 * self.battery_amps_now()
        return cell * self.cfg.battery_cells, int(round(soc * 100))
