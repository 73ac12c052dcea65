"""The daemon lifecycle walks configuration -> landed, and refuses what the state forbids."""

import pytest

from swarmpilot.daemon.lifecycle import AIRBORNE, Event, Lifecycle, State, TransitionRefused


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        self.t += 1.0
        return self.t


def test_a_whole_mission_walks_every_state_in_order_and_logs_each_transition():
    log = []
    lc = Lifecycle(FakeClock(), log.append)
    for ev in [Event.START, Event.LINK_UP, Event.PREFLIGHT_OK, Event.CMD_TAKEOFF, Event.AT_SLOT,
               Event.CMD_START, Event.MISSION_DONE, Event.TOUCHDOWN]:
        lc.fire(ev)
    assert [t.target for t in log] == [State.LINKING, State.PREFLIGHT, State.READY, State.TAKEOFF,
                                       State.FORMATION, State.MISSION, State.LANDING, State.LANDED]
    assert [t.t_s for t in log] == [101.0 + i for i in range(8)]
    assert lc.history == log


def test_mission_start_is_refused_on_the_ground():
    lc = Lifecycle(FakeClock())
    for ev in [Event.START, Event.LINK_UP, Event.PREFLIGHT_OK]:
        lc.fire(ev)
    with pytest.raises(TransitionRefused, match="cmd_start is not accepted in state ready"):
        lc.fire(Event.CMD_START)
    assert lc.state is State.READY


def test_a_failed_preflight_never_reaches_takeoff():
    lc = Lifecycle(FakeClock())
    for ev in [Event.START, Event.LINK_UP, Event.PREFLIGHT_FAILED]:
        lc.fire(ev)
    assert lc.state is State.FAILED
    assert not lc.try_fire(Event.CMD_TAKEOFF)


@pytest.mark.parametrize("airborne", sorted(AIRBORNE - {State.LANDING}, key=lambda s: s.value))
@pytest.mark.parametrize("event", [Event.SIGTERM, Event.CMD_ABORT, Event.CMD_LAND, Event.LINK_LOST])
def test_every_airborne_state_ends_in_landing_on_sigterm_abort_land_or_link_loss(airborne, event):
    lc = Lifecycle(FakeClock())
    lc.state = airborne
    assert lc.fire(event) is State.LANDING


def test_stale_trajectory_holds_and_a_fresh_one_resumes_the_mission():
    lc = Lifecycle(FakeClock())
    lc.state = State.MISSION
    assert lc.fire(Event.TRAJECTORY_STALE) is State.HOLD
    assert lc.fire(Event.TRAJECTORY_FRESH) is State.MISSION
