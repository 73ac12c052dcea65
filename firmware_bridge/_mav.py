"""Lazy pymavlink import that guarantees MAVLink 2 framing (PACKAGES.md: MAVLINK20=1 first)."""

from __future__ import annotations

import os
from typing import Any

_mavutil: Any = None


def mavutil() -> Any:
    global _mavutil
    if _mavutil is None:
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil as mu

        if getattr(mu.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
            mu.set_dialect("all")  # imported earlier without MAVLINK20: reload the v2 dialect
        _mavutil = mu
    return _mavutil


def mavlink() -> Any:
    return mavutil().mavlink


def command_name(command: int) -> str:
    entry = mavlink().enums.get("MAV_CMD", {}).get(command)
    return entry.name if entry is not None else f"MAV_CMD_{command}"
