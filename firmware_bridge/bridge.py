"""The autopilot bridge: detection, telemetry, confirmed commands, offboard streaming, preflight
and the takeoff/land sequences of PX4 and ArduPilot."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from firmware_bridge import _mav, params
from firmware_bridge.config import BridgeConfig
from firmware_bridge.errors import (
    BridgeInputError,
    CommandDenied,
    CommandTimeout,
    ModeNotConfirmed,
    NotConnected,
    NotReady,
    ParamError,
    UnsupportedAutopilot,
)
from firmware_bridge.frames import LocalNedSetpoint, MapSetpoint
from firmware_bridge.health import LinkHealthSnapshot
from firmware_bridge.link import MavlinkLink
from firmware_bridge.modes import HOLD_MODE, LAND_MODE, OFFBOARD_MODE, Autopilot, mode_command, mode_name
from firmware_bridge.streamer import SetpointStreamer
from firmware_bridge.telemetry import (
    ArmedMode,
    AutopilotInfo,
    LandedState,
    LocalPosition,
    StatusText,
    TelemetryStore,
    decode,
    firmware_version_string,
)

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LAND = 21
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_FRAME_LOCAL_NED = 1
AUTOPILOT_VERSION_ID = 148


class Bridge:
    """One autopilot over one link. Construct (no I/O), then connect() or use `with Bridge(cfg)`."""

    def __init__(
        self,
        config: BridgeConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self._clock = clock
        self._log = log or (lambda _s: None)
        self.link = MavlinkLink(
            config.link_url,
            source_system=config.source_system,
            source_component=config.source_component,
            target_system=config.target_system,
            heartbeat_hz=config.heartbeat_hz,
            signing_key=config.signing_key,
            signing_link_id=config.signing_link_id,
            clock=clock,
        )
        self.telemetry = TelemetryStore()
        self.streamer = SetpointStreamer(
            self._send_setpoint,
            config.frame,
            rate_hz=config.stream_rate_hz,
            watchdog_s=config.watchdog_s,
            on_stall=self._on_stall,
            clock=clock,
        )
        self._info: AutopilotInfo | None = None
        self._last_heartbeat_mode: ArmedMode | None = None
        self._statustexts: list[StatusText] = []
        self._st_lock = threading.Lock()
        self._st_open_id = 0
        self._mode_lock = threading.RLock()  # one mode change at a time (watchdog hold vs caller)
        self._mode_epoch = 0
        self.stall_events: list[str] = []  # what the watchdog did, for logs and tests
        self.link.add_hook(self._on_message)

    # lifecycle
    def connect(self, timeout_s: float | None = None) -> Bridge:
        """Open the link, wait for the autopilot's HEARTBEAT, ask for AUTOPILOT_VERSION and rates."""
        self.link.open()
        try:
            self.link.wait_autopilot(self.config.heartbeat_timeout_s if timeout_s is None else timeout_s)
            self._log(f"heard {self.autopilot.value} system {self.link.target_system}")
            self._request_autopilot_version()
            self.request_rates(self.config.rates_hz)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self.streamer.stop()
        self.link.close()

    def __enter__(self) -> Bridge:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # state
    @property
    def autopilot(self) -> Autopilot:
        return self.link.autopilot

    @property
    def info(self) -> AutopilotInfo:
        if self._info is not None:
            return self._info
        return AutopilotInfo(self._clock(), self.autopilot, "", 0, self.link.vehicle_type)

    @property
    def armed_mode(self) -> ArmedMode | None:
        return self.telemetry.latest(ArmedMode)

    @property
    def armed(self) -> bool:
        am = self.armed_mode
        return bool(am and am.armed)

    @property
    def mode(self) -> str:
        am = self.armed_mode
        return am.mode if am else ""

    def health(self) -> LinkHealthSnapshot:
        return self.link.health.snapshot()

    def statustexts(self, since_s: float = -math.inf) -> list[StatusText]:
        with self._st_lock:
            return [s for s in self._statustexts if s.t_s >= since_s]

    def position_map_m(self) -> tuple[float, float, float] | None:
        lp = self.telemetry.latest(LocalPosition)
        return self.config.frame.ned_to_map(lp.pos_ned_m) if lp else None

    def _on_message(self, msg: Any) -> None:
        if not self.link.from_autopilot(msg):
            return
        now = self._clock()
        kind = msg.get_type()
        try:
            if kind == "CURRENT_MODE":
                hb = self._last_heartbeat_mode
                if hb is not None:  # armed state comes only from HEARTBEAT
                    self.telemetry.put(
                        ArmedMode(
                            now,
                            hb.armed,
                            mode_name(self.autopilot, msg.custom_mode),
                            int(msg.custom_mode),
                            hb.base_mode,
                            hb.system_status,
                            kind,
                        )
                    )
                return
            if kind == "AUTOPILOT_VERSION":
                self._info = AutopilotInfo(
                    now,
                    self.autopilot,
                    firmware_version_string(msg.flight_sw_version),
                    int(msg.capabilities),
                    self.link.vehicle_type,
                )
                self.telemetry.put(self._info)
                return
            value = decode(msg, now, self.autopilot)
        except Exception:
            self.link.health.on_bad()  # CRC-valid but nonsensical content: drop and count
            return
        if value is None:
            return
        if isinstance(value, ArmedMode):
            self._last_heartbeat_mode = value
        if isinstance(value, StatusText):
            value = self._join_statustext(msg, value)
        self.telemetry.put(value)

    def _join_statustext(self, msg: Any, value: StatusText) -> StatusText:
        """MAVLink 2 splits texts over 50 bytes into chunks sharing an id; keep them as one text."""
        text_id = int(getattr(msg, "id", 0) or 0)
        with self._st_lock:
            if text_id and int(getattr(msg, "chunk_seq", 0)) > 0 and self._st_open_id == text_id:
                prev = self._statustexts[-1]
                value = StatusText(prev.t_s, prev.severity, prev.text + value.text)
                self._statustexts[-1] = value
            else:
                self._statustexts = (self._statustexts + [value])[-50:]
                self._st_open_id = text_id
        return value

    # commands
    def _require(self) -> None:
        if not self.link.is_open or self.autopilot is Autopilot.UNKNOWN and not self.link.target_system:
            raise NotConnected("bridge is not connected to an autopilot")

    def command_long(
        self,
        command: int,
        p: Sequence[float] = (),
        *,
        timeout_s: float | None = None,
        retry_s: float | None = None,
    ) -> None:
        """Send COMMAND_LONG, wait for its COMMAND_ACK, resend (confirmation+1) until the deadline.
        Raises CommandDenied (with the MAV_RESULT and the last STATUSTEXT) or CommandTimeout."""
        self._require()
        timeout_s = self.config.command_timeout_s if timeout_s is None else timeout_s
        retry_s = self.config.command_retry_s if retry_s is None else retry_s
        pp = list(p) + [0.0] * (7 - len(p))
        name = _mav.command_name(command)
        mav = _mav.mavlink()
        t0 = self._clock()
        deadline = t0 + timeout_s
        attempts = 0
        with self.link.subscribe(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command and self.link.from_autopilot(m)
        ) as sub:
            while True:
                now = self._clock()
                if now >= deadline:
                    raise CommandTimeout(command, name, timeout_s, attempts)
                self.link.send(
                    mav.MAVLink_command_long_message(
                        self.link.target_system, self.link.target_component, command, min(attempts, 255), *pp
                    )
                )
                attempts += 1
                next_retry = min(now + retry_s, deadline)
                while True:
                    ack = sub.get(next_retry - self._clock())
                    if ack is None:
                        break  # resend
                    if ack.result == MAV_RESULT_IN_PROGRESS:
                        next_retry = min(self._clock() + retry_s, deadline)
                        continue
                    if attempts > 1:
                        self._drain_duplicate_acks(sub, attempts - 1, retry_s)
                    if ack.result == MAV_RESULT_ACCEPTED:
                        return
                    raise CommandDenied(command, name, int(ack.result), self._recent_text(t0))

    def _drain_duplicate_acks(self, sub: Any, n: int, window_s: float) -> None:
        # A resent command is answered once per copy, and MAVLink acks carry no request id: swallow
        # the copies now, or the next command with the same id (SET_MESSAGE_INTERVAL) takes one.
        end = self._clock() + min(window_s, 0.5)
        while n > 0 and sub.get(end - self._clock()) is not None:
            n -= 1

    def _recent_text(self, since_s: float) -> str:
        time.sleep(0.05)  # a STATUSTEXT explaining a denial usually trails the ACK by a few ms
        texts = self.statustexts(since_s - 0.05)
        return texts[-1].text if texts else ""

    def request_rates(self, rates_hz: Sequence[tuple[str, float]]) -> dict[str, str]:
        """SET_MESSAGE_INTERVAL per message; returns name -> 'ok' or the reason it was refused."""
        mav = _mav.mavlink()
        out: dict[str, str] = {}
        for msg_name, hz in rates_hz:
            msg_id = getattr(mav, f"MAVLINK_MSG_ID_{msg_name}", None)
            if msg_id is None:
                raise BridgeInputError(f"unknown MAVLink message {msg_name!r}")
            interval_us = 1e6 / hz if hz > 0 else -1.0
            try:
                self.command_long(
                    MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us), timeout_s=2.0, retry_s=0.7
                )
                out[msg_name] = "ok"
            except (CommandDenied, CommandTimeout) as exc:
                out[msg_name] = str(exc)
        self.rate_requests = out
        return out

    def _request_autopilot_version(self) -> None:
        try:
            self.command_long(MAV_CMD_REQUEST_MESSAGE, (AUTOPILOT_VERSION_ID,), timeout_s=1.5, retry_s=0.5)
        except (CommandDenied, CommandTimeout):
            return
        self.telemetry.wait_for(lambda: self._info is not None, 1.0)

    def set_mode(self, name: str, timeout_s: float | None = None) -> None:
        """DO_SET_MODE, confirmed from HEARTBEAT or CURRENT_MODE. PX4 acknowledges twice (MAVLink
        layer ACCEPTED, then the commander's verdict): any refusal among the ACKs raises."""
        self.streamer.freeze()  # the caller decides the mode now: the watchdog must not override it
        with self._mode_lock:
            self._mode_epoch += 1
            self._set_mode_locked(name, timeout_s)

    def _set_mode_locked(self, name: str, timeout_s: float | None) -> None:
        self._require()
        mc = mode_command(self.autopilot, name, self.armed)
        am = self.armed_mode
        if am is not None and am.custom_mode == mc.custom_mode:
            return
        timeout_s = self.config.mode_timeout_s if timeout_s is None else timeout_s
        mav = _mav.mavlink()
        t0 = self._clock()
        deadline = t0 + timeout_s
        acked = False
        attempts = 0
        with self.link.subscribe(
            lambda m: (
                m.get_type() == "COMMAND_ACK"
                and m.command == MAV_CMD_DO_SET_MODE
                and self.link.from_autopilot(m)
            )
        ) as sub:
            next_send = t0
            while self._clock() < deadline:
                now = self._clock()
                if not acked and now >= next_send:
                    self.link.send(
                        mav.MAVLink_command_long_message(
                            self.link.target_system,
                            self.link.target_component,
                            MAV_CMD_DO_SET_MODE,
                            min(attempts, 255),
                            mc.param1,
                            mc.param2,
                            mc.param3,
                            0,
                            0,
                            0,
                            0,
                        )
                    )
                    attempts += 1
                    next_send = now + self.config.command_retry_s
                ack = sub.get(0.02)
                if ack is not None:
                    if ack.result == MAV_RESULT_ACCEPTED:
                        acked = True
                    elif ack.result != MAV_RESULT_IN_PROGRESS:
                        raise CommandDenied(
                            MAV_CMD_DO_SET_MODE,
                            f"DO_SET_MODE {mc.name}",
                            int(ack.result),
                            self._recent_text(t0),
                        )
                am = self.armed_mode
                if am is not None and am.t_s >= t0 and am.custom_mode == mc.custom_mode:
                    # a late second ACK (PX4) can still say no; give it a moment
                    late = sub.get(0.03)
                    if late is not None and late.result not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS):
                        raise CommandDenied(
                            MAV_CMD_DO_SET_MODE,
                            f"DO_SET_MODE {mc.name}",
                            int(late.result),
                            self._recent_text(t0),
                        )
                    self._log(f"mode {mc.name} confirmed by {am.source}")
                    return
        if acked:
            raise ModeNotConfirmed(
                f"mode {mc.name} acknowledged but not shown by HEARTBEAT/CURRENT_MODE "
                f"within {timeout_s:.1f} s (still {self.mode or '?'})"
            )
        raise CommandTimeout(MAV_CMD_DO_SET_MODE, f"DO_SET_MODE {mc.name}", timeout_s, attempts)

    def arm(self, *, retry_denied_for_s: float = 0.0) -> None:
        """Arm, confirmed from HEARTBEAT. retry_denied_for_s keeps retrying a refusal (the vehicle
        not being ready yet) for that long before raising it."""
        self._arm_disarm(True, retry_denied_for_s)

    def disarm(self, *, force: bool = False) -> None:
        self._arm_disarm(False, 0.0, force)

    def _arm_disarm(self, arm: bool, retry_denied_for_s: float, force: bool = False) -> None:
        give_up = self._clock() + retry_denied_for_s
        while True:
            try:
                self.command_long(
                    MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, 21196.0 if force else 0.0)
                )
                break
            except CommandDenied:
                if self._clock() >= give_up:
                    raise
                time.sleep(0.5)
        if not self.telemetry.wait_for(lambda: self.armed == arm, self.config.mode_timeout_s):
            raise NotReady(
                f"{'arm' if arm else 'disarm'} acknowledged but HEARTBEAT still shows "
                f"{'disarmed' if arm else 'armed'}"
            )
        self._log("armed" if arm else "disarmed")

    def hold(self) -> None:
        """The autopilot's own position hold (PX4 AUTO.LOITER, ArduPilot BRAKE by default)."""
        self.set_mode(self._hold_mode())

    def _hold_mode(self) -> str:
        if self.autopilot is Autopilot.ARDUPILOT:
            return self.config.ardupilot_hold_mode
        return HOLD_MODE[self._supported()]

    def _supported(self) -> Autopilot:
        if self.autopilot not in (Autopilot.PX4, Autopilot.ARDUPILOT):
            raise UnsupportedAutopilot(f"autopilot {self.autopilot.value!r} is not PX4 or ArduPilot")
        return self.autopilot

    def land(self) -> None:
        """PX4: NAV_LAND (AUTO.LAND); ArduPilot: LAND mode. Setpoint streaming stops once accepted."""
        ap = self._supported()
        self.streamer.freeze()
        if ap is Autopilot.PX4:
            nan = math.nan
            with self._mode_lock:
                self._mode_epoch += 1
                self.command_long(MAV_CMD_NAV_LAND, (nan, nan, nan, nan, nan, nan, nan))
                self.telemetry.wait_for(lambda: self.mode == LAND_MODE[ap], self.config.mode_timeout_s)
        else:
            self.set_mode(LAND_MODE[ap])
        self.streamer.stop()
        self._log("landing")

    def wait_landed(self, timeout_s: float = 30.0) -> None:
        """Until on the ground and disarmed (both autopilots disarm after landing); disarms if needed."""

        def on_ground() -> bool:
            ls = self.telemetry.latest(LandedState)
            return (ls is not None and ls.on_ground) or not self.armed

        if not self.telemetry.wait_for(on_ground, timeout_s):
            raise NotReady(f"not landed within {timeout_s:.0f} s")
        if not self.telemetry.wait_for(lambda: not self.armed, 10.0):  # both autopilots disarm themselves
            self.disarm()
        self._log("landed and disarmed")

    # parameters
    def get_param(self, name: str, timeout_s: float = 2.0) -> float:
        mav = _mav.mavlink()
        pid = name.encode()
        with self.link.subscribe(lambda m: m.get_type() == "PARAM_VALUE" and _pname(m) == name) as sub:
            deadline = self._clock() + timeout_s
            while self._clock() < deadline:
                self.link.send(
                    mav.MAVLink_param_request_read_message(
                        self.link.target_system, self.link.target_component, pid, -1
                    )
                )
                m = sub.get(min(0.5, deadline - self._clock()))
                if m is not None:
                    return params.decode(self.autopilot, m.param_value, m.param_type)
        raise ParamError(f"parameter {name}: no PARAM_VALUE within {timeout_s:.1f} s")

    def set_param(
        self, name: str, value: float, param_type: int = params.INT32, timeout_s: float = 3.0
    ) -> float:
        """PARAM_SET with the autopilot's encoding; verified from the echoed PARAM_VALUE."""
        mav = _mav.mavlink()
        wire = params.encode(self.autopilot, value, param_type)
        with self.link.subscribe(lambda m: m.get_type() == "PARAM_VALUE" and _pname(m) == name) as sub:
            deadline = self._clock() + timeout_s
            while self._clock() < deadline:
                self.link.send(
                    mav.MAVLink_param_set_message(
                        self.link.target_system, self.link.target_component, name.encode(), wire, param_type
                    )
                )
                m = sub.get(min(0.5, deadline - self._clock()))
                if m is None:
                    continue
                got = params.decode(self.autopilot, m.param_value, m.param_type)
                if abs(got - value) <= 1e-6 * max(1.0, abs(value)):
                    return got
                raise ParamError(f"parameter {name}: set {value:g}, autopilot reports {got:g}")
        raise ParamError(f"parameter {name}: no PARAM_VALUE within {timeout_s:.1f} s")

    def preflight(self) -> dict[str, float]:
        """Set and verify what the autopilot does when we go silent (DESIGN 9):
        PX4 COM_OBL_RC_ACT 5 Hold / 4 Land; ArduPilot FS_GCS_ENABLE 7 Brake-or-Land / 5 Land on the
        loss of our HEARTBEAT (SYSID_MYGCS = our system id)."""
        ap = self._supported()
        hold = self.config.offboard_loss_action == "hold"
        if ap is Autopilot.PX4:
            done = {"COM_OBL_RC_ACT": self.set_param("COM_OBL_RC_ACT", 5 if hold else 4, params.INT32)}
        else:
            gcs_id = self._ardupilot_gcs_sysid_param()
            done = {
                gcs_id: self.set_param(gcs_id, self.link.source_system, params.INT16),
                "FS_GCS_ENABLE": self.set_param("FS_GCS_ENABLE", 7 if hold else 5, params.INT8),
            }
        self._log("preflight: " + ", ".join(f"{k}={v:g}" for k, v in done.items()))
        return done

    def _ardupilot_gcs_sysid_param(self) -> str:
        """ArduPilot 4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID; use whichever this firmware has."""
        for name in ("MAV_GCS_SYSID", "SYSID_MYGCS"):
            try:
                self.get_param(name, timeout_s=1.5)
                return name
            except ParamError:
                continue
        raise ParamError("neither MAV_GCS_SYSID nor SYSID_MYGCS answers: cannot set the GCS failsafe")

    # offboard
    def set_setpoint(self, sp: MapSetpoint) -> None:
        """The control loop's latest map-frame setpoint; streamed at stream_rate_hz."""
        self.streamer.set_setpoint(sp)

    def _send_setpoint(self, sp: LocalNedSetpoint) -> None:
        mav = _mav.mavlink()
        self.link.send(
            mav.MAVLink_set_position_target_local_ned_message(
                self.link.time_boot_ms(),
                self.link.target_system,
                self.link.target_component,
                MAV_FRAME_LOCAL_NED,
                sp.type_mask,
                *sp.pos_ned_m,
                *sp.vel_ned_m_s,
                *sp.acc_ned_m_s2,
                sp.yaw_ned_rad,
                0.0,
            )
        )

    def hold_here_setpoint(self) -> MapSetpoint:
        lp = self.telemetry.latest(LocalPosition)
        if lp is None:
            raise NotReady("no LOCAL_POSITION_NED yet: no position estimate")
        from firmware_bridge.telemetry import Attitude

        att = self.telemetry.latest(Attitude)
        yaw = self.config.frame.yaw_ned_to_map(att.yaw_ned_rad) if att else None
        return MapSetpoint(self.config.frame.ned_to_map(lp.pos_ned_m), yaw)

    def start_offboard(self, initial: MapSetpoint | None = None) -> None:
        """Enter offboard control with setpoints streaming. PX4: stream for prestream_s, switch to
        OFFBOARD, confirm. ArduPilot: switch to GUIDED first (it drops setpoints in other modes)."""
        ap = self._supported()
        if self.streamer.current is None or initial is not None:
            self.streamer.set_setpoint(initial or self.hold_here_setpoint(), watch=False)
        if ap is Autopilot.ARDUPILOT:
            self.set_mode(OFFBOARD_MODE[ap])
            self.streamer.start()
            return
        self.streamer.start()
        time.sleep(self.config.prestream_s)
        self.set_mode(OFFBOARD_MODE[ap])

    def _on_stall(self, sp: LocalNedSetpoint) -> None:
        # Runs on the streamer thread: the mode change (seconds at worst) goes to its own thread.
        self.stall_events.append(f"stall: holding at NED {tuple(round(c, 2) for c in sp.pos_ned_m)}")
        epoch = self._mode_epoch

        def request_hold() -> None:
            try:
                with self._mode_lock:
                    if self._mode_epoch != epoch:  # the caller chose a mode since (land, say): keep it
                        self.stall_events.append("hold mode skipped: a later mode request wins")
                        return
                    self._mode_epoch += 1
                    self._set_mode_locked(self._hold_mode(), None)
                self.stall_events.append(f"hold mode {self.mode}")
            except Exception as exc:  # keep streaming the hold setpoint regardless
                self.stall_events.append(f"hold request failed: {exc}")

        threading.Thread(target=request_hold, name="stall-hold", daemon=True).start()

    def takeoff(self, alt_m: float, timeout_s: float = 30.0, arm_retry_s: float = 30.0) -> None:
        """Arm and climb alt_m above the current position, ending in offboard/GUIDED position hold.
        PX4: offboard climb (never AUTO.TAKEOFF's MIS_TAKEOFF_ALT, DESIGN 3); ArduPilot: GUIDED,
        arm, NAV_TAKEOFF."""
        if not (isinstance(alt_m, int | float) and 0.3 <= alt_m <= 50.0):
            raise BridgeInputError(f"takeoff altitude must be in [0.3, 50] m, got {alt_m!r}")
        ap = self._supported()
        start = self.hold_here_setpoint()
        x, y, z0 = start.pos_map_m
        target = (x, y, z0 + alt_m)
        if ap is Autopilot.ARDUPILOT:
            self.set_mode("GUIDED")
            self.arm(retry_denied_for_s=arm_retry_s)  # FAILED "Need Position Estimate" until the EKF is ready
            self.command_long(MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, float(alt_m)))
            self._log(f"NAV_TAKEOFF to {alt_m:.2f} m")
            self._wait_altitude(target[2], timeout_s)
            self.streamer.set_setpoint(MapSetpoint(target, start.yaw_map_rad), watch=False)
            self.streamer.start()
            return
        self.start_offboard(start)
        self.arm(retry_denied_for_s=arm_retry_s)
        # ramp the setpoint up at climb speed with velocity feed-forward, then hold at the top
        v = self.config.climb_speed_m_s
        t0 = self._clock()
        duration = alt_m / v
        while (t := self._clock() - t0) < duration:
            sp = MapSetpoint((x, y, z0 + v * t), start.yaw_map_rad, (0.0, 0.0, v))
            self.streamer.set_setpoint(sp, watch=False)
            time.sleep(0.05)
        self.streamer.set_setpoint(MapSetpoint(target, start.yaw_map_rad), watch=False)
        self._wait_altitude(target[2], max(5.0, timeout_s - duration))

    def _wait_altitude(self, z_map_m: float, timeout_s: float, tol_m: float = 0.1) -> None:
        def there() -> bool:
            p = self.position_map_m()
            return p is not None and abs(p[2] - z_map_m) <= tol_m

        if not self.telemetry.wait_for(there, timeout_s):
            p = self.position_map_m()
            raise NotReady(
                f"altitude {z_map_m:.2f} m not reached within {timeout_s:.0f} s "
                f"(at {p[2] if p else float('nan'):.2f} m)"
            )
        self._log(f"at altitude {z_map_m:.2f} m")


def _pname(m: Any) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")
