"""Migrating virtual leader: followers stay put, every p > 0, the leader sits on the enclosing sphere."""

import math
import pathlib

import numpy as np
import pytest
import yaml

from swarmpilot.formation import (
    FollowerSlot,
    FormationError,
    FormationShape,
    LeaderPath,
    LeaderSegment,
    LeaderTrajectory,
    follower_desired_states,
    migrate,
    reframe_shape,
    straight_slots_map_m,
)
from swarmpilot.geometry import min_enclosing_sphere

CONFIG = pathlib.Path(__file__).resolve().parents[3] / "config" / "formations"


def load_shape(name):
    data = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    slots = tuple(FollowerSlot(f["id"], f["p_m"], f["q_m"], f["h_m"]) for f in data["followers"])
    return FormationShape(data["name"], data["vehicle_radius_m"], slots)


def test_reframe_uses_the_corrected_signs():
    # heading +y: dir = (0, 1), left = (-1, 0); p = 1 behind and q = 2 to the left is (-2, -1)
    shape = reframe_shape([[-2.0, -1.0, 1.5]], [7], [0.0, 0.0, 1.0], math.pi / 2, 0.15)
    f = shape.followers[0]
    assert (f.id, f.p_m, f.q_m, f.h_m) == (7, pytest.approx(1.0), pytest.approx(2.0), pytest.approx(0.5))


def test_reframe_rejects_a_follower_in_front_of_the_leader():
    with pytest.raises(FormationError, match="p_m must be > 0"):
        reframe_shape([[1.0, 0.0, 1.0]], [1], [0.0, 0.0, 1.0], 0.0, 0.15)


@pytest.mark.parametrize("name", ["paper-4", "paper-10"])
@pytest.mark.parametrize("alpha", [math.pi / 2, -math.pi / 2, math.pi, 0.0])
def test_migration_keeps_followers_still_from_straight_slots(name, alpha):
    shape = load_shape(name)
    phi, leader = 0.7, np.array([4.0, -2.0, 1.3])
    pos = straight_slots_map_m(shape, leader, phi)
    psi = phi + alpha
    new_leader, new_shape = migrate(pos, shape.ids, leader[2], psi, 0.15, shape.vehicle_radius_m)
    assert new_shape.ids == shape.ids
    np.testing.assert_allclose(straight_slots_map_m(new_shape, new_leader, psi), pos, atol=1e-9)
    assert np.all(new_shape.p_m >= 0.15 - 1e-9)
    np.testing.assert_allclose(new_shape.h_m, shape.h_m, atol=1e-12)
    assert new_leader[2] == leader[2]
    c, r = min_enclosing_sphere(pos)
    off = new_leader[:2] - np.asarray(c)[:2]
    np.testing.assert_allclose(off, (r + 0.15) * np.array([math.cos(psi), math.sin(psi)]), atol=1e-12)
    # followers computed from the reset path (straight virtual history) are the same positions
    path = LeaderPath(0.0, new_leader, psi)
    fs = follower_desired_states(new_shape, path)
    np.testing.assert_allclose(fs.pos_map_m, pos, atol=1e-9)


@pytest.mark.parametrize("alpha", [math.pi / 2, -math.pi / 2, math.pi])
def test_migration_of_a_formation_stopped_bent_after_a_curve(alpha):
    shape = load_shape("paper-10")
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(2.0, 1.0, 0.0, 0.8),))
    path = LeaderPath()
    path.append_trajectory(tr, 2.0)
    pos = follower_desired_states(shape, path).pos_map_m
    psi = path.end_heading_rad + alpha
    new_leader, new_shape = migrate(pos, shape.ids, 1.0, psi, None, 0.15)
    fs = follower_desired_states(new_shape, LeaderPath(2.0, new_leader, psi))
    np.testing.assert_allclose(fs.pos_map_m, pos, atol=1e-9)
    assert np.all(new_shape.p_m > 0.0)


def test_trajectory_pivot_turn_matches_migrate_for_a_placed_leader():
    shape = load_shape("paper-4")
    start, phi, eps = np.array([1.0, 1.0, 1.0]), 0.3, 0.15
    leader0, shape0 = migrate(straight_slots_map_m(shape, start, phi), shape.ids, 1.0, phi, eps, 0.15)
    c, r = min_enclosing_sphere(straight_slots_map_m(shape0, leader0, phi))
    tr = LeaderTrajectory(
        0.0,
        tuple(leader0),
        phi,
        (LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=-math.pi / 2),),
        migration_radius_m=r + eps,
    )
    leader1, _ = migrate(
        straight_slots_map_m(shape0, leader0, phi), shape0.ids, 1.0, phi - math.pi / 2, eps, 0.15
    )
    np.testing.assert_allclose(tr.state_at(0.5).pos_map_m, leader1, atol=1e-9)


