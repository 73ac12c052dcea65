"""Mission start sequencing with a fake session and board: start waits for the planner's first plan."""

import threading
import time

import pytest

from swarmpilot.config import load_mission
from swarmpilot.gcs.missionctl import MissionStarter, MissionStartError, StartTimeouts


class Board:
    def __init__(self):
        self.trajectories = 0
        self.leader = None
        self.lc = {1: "formation", 2: "formation", 3: "formation", 4: "formation"}

    def lifecycles(self):
        return dict(self.lc)


class Session:
    node_id = "gcs-test"

    @staticmethod
    def clock():
        return time.time()


def starter(board, plan_s):
    said = []
    st = MissionStarter(Session(), board, load_mission("config/missions/corridor.yaml"),
                        StartTimeouts(plan_s=plan_s), say=said.append)
    st._republish = lambda: None
    return st, said


def test_the_start_waits_for_the_first_trajectory_published_after_the_mission():
    board = Board()
    board.trajectories = 3  # from before this mission: they do not count
    st, said = starter(board, plan_s=5.0)
    threading.Timer(0.3, lambda: setattr(board, "trajectories", 4)).start()
    t0 = time.monotonic()
    st.wait_first_trajectory(published_before=3)
    assert 0.25 <= time.monotonic() - t0 < 3.0
    assert said == ["first trajectory from planner ?"]


def test_no_trajectory_in_time_is_a_one_line_start_error_and_a_faulty_vehicle_ends_the_wait():
    board = Board()
    st, _ = starter(board, plan_s=0.3)
    with pytest.raises(MissionStartError, match=r"^no leader trajectory within 0.3 s"):
        st.wait_first_trajectory(published_before=0)
    board.lc[2] = "fault"
    st, _ = starter(board, plan_s=5.0)
    with pytest.raises(MissionStartError, match=r"vehicle\(s\) \[2\] in fault"):
        st.wait_first_trajectory(published_before=0)
