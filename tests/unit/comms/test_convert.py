"""LeaderTrajectory/ShapeMsg <-> swarmpilot.formation conversions: exact round trips, same motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmpilot.comms.codec import Decoder, DropCounters, encode
from swarmpilot.comms.convert import shape_from_msg, shape_to_msg
from swarmpilot.comms.messages import LeaderTrajectory
from swarmpilot.config.formation_file import load_formation
from swarmpilot.errors import InputError
from swarmpilot.formation import LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FormationTrajectory

T0 = 1.8e9


def _traj() -> FormationTrajectory:
    segs = (LeaderSegment(0.5, 0.4, 0.0, 0.2), LeaderSegment(0.0, 0.0, 0.0, 0.0, math.radians(90)),
            LeaderSegment(0.5, 0.3, 0.1, -0.1), LeaderSegment(0.3, 0.0, 0.0, 0.0, -0.4))
    return FormationTrajectory(T0, (1.0, 5.0, 1.5), 0.1, segs, migration_radius_m=0.8)


def test_a_formation_trajectory_survives_message_encoding_and_moves_the_same():
    shape = load_formation("config/formations/paper-4.yaml")
    traj = _traj()
    msg = LeaderTrajectory.from_formation(traj, shape, epoch=3, seq=9, planner_id="gcs", planner_priority=0,
                                          dt_s=0.25, lateral_scale=0.7)
    assert [m.segment for m in msg.migrations] == [1, 3]
    assert msg.migrations[0].t_s == pytest.approx(T0 + 0.5)
    wire = Decoder(LeaderTrajectory, DropCounters()).decode(encode(msg))
    assert wire == msg
    back = wire.to_formation()
    assert back.segments == traj.segments
    ts = np.linspace(T0 - 0.5, T0 + 2.0, 51)
    a, b = traj.sample(ts), back.sample(ts)
    np.testing.assert_allclose(b.pos_map_m, a.pos_map_m, atol=1e-12)
    np.testing.assert_allclose(b.heading_rad, a.heading_rad, atol=1e-12)


def test_the_shape_round_trips_unscaled_and_the_flown_shape_has_q_compressed():
    shape = load_formation("config/formations/paper-4.yaml")
    msg = shape_to_msg(shape, lateral_scale=0.5)
    assert shape_from_msg(msg) == shape
    flown = shape_from_msg(msg, scaled=True)
    assert [f.q_m for f in flown.followers] == pytest.approx([0.5 * f.q_m for f in shape.followers])
    assert [f.p_m for f in flown.followers] == [f.p_m for f in shape.followers]


def test_a_turn_while_moving_is_refused_by_the_message_as_by_the_formation_model():
    with pytest.raises(InputError, match="turn"):
        LeaderSegment(0.5, 0.4, 0.0, 0.0, 0.3)
    shape = load_formation("config/formations/paper-4.yaml")
    ok = LeaderTrajectory.from_formation(_traj(), shape, epoch=1, seq=1, planner_id="gcs",
                                         planner_priority=0, dt_s=0.25)
    assert ok.start_v_h_m_s == pytest.approx(0.4)


def test_a_mission_file_becomes_a_message_without_hidden_obstacles_and_comes_back_equivalent():
    from swarmpilot.comms.convert import mission_from_msg, mission_to_msg
    from swarmpilot.comms.messages import Mission
    from swarmpilot.config import load_mission

    m = load_mission("config/missions/office.yaml")
    msg = mission_to_msg(m, "gcs", T0)
    assert "late-panel" not in {o.id for o in msg.obstacles}
    assert len(msg.obstacles) == len(m.world.known_obstacles)
    wire = Decoder(Mission, DropCounters()).decode(encode(msg))
    assert wire == msg
    back = mission_from_msg(wire)
    assert back.planner == m.planner
    assert back.formation == m.formation
    np.testing.assert_allclose(back.target_pos_m, m.target_pos_m)
    for a, b in zip(back.world.obstacles, m.world.known_obstacles, strict=True):
        assert a.id == b.id and a.kind == b.kind
        np.testing.assert_allclose(a.polytope.aabb_min_m, b.polytope.aabb_min_m)
        np.testing.assert_allclose(a.polytope.aabb_max_m, b.polytope.aabb_max_m)
    # The shared map's sensed obstacles join the rebuilt world.
    panel = m.world.obstacle("late-panel")
    from swarmpilot.comms.convert import obstacle_to_msg

    withpanel = mission_from_msg(wire, [obstacle_to_msg(panel, "2", T0, source="sensed")])
    assert withpanel.world.obstacle("late-panel").kind == "box"


def test_a_mission_with_refused_planner_parameters_is_a_one_line_config_error():
    import msgspec

    from swarmpilot.comms.convert import mission_from_msg, mission_to_msg
    from swarmpilot.config import load_mission
    from swarmpilot.errors import ConfigError

    msg = mission_to_msg(load_mission("config/missions/corridor.yaml"), "gcs", T0)
    bad = msgspec.structs.replace(msg, planner={**msg.planner, "rho_max": 0.5, "future_knob": 3.0})
    with pytest.raises(ConfigError, match="rho_max"):
        mission_from_msg(bad)
