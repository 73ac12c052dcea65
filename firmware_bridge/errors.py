"""Typed errors of the autopilot link; each subclasses a builtin so callers can catch broadly."""

from __future__ import annotations

from swarmpilot.errors import InputError

# MAV_RESULT names, so errors read well without importing pymavlink.
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "COMMAND_UNSUPPORTED_MAV_FRAME",
}


class BridgeInputError(InputError):
    """Bad argument or configuration given to the bridge (a URL, a setpoint, a mode name)."""


class BridgeError(RuntimeError):
    """Something the autopilot or the link did not do."""


class NotConnected(BridgeError, ConnectionError):
    """The link is not open, or no autopilot has been heard yet."""


class HeartbeatTimeout(BridgeError, TimeoutError):
    """No autopilot HEARTBEAT arrived within the allowed time."""


class CommandTimeout(BridgeError, TimeoutError):
    """No COMMAND_ACK (or confirmation) for a command within its deadline, retries included."""

    def __init__(self, command: int, command_name: str, timeout_s: float, attempts: int) -> None:
        super().__init__(
            f"{command_name} ({command}): no answer within {timeout_s:.1f} s ({attempts} attempts)"
        )
        self.command = command
        self.command_name = command_name
        self.attempts = attempts


class CommandDenied(BridgeError):
    """The autopilot answered a command with a MAV_RESULT other than ACCEPTED."""

    def __init__(self, command: int, command_name: str, result: int, text: str = "") -> None:
        result_name = MAV_RESULT_NAMES.get(result, str(result))
        msg = f"{command_name} ({command}) denied: {result_name} ({result})"
        if text:
            msg += f": {text}"
        super().__init__(msg)
        self.command = command
        self.command_name = command_name
        self.result = result
        self.result_name = result_name
        self.text = text

    @property
    def temporary(self) -> bool:
        """True if the autopilot may accept the same command later (TEMPORARILY_REJECTED)."""
        return self.result == 1


class ModeNotConfirmed(BridgeError, TimeoutError):
    """A mode change was acknowledged but HEARTBEAT/CURRENT_MODE never showed the new mode."""


class ParamError(BridgeError):
    """A parameter could not be set or read back with the requested value."""


class UnsupportedAutopilot(BridgeError):
    """The autopilot is neither PX4 nor ArduPilot, or lacks what the operation needs."""


class NotReady(BridgeError, TimeoutError):
    """A precondition (position estimate, landed state, altitude) was not reached in time."""
