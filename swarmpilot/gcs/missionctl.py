"""Starting a mission over Zenoh: publish and serve it, take off every slot's vehicle, then start.

Used by `swarmpilot mission start` and `swarmpilot sim run`. The sequence follows the daemon's
lifecycle (docs/daemon.md): `takeoff` is accepted in ready/landed once the vehicle knows the mission,
`start` in formation. A rejected command is retried (the vehicle may still be in preflight or not have
the mission yet) until the step's deadline; a vehicle in `fault` fails the start at once. Takeoff waits
until every vehicle is ready and then goes to all of them at once: one vehicle climbing early and
hovering off its slot was climbed past by a neighbour at 0.29 m (the planner-kill drill).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from swarmpilot.errors import InputError

READY_STATES = frozenset({"ready", "landed"})  # lifecycles that accept takeoff


class MissionStartError(InputError):
    """The mission could not be started (one line: which step, which vehicles)."""


@dataclass(frozen=True)
class StartTimeouts:
    """Deadlines of each step, s."""

    vehicles_s: float = 60.0  # every slot's vehicle alive and publishing its state
    planner_s: float = 30.0  # at least one planner candidate alive
    ready_s: float = 60.0  # takeoff accepted by every vehicle (preflight may still run)
    takeoff_s: float = 90.0  # every vehicle hovering at its slot (formation)
    start_s: float = 20.0  # start accepted, every vehicle in mission


def _wait(
    pred: Callable[[], bool], timeout_s: float, period_s: float = 0.1, tick: Callable[[], None] | None = None
) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        if pred():
            return True
        if time.monotonic() >= deadline:
            return False
        if tick is not None:
            tick()
        time.sleep(period_s)


class MissionStarter:
    """Drives one mission start. `board` is an attached gcs.board.StatusBoard of the same session."""

    def __init__(
        self,
        session: Any,
        board: Any,
        mission: Any,
        timeouts: StartTimeouts | None = None,
        say: Callable[[str], None] = print,
        ack_timeout_s: float = 2.0,
    ) -> None:
        from swarmpilot.comms.convert import mission_to_msg

        self.session = session
        self.board = board
        self.mission = mission
        self.timeouts = timeouts or StartTimeouts()
        self.say = say
        self.ack_timeout_s = ack_timeout_s
        self.msg = mission_to_msg(mission, session.node_id, session.clock())
        self.ids = [f.id for f in mission.formation.followers]
        self._last_publish = 0.0
        self._served = False

    # steps ---------------------------------------------------------------------------------------
    def publish(self) -> None:
        """Serve the mission (late joiners query it) and publish it; re-published about once a second."""
        if not self._served:
            self.session.serve_mission(lambda: self.msg)
            self._served = True
        self.session.publish_mission(self.msg)
        self._last_publish = time.monotonic()

    def _republish(self) -> None:
        if time.monotonic() - self._last_publish >= 1.0:
            self.publish()

    def wait_vehicles(self) -> None:
        want = set(self.ids)

        def ok() -> bool:
            return want <= set(self.board.lifecycles())

        if not _wait(ok, self.timeouts.vehicles_s, tick=self._republish):
            missing = sorted(want - set(self.board.lifecycles()))
            raise MissionStartError(
                f"vehicle(s) {missing} of the formation not on the bus after {self.timeouts.vehicles_s:g} s"
            )
        self.say(f"vehicles on the bus: {sorted(want)}")

    def wait_planner(self) -> None:
        """A planner candidate alive, and one whose solver for this mission is built: no takeoff before
        the mission can be planned (a 60-90 s solver build beside ten vehicles taking off on two cores
        starved their setpoint streams into the autopilots' hold, /tmp/s10l)."""
        started = time.monotonic()
        if not _wait(
            lambda: bool(self.board.snapshot()["planners"]), self.timeouts.planner_s, tick=self._republish
        ):
            raise MissionStartError(f"no planner candidate alive after {self.timeouts.planner_s:g} s")
        names = ", ".join(p["id"] for p in self.board.snapshot()["planners"])
        self.say(f"planner candidates: {names}")
        left = max(1.0, self.timeouts.planner_s - (time.monotonic() - started))
        if not _wait(lambda: bool(self.board.ready_planners(self.msg.name)), left, tick=self._republish):
            raise MissionStartError(f"no planner candidate ready for mission {self.msg.name!r} after "
                                    f"{self.timeouts.planner_s:g} s (its solver still building?)")
        ready = ", ".join(self.board.ready_planners(self.msg.name))
        self.say(f"planner ready for {self.msg.name!r}: {ready}")

    def _fault(self, ids: list[int]) -> None:
        bad = [v for v in ids if self.board.lifecycles().get(v) == "fault"]
        if bad:
            raise MissionStartError(f"vehicle(s) {bad} in fault (preflight failed or link lost)")

    def _send_each(self, kind: str, ids: list[int]) -> dict[int, Any]:
        """Send `kind` to each of `ids` at the same time (one query each, in parallel, so that a silent
        vehicle's ack timeout delays nobody); returns each vehicle's ack or None."""

        def one(vid: int) -> Any:
            acks = self.session.send_command(kind, vid, timeout_s=self.ack_timeout_s)
            return next((a for a in acks if a.vehicle_id == vid), None)

        with ThreadPoolExecutor(max_workers=max(1, min(len(ids), 16))) as pool:
            return dict(zip(ids, pool.map(one, ids), strict=True))

    def command_all(self, kind: str, deadline_s: float) -> None:
        """Send `kind` to every vehicle at once until each accepted; retries rejections."""
        pending = list(self.ids)
        reasons: dict[int, str] = {}
        deadline = time.monotonic() + deadline_s
        while pending:
            self._fault(pending)
            for vid, ack in self._send_each(kind, pending).items():
                if ack is not None and ack.accepted:
                    pending.remove(vid)
                else:
                    reasons[vid] = "no answer" if ack is None else f"{ack.result}: {ack.reason}"
            if not pending:
                break
            if time.monotonic() >= deadline:
                why = "; ".join(f"{v}: {reasons.get(v, '?')}" for v in pending)
                raise MissionStartError(f"{kind} not accepted within {deadline_s:g} s by vehicle(s) {why}")
            why_not = "; ".join(reasons[v] for v in pending)
            self.say(f"{kind}: vehicle(s) {pending} not yet ({why_not}), retrying")
            self._republish()
            time.sleep(0.5)
        self.say(f"{kind}: accepted by {self.ids}")

    def wait_ready(self, timeout_s: float) -> None:
        """Every vehicle through preflight (ready or landed), so the takeoff reaches all at once."""
        self.wait_lifecycle(set(READY_STATES), timeout_s, "ready for takeoff")

    def wait_lifecycle(self, states: set[str], timeout_s: float, what: str) -> None:
        def ok() -> bool:
            lc = self.board.lifecycles()
            self._fault(self.ids)
            return all(lc.get(v) in states for v in self.ids)

        if not _wait(ok, timeout_s, tick=self._republish):
            lc = self.board.lifecycles()
            late = {v: lc.get(v) for v in self.ids if lc.get(v) not in states}
            raise MissionStartError(f"{what}: not reached within {timeout_s:g} s by {late}")
        self.say(f"{what}: all {len(self.ids)} vehicles")

    def run(self, takeoff: bool = True) -> None:
        t = self.timeouts
        self.publish()
        self.say(f"mission {self.msg.name!r} published ({len(self.msg.obstacles)} known obstacles)")
        self.wait_vehicles()
        self.wait_planner()
        if takeoff:
            started = time.monotonic()
            self.wait_ready(t.ready_s)
            self.command_all("takeoff", max(5.0, t.ready_s - (time.monotonic() - started)))
            self.wait_lifecycle({"formation"}, t.takeoff_s, "in formation at the slots")
        self.command_all("start", t.start_s)
        # hold counts: a started vehicle holds its slot until the planner's first trajectory, which on
        # corridor-10 came a minute after the start (a 64 s solver warm-up on a loaded machine, /tmp/s10f)
        self.wait_lifecycle({"mission", "hold", "landing", "landed"}, t.start_s,
                            "started (flying the mission, or holding for its first trajectory)")
