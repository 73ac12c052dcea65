"""Bridge configuration: a frozen dataclass validated when built (units in the field names)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_bridge.errors import BridgeInputError
from firmware_bridge.frames import MapLocalFrame
from firmware_bridge.url import LinkUrl, parse_url

# Telemetry the bridge asks for with SET_MESSAGE_INTERVAL (message name -> Hz; 0 turns a stream off).
DEFAULT_RATES_HZ: tuple[tuple[str, float], ...] = (
    ("HIGHRES_IMU", 50.0),
    ("RAW_IMU", 50.0),  # ArduPilot's IMU message; PX4 answers UNSUPPORTED, which is fine
    ("OPTICAL_FLOW_RAD", 20.0),
    ("DISTANCE_SENSOR", 20.0),
    ("ATTITUDE", 50.0),
    ("LOCAL_POSITION_NED", 50.0),
    ("EXTENDED_SYS_STATE", 5.0),
    ("SYS_STATUS", 2.0),
    ("CURRENT_MODE", 2.0),
    # Streams PX4's onboard profile sends that the bridge never reads: off (0 = interval -1), which
    # halves the packets both ends pack and parse (PX4's companion link: ~360 msg/s per vehicle).
    ("ATTITUDE_QUATERNION", 0.0),
    ("ODOMETRY", 0.0),
    ("ATTITUDE_TARGET", 0.0),
    ("POSITION_TARGET_LOCAL_NED", 0.0),
    ("ALTITUDE", 0.0),
)


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge needs; validated in __post_init__ (raises BridgeInputError)."""

    url: str  # pymavlink grammar: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyX:BAUD
    source_system: int | None = None  # our MAVLink system id; None adopts the autopilot's
    source_component: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = None  # autopilot system id; None takes the first vehicle heard
    heartbeat_hz: float = 1.0  # our HEARTBEAT rate, Hz
    heartbeat_timeout_s: float = 10.0  # wait for the autopilot's first HEARTBEAT, s
    stream_rate_hz: float = 30.0  # offboard setpoint rate, Hz (>= 20)
    watchdog_s: float = 0.5  # setpoint age after which the streamer holds, s
    command_timeout_s: float = 3.0  # deadline of one command including retries, s
    command_retry_s: float = 0.6  # resend a command when no ACK came within this, s
    mode_timeout_s: float = 3.0  # deadline of a confirmed mode change, s
    prestream_s: float = 1.0  # setpoint streaming before PX4's OFFBOARD switch, s
    offboard_loss_action: str = "hold"  # what the autopilot does when we go silent: hold or land
    ardupilot_hold_mode: str = "BRAKE"  # ArduPilot's hold mode for the watchdog and hold()
    climb_speed_m_s: float = 0.7  # offboard takeoff climb speed, m/s
    signing_key_hex: str | None = None  # 64 hex characters; None: no MAVLink 2 signing
    signing_link_id: int = 0  # our signing link id, 0..255
    rates_hz: tuple[tuple[str, float], ...] = DEFAULT_RATES_HZ
    frame: MapLocalFrame = field(default_factory=MapLocalFrame)  # map <-> LOCAL_NED offset

    def __post_init__(self) -> None:
        parse_url(self.url)
        if self.offboard_loss_action not in ("hold", "land"):
            raise BridgeInputError(
                f"offboard_loss_action must be 'hold' or 'land', got {self.offboard_loss_action!r}"
            )
        for name in (
            "heartbeat_hz",
            "heartbeat_timeout_s",
            "stream_rate_hz",
            "watchdog_s",
            "command_timeout_s",
            "command_retry_s",
            "mode_timeout_s",
            "prestream_s",
            "climb_speed_m_s",
        ):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise BridgeInputError(f"{name} must be a non-negative finite number, got {v!r}")
        if self.stream_rate_hz < 20.0:
            raise BridgeInputError(f"stream_rate_hz must be >= 20 Hz, got {self.stream_rate_hz!r}")
        if not 0.1 <= self.climb_speed_m_s <= 3.0:
            raise BridgeInputError(f"climb_speed_m_s must be in [0.1, 3], got {self.climb_speed_m_s!r}")
        if self.command_retry_s <= 0 or self.command_retry_s > self.command_timeout_s:
            raise BridgeInputError("command_retry_s must be > 0 and <= command_timeout_s")
        if not 0 <= self.signing_link_id <= 255:
            raise BridgeInputError("signing_link_id must be in 0..255")
        _ = self.signing_key  # validates the key

    @property
    def link_url(self) -> LinkUrl:
        return parse_url(self.url)

    @property
    def signing_key(self) -> bytes | None:
        if self.signing_key_hex is None:
            return None
        try:
            key = bytes.fromhex(self.signing_key_hex)
        except ValueError:
            raise BridgeInputError("signing_key_hex must be hexadecimal") from None
        if len(key) != 32:
            raise BridgeInputError("signing_key_hex must be 64 hex characters (32 bytes)")
        return key
