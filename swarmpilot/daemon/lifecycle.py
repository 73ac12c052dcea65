"""The vehicle daemon's lifecycle: states, the events that move between them, and a transition log."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass


class State(enum.Enum):
    CONFIGURED = "configured"  # configuration validated, nothing opened yet
    LINKING = "linking"  # waiting for the autopilot's heartbeat
    PREFLIGHT = "preflight"  # offboard-loss action, sensors, estimator checks
    READY = "ready"  # on the ground, armed-able, waiting for takeoff
    TAKEOFF = "takeoff"  # climbing to the slot height
    FORMATION = "formation"  # hovering at the slot, waiting for the mission to start
    MISSION = "mission"  # following the leader trajectory
    HOLD = "hold"  # commanded hold, or a stale trajectory / planner loss
    LANDING = "landing"
    LANDED = "landed"
    FAILED = "failed"  # preflight failed, link lost on the ground, or crashed: never arms again


class Event(enum.Enum):
    START = "start"  # the daemon begins (opens the link)
    LINK_UP = "link_up"
    PREFLIGHT_OK = "preflight_ok"
    PREFLIGHT_FAILED = "preflight_failed"
    CMD_TAKEOFF = "cmd_takeoff"
    AT_SLOT = "at_slot"
    CMD_START = "cmd_start"  # mission start: follow trajectories
    CMD_HOLD = "cmd_hold"
    TRAJECTORY_STALE = "trajectory_stale"
    TRAJECTORY_FRESH = "trajectory_fresh"
    MISSION_DONE = "mission_done"
    CMD_LAND = "cmd_land"
    CMD_ABORT = "cmd_abort"  # land now, from any airborne state
    SIGTERM = "sigterm"
    TOUCHDOWN = "touchdown"
    LINK_LOST = "link_lost"
    CRASH = "crash"  # the autopilot reports a crash / emergency (motors off): fault, stop commanding


AIRBORNE = frozenset({State.TAKEOFF, State.FORMATION, State.MISSION, State.HOLD, State.LANDING})

_T: dict[tuple[State, Event], State] = {
    (State.CONFIGURED, Event.START): State.LINKING,
    (State.LINKING, Event.LINK_UP): State.PREFLIGHT,
    (State.PREFLIGHT, Event.PREFLIGHT_OK): State.READY,
    (State.PREFLIGHT, Event.PREFLIGHT_FAILED): State.FAILED,
    (State.READY, Event.CMD_TAKEOFF): State.TAKEOFF,
    (State.LANDED, Event.CMD_TAKEOFF): State.TAKEOFF,
    (State.TAKEOFF, Event.AT_SLOT): State.FORMATION,
    (State.FORMATION, Event.CMD_START): State.MISSION,
    (State.HOLD, Event.CMD_START): State.MISSION,
    (State.MISSION, Event.TRAJECTORY_STALE): State.HOLD,
    (State.HOLD, Event.TRAJECTORY_FRESH): State.MISSION,
    (State.MISSION, Event.MISSION_DONE): State.LANDING,
    (State.LANDING, Event.TOUCHDOWN): State.LANDED,
    (State.READY, Event.LINK_LOST): State.FAILED,
    (State.PREFLIGHT, Event.LINK_LOST): State.FAILED,
}
for _s in (State.TAKEOFF, State.FORMATION, State.MISSION):
    _T[(_s, Event.CMD_HOLD)] = State.HOLD
for _s in AIRBORNE - {State.LANDING}:
    _T[(_s, Event.CMD_LAND)] = State.LANDING
    _T[(_s, Event.CMD_ABORT)] = State.LANDING
    _T[(_s, Event.SIGTERM)] = State.LANDING
    # Lost link in the air: the autopilot's own offboard-loss failsafe (Hold or Land, set by
    # preflight) flies the vehicle; the daemon treats it as landing and waits for touchdown.
    _T[(_s, Event.LINK_LOST)] = State.LANDING
for _s in (State.FORMATION, State.MISSION, State.HOLD, State.LANDING):
    _T[(_s, Event.TOUCHDOWN)] = State.LANDED
# A crash ends the flight in any airborne state (and after a touchdown that was really a fall).
for _s in AIRBORNE | {State.LANDED}:
    _T[(_s, Event.CRASH)] = State.FAILED


class TransitionRefused(ValueError):
    """An event that the current state does not accept (e.g. a mission start on the ground)."""


@dataclass(frozen=True)
class Transition:
    t_s: float
    source: State
    event: Event
    target: State


class Lifecycle:
    """Table-driven lifecycle; every accepted transition is logged through `on_transition`."""

    def __init__(self, clock: Callable[[], float],
                 on_transition: Callable[[Transition], None] | None = None) -> None:
        self._clock = clock
        self._on_transition = on_transition
        self.state = State.CONFIGURED
        self.history: list[Transition] = []

    def accepts(self, event: Event) -> bool:
        return (self.state, event) in _T

    def fire(self, event: Event) -> State:
        target = _T.get((self.state, event))
        if target is None:
            raise TransitionRefused(f"{event.value} is not accepted in state {self.state.value}")
        tr = Transition(self._clock(), self.state, event, target)
        self.state = target
        self.history.append(tr)
        if self._on_transition is not None:
            self._on_transition(tr)
        return target

    def try_fire(self, event: Event) -> bool:
        """Fire if accepted; for events that may legitimately arrive in any state."""
        if not self.accepts(event):
            return False
        self.fire(event)
        return True

    @property
    def airborne(self) -> bool:
        return self.state in AIRBORNE


# The lifecycle names of VehicleState.lifecycle (swarmpilot.comms.messages.LIFECYCLE_STATES).
WIRE_NAME: dict[State, str] = {
    State.CONFIGURED: "configuration", State.LINKING: "link", State.PREFLIGHT: "preflight",
    State.READY: "ready", State.TAKEOFF: "takeoff", State.FORMATION: "formation",
    State.MISSION: "mission", State.HOLD: "hold", State.LANDING: "landing", State.LANDED: "landed",
    State.FAILED: "fault",
}
