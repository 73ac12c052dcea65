"""MAVLink adapter for PX4 and ArduPilot; knows nothing of formations."""

from firmware_bridge.bridge import Bridge
from firmware_bridge.config import BridgeConfig
from firmware_bridge.errors import (
    BridgeError,
    BridgeInputError,
    CommandDenied,
    CommandTimeout,
    HeartbeatTimeout,
    ModeNotConfirmed,
    NotConnected,
    NotReady,
    ParamError,
    UnsupportedAutopilot,
)
from firmware_bridge.frames import LocalNedSetpoint, MapLocalFrame, MapSetpoint
from firmware_bridge.modes import Autopilot
from firmware_bridge.streamer import SetpointStreamer
from firmware_bridge.url import parse_url

__all__ = [
    "Autopilot",
    "Bridge",
    "BridgeConfig",
    "BridgeError",
    "BridgeInputError",
    "CommandDenied",
    "CommandTimeout",
    "HeartbeatTimeout",
    "LocalNedSetpoint",
    "MapLocalFrame",
    "MapSetpoint",
    "ModeNotConfirmed",
    "NotConnected",
    "NotReady",
    "ParamError",
    "SetpointStreamer",
    "UnsupportedAutopilot",
    "parse_url",
]
