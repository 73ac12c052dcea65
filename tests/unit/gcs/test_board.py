"""The ground station's picture of the swarm: newest state per vehicle, leader by the trajectory gate."""

from __future__ import annotations

from swarmpilot.comms.election import Candidate
from swarmpilot.comms.messages import LeaderTrajectory, SegmentMsg, ShapeMsg, SlotMsg, VehicleState
from swarmpilot.gcs.board import StatusBoard, render_table

T = 1.8e9


class Clock:
    def __init__(self) -> None:
        self.t = T

    def __call__(self) -> float:
        return self.t


def state(vid: int, t: float, lifecycle: str = "mission", **kw) -> VehicleState:
    base = dict(
        id=vid,
        t_s=t,
        pos_map_m=(1.0, 2.0, 1.2),
        vel_map_m_s=(0.0, 0.0, 0.0),
        yaw_rad=0.0,
        pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)),
        lifecycle=lifecycle,
        mode="OFFBOARD",
        armed=True,
        battery_frac=0.5,
        leader_id="gcs",
        leader_epoch=3,
        formation_error_m=0.04,
    )
    base.update(kw)
    return VehicleState(**base)


def traj(planner: str, epoch: int, seq: int, priority: int = 0) -> LeaderTrajectory:
    return LeaderTrajectory(
        epoch=epoch,
        seq=seq,
        planner_id=planner,
        planner_priority=priority,
        t0_s=T,
        start_pos_map_m=(0.0, 0.0, 1.0),
        start_heading_rad=0.0,
        start_v_h_m_s=0.0,
        dt_s=0.25,
        segments=(SegmentMsg(1.0, 0.2, 0.0, 0.0),),
        shape=ShapeMsg(followers=(SlotMsg(1, 0.5, 0.4, 0.0),)),
    )


def test_the_newest_state_wins_and_a_reordered_older_one_is_ignored():
    b = StatusBoard(Clock())
    b.on_state(state(2, T + 1.0, "hold"))
    b.on_state(state(2, T + 0.5, "mission"))
    assert b.lifecycles() == {2: "hold"}


def test_the_leader_is_the_gate_accepted_planner_and_lost_when_its_token_goes():
    b = StatusBoard(Clock())
    b.on_planner(Candidate(0, "gcs"), True)
    b.on_planner(Candidate(10, "1"), True)
    b.on_trajectory(traj("gcs", 3, 0))
    b.on_trajectory(traj("1", 2, 5, priority=10))  # older epoch: refused, as the vehicles refuse it
    snap = b.snapshot()
    assert snap["leader"]["planner_id"] == "gcs" and snap["leader"]["epoch"] == 3
    assert [p["id"] for p in snap["planners"]] == ["gcs", "1"]
    b.on_planner(Candidate(0, "gcs"), False)
    assert b.snapshot()["leader"]["lost"] is True
    b.on_trajectory(traj("1", 4, 0, priority=10))
    assert b.snapshot()["leader"] == {"planner_id": "1", "epoch": 4, "seq": 0, "age_s": 0.0, "lost": False}


def test_the_table_shows_every_column_and_vehicles_that_are_alive_without_a_state():
    clock = Clock()
    b = StatusBoard(clock)
    b.on_vehicle(1, True)
    b.on_vehicle(3, True)
    b.on_state(state(1, T))
    b.on_trajectory(traj("gcs", 3, 7))
    clock.t = T + 3.0
    text = render_table(b.snapshot())
    assert "leader: gcs  epoch 3  seq 7" in text
    row = next(line for line in text.splitlines() if line.strip().startswith("1 "))
    for col in ("mission", "OFFBOARD", "yes", "50%", "1.00", "0.040", "gcs@3", "stale"):
        assert col in row, (col, row)
    assert "(alive, no state yet)" in text
