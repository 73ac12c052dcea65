"""MissionStarter's takeoff: nobody climbs before every vehicle is ready, then all at once."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from swarmpilot.comms.messages import CommandAck
from swarmpilot.config.mission import load_mission
from swarmpilot.gcs.missionctl import MissionStarter, MissionStartError, StartTimeouts

MISSION = Path(__file__).resolve().parents[3] / "config" / "missions" / "corridor.yaml"


class FakeFleet:
    """Board and session at once: each vehicle has a lifecycle; takeoff is accepted in ready only and
    moves it to takeoff (as the daemon does), start in formation."""

    node_id = "gcs"

    def __init__(self, lifecycles: dict[int, str], answer_delay_s: dict[int, float] | None = None) -> None:
        self.ready: list[str] = ["gcs"]  # planners whose solver for the mission is built
        self.lc = dict(lifecycles)
        self.delay = answer_delay_s or {}
        self.sent: list[tuple[float, str, int]] = []
        self.lock = threading.Lock()

    # session
    def clock(self) -> float:
        return time.time()

    def serve_mission(self, fn) -> None:
        pass

    def publish_mission(self, msg) -> None:
        pass

    def send_command(self, kind: str, vid: int, timeout_s: float) -> list[CommandAck]:
        with self.lock:
            self.sent.append((time.monotonic(), kind, vid))
        time.sleep(self.delay.get(vid, 0.0))
        with self.lock:
            state = self.lc[vid]
            ok = (kind, state) in {("takeoff", "ready"), ("start", "formation")}
            if ok:
                self.lc[vid] = {"takeoff": "formation", "start": "mission"}[kind]
        return [CommandAck(request_id="r", vehicle_id=vid, result="accepted" if ok else "rejected",
                           reason="" if ok else f"{kind} is not accepted in state {state}",
                           lifecycle=state, t_s=time.time())]

    # board
    def lifecycles(self) -> dict[int, str]:
        with self.lock:
            return dict(self.lc)

    def snapshot(self) -> dict:
        return {"planners": [{"id": "gcs"}]}

    def ready_planners(self, mission: str) -> list[str]:
        assert mission == "corridor"
        with self.lock:
            return list(self.ready)


def starter(fleet: FakeFleet, ready_s: float = 5.0) -> MissionStarter:
    return MissionStarter(fleet, fleet, load_mission(MISSION), StartTimeouts(5, 5, ready_s, 5, 5),
                          say=lambda m: None)


def takeoffs(fleet: FakeFleet) -> list[tuple[float, int]]:
    return [(t, v) for t, k, v in fleet.sent if k == "takeoff"]


def test_takeoff_is_sent_only_once_every_vehicle_is_ready_and_then_to_all_together() -> None:
    fleet = FakeFleet({1: "ready", 2: "ready", 3: "preflight", 4: "ready"})

    def finish_preflight() -> None:
        time.sleep(0.6)
        with fleet.lock:
            fleet.lc[3] = "ready"

    threading.Thread(target=finish_preflight, daemon=True).start()
    starter(fleet).run()
    sent = takeoffs(fleet)
    assert sorted(v for _, v in sent) == [1, 2, 3, 4]  # each once: nobody was refused and retried
    times = [t for t, _ in sent]
    assert max(times) - min(times) < 0.1


def test_a_vehicle_slow_to_answer_does_not_hold_back_the_others_takeoff() -> None:
    fleet = FakeFleet({1: "ready", 2: "ready", 3: "ready", 4: "ready"}, answer_delay_s={1: 0.8})
    starter(fleet).run()
    times = [t for t, _ in takeoffs(fleet)]
    assert len(times) == 4 and max(times) - min(times) < 0.3


def test_a_vehicle_that_never_gets_ready_fails_the_start_without_any_takeoff() -> None:
    fleet = FakeFleet({1: "ready", 2: "preflight", 3: "ready", 4: "ready"})
    with pytest.raises(MissionStartError, match="ready for takeoff.*2"):
        starter(fleet, ready_s=0.5).run()
    assert takeoffs(fleet) == []


def test_no_takeoff_is_sent_before_a_planner_can_plan_the_mission():
    fleet = FakeFleet({1: "ready", 2: "ready", 3: "ready", 4: "ready"})
    fleet.ready = []

    def solver_built() -> None:
        time.sleep(0.6)
        with fleet.lock:
            fleet.ready = ["gcs"]

    t0 = time.monotonic()
    threading.Thread(target=solver_built, daemon=True).start()
    starter(fleet).run()
    assert min(t for t, _ in takeoffs(fleet)) - t0 >= 0.6
    fleet2 = FakeFleet({1: "ready", 2: "ready", 3: "ready", 4: "ready"})
    fleet2.ready = []
    with pytest.raises(MissionStartError, match="no planner candidate ready for mission 'corridor'"):
        MissionStarter(fleet2, fleet2, load_mission(MISSION), StartTimeouts(5, 0.5, 5, 5, 5),
                       say=lambda m: None).run()
    assert takeoffs(fleet2) == []