def test_migration_rejects_bad_input():
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.5, 1.0]])
    with pytest.raises(FormationError, match="ids"):
        migrate(pos, [1], 1.0, 0.0, 0.15, 0.15)
    with pytest.raises(FormationError, match=r"\(n, 3\)"):
        migrate(pos[:, :2], [1, 2], 1.0, 0.0, 0.15, 0.15)
    with pytest.raises(FormationError, match="eps_m"):
        migrate(pos, [1, 2], 1.0, 0.0, 0.0, 0.15)
    with pytest.raises(FormationError, match="followers 1 and 2"):
        migrate(np.array([[0.0, 0.0, 1.0], [0.0, 0.1, 1.0]]), [1, 2], 1.0, 0.0, 0.15, 0.15)


@pytest.mark.parametrize("alpha", [math.pi / 2, -math.pi / 2, math.pi])
def test_advance_path_applies_trajectory_migrations_without_moving_followers(alpha):
    from swarmpilot.formation import advance_path

    shape = load_shape("paper-4")
    phi, eps = 0.0, 0.15
    leader0, shape0 = migrate(
        straight_slots_map_m(shape, [0.0, 0.0, 1.0], phi), shape.ids, 1.0, phi, eps, 0.15
    )
    _, r_f = shape0.envelope()
    segs = (
        LeaderSegment(2.0, 0.5, 0.0, 0.0),
        LeaderSegment(0.5, 0.0, 0.0, 0.0, alpha_rad=alpha),
        LeaderSegment(2.0, 0.5, 0.0, 0.0),
    )
    tr = LeaderTrajectory(0.0, tuple(leader0), phi, segs, migration_radius_m=r_f + eps)
    pre = LeaderPath()
    assert pre.append_trajectory(tr, 3.0) == pytest.approx(2.0)  # stops right before the turn
    pos_before = follower_desired_states(shape0, pre).pos_map_m
    path, cur, stopped = LeaderPath(), shape0, []
    for t in np.arange(0.0, 4.5001, 0.05):
        cur, applied = advance_path(cur, path, tr, t)
        st = tr.state_at(t)
        fs = follower_desired_states(cur, path, st.v_h_m_s, st.v_v_m_s)
        if applied:
            assert applied == (pytest.approx(2.0),)
        if 2.0 <= t < 2.49:
            stopped.append(fs.pos_map_m)
            np.testing.assert_allclose(fs.vel_map_m_s, 0.0, atol=1e-12)
    assert len(stopped) >= 9
    for pos in stopped:  # the turn moves nobody
        np.testing.assert_allclose(pos, pos_before, atol=1e-9)
    assert np.all(cur.p_m > 0.0)
    # the pivot model equals migrate() for a leader placed on the sphere of a straight formation
    leader1, shape1 = migrate(pos_before, cur.ids, 1.0, phi + alpha, eps, 0.15)
    np.testing.assert_allclose(tr.state_at(2.0).pos_map_m, leader1, atol=1e-9)
    np.testing.assert_allclose(cur.p_m, shape1.p_m, atol=1e-9)
    np.testing.assert_allclose(cur.q_m, shape1.q_m, atol=1e-9)


def test_advance_path_handles_a_migration_at_the_trajectory_start():
    from swarmpilot.formation import advance_path

    shape = load_shape("paper-4")
    leader0, shape0 = migrate(
        straight_slots_map_m(shape, [0.0, 0.0, 1.0], 0.0), shape.ids, 1.0, 0.0, 0.15, 0.15
    )
    _, r_f = shape0.envelope()
    pos0 = straight_slots_map_m(shape0, leader0, 0.0)
    tr = LeaderTrajectory(
        5.0,
        tuple(leader0),
        0.0,
        (LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=math.pi),),
        migration_radius_m=r_f + 0.15,
    )
    path = LeaderPath()
    cur, applied = advance_path(shape0, path, tr, 5.5)
    assert applied == (5.0,)
    np.testing.assert_allclose(follower_desired_states(cur, path).pos_map_m, pos0, atol=1e-9)
    assert advance_path(cur, path, tr, 6.0)[1] == ()


def test_advance_path_applies_a_turn_that_arrives_late():
    from swarmpilot.formation import advance_path

    shape = load_shape("paper-4")
    leader0, shape0 = migrate(
        straight_slots_map_m(shape, [0.0, 0.0, 1.0], 0.0), shape.ids, 1.0, 0.0, 0.15, 0.15
    )
    _, r_f = shape0.envelope()
    hold = LeaderTrajectory(0.0, tuple(leader0), 0.0, (LeaderSegment(10.0, 0.0, 0.0, 0.0),))
    path = LeaderPath()
    cur, _ = advance_path(shape0, path, hold, 2.0)
    pos0 = follower_desired_states(cur, path).pos_map_m
    # a replan dated t0 = 1.9 with a turn at its start is received at 2.0
    turn = LeaderTrajectory(
        1.9,
        tuple(leader0),
        0.0,
        (LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=math.pi / 2),),
        migration_radius_m=r_f + 0.15,
    )
    cur, applied = advance_path(cur, path, turn, 2.05)
    assert applied == (2.0,)
    assert path.end_heading_rad == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(follower_desired_states(cur, path).pos_map_m, pos0, atol=1e-9)
