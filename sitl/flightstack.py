"""The personality seam: what a simulated flight stack (PX4 now, ArduPilot later) must provide."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any


class FlightStack(ABC):
    """One vehicle's autopilot. The simulator owns the plant (dynamics, sensors, controller arrays);
    a personality turns MAVLink into setpoints for the shared cascade and the plant state into MAVLink.

    A new personality implements these methods; `sitl/NAME.py` defining `FLIGHT_STACK = TheClass` is
    selected by `Simulator(personality="NAME")` / `swarmpilot-sitl --autopilot NAME` (no other edits).
    The constructor is called as cls(index, plant, cls.make_params(overrides)), then set_system_id().
    """

    personality: str = "?"
    crashed: bool = False
    armed: bool = False
    sysid: int = 1

    @classmethod
    def make_params(cls, overrides: dict[str, float] | None) -> Any:
        """This personality's parameter table with `overrides` applied (PX4's by default)."""
        from sitl.params import ParamTable

        return ParamTable(overrides=overrides)

    def set_system_id(self, sysid: int) -> None:
        """MAVLink system id (instance + 1); a personality also mirrors it into its own parameter."""
        self.sysid = sysid

    @abstractmethod
    def add_link(self, link: Any, kind: str, t: float) -> None:
        """Attach a Link; kind is 'companion' or 'gcs' (chooses the default stream set)."""

    @abstractmethod
    def handle(self, msg: Any, link: Any, t: float) -> None:
        """Process one received MAVLink message at simulation time t (seconds since boot)."""

    @abstractmethod
    def update(self, t: float, dt: float) -> None:
        """Mode logic, failsafes, land detection; write setpoints into the plant's controller arrays."""

    @abstractmethod
    def emit(self, t: float) -> None:
        """Send due telemetry on every link."""

    @abstractmethod
    def mark_crashed(self, reason: str) -> None:
        """The world detected a collision: stop the motors for good and report it."""
