"""LeaderPath and follower desired states against closed forms and finite differences."""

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
    r_min_m,
    straight_slots_map_m,
)

CONFIG = pathlib.Path(__file__).resolve().parents[3] / "config" / "formations"


def load_shape(name):
    data = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    slots = tuple(FollowerSlot(f["id"], f["p_m"], f["q_m"], f["h_m"]) for f in data["followers"])
    return FormationShape(data["name"], data["vehicle_radius_m"], slots)


def unit(a):
    return np.array([math.cos(a), math.sin(a)])


# --- LeaderPath -----------------------------------------------------------------------------------


def test_single_sample_path_is_the_straight_line_behind_and_ahead():
    path = LeaderPath(0.0, [1.0, 2.0, 3.0], 0.5)
    xy, heading, kappa = path.pose_at_arc(np.array([-2.0, 0.0, 1.0]))
    np.testing.assert_allclose(xy, [[1, 2] - 2 * unit(0.5), [1, 2], [1, 2] + unit(0.5)], atol=1e-12)
    np.testing.assert_allclose(heading, 0.5)
    np.testing.assert_array_equal(kappa, 0.0)


def test_arc_samples_give_exact_arc_length_and_interpolate_on_the_circle():
    v, om, phi0 = 1.0, 0.5, 0.0
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), phi0, (LeaderSegment(4.0, v, 0.0, om),))
    path = LeaderPath()
    for t in np.linspace(0.0, 4.0, 9):  # 0.25 rad between samples
        st = tr.state_at(t)
        path.append(t, st.pos_map_m, st.heading_rad)
    assert path.end_arc_m == pytest.approx(4.0, abs=1e-12)
    s = np.linspace(0.0, 4.0, 57)
    xy, heading, kappa = path.pose_at_arc(s)
    c = np.array([0.0, 2.0])
    np.testing.assert_allclose(np.linalg.norm(xy - c, axis=1), 2.0, atol=1e-12)
    np.testing.assert_allclose(xy, tr.sample(s / v).pos_map_m[:, :2], atol=1e-12)
    np.testing.assert_allclose(kappa[:-1], om / v, atol=1e-12)
    np.testing.assert_allclose(np.cos(heading), np.cos(om * s), atol=1e-12)
    # behind the first sample: straight along the first heading
    xy_b, _, k_b = path.pose_at_arc(-0.7)
    np.testing.assert_allclose(xy_b, [-0.7, 0.0], atol=1e-12)
    assert k_b == 0.0


def test_append_trajectory_in_ticks_equals_one_call_and_is_exact():
    segs = (
        LeaderSegment(1.0, 1.0, 0.0, 0.0),
        LeaderSegment(7.0, 1.0, 0.05, 0.9),
        LeaderSegment(2.0, 0.6, 0.0, -0.5),
    )
    tr = LeaderTrajectory(3.0, (0.0, 0.0, 1.0), 1.0, segs)
    one = LeaderPath()
    assert one.append_trajectory(tr, 13.0) is None
    ticks = LeaderPath()
    for t in np.arange(3.0, 13.0001, 0.05):
        assert ticks.append_trajectory(tr, t) is None
    s = np.linspace(-1.0, 8.0, 301)  # v_h = 1 up to s = 8, so t = 3 + s
    for path in (one, ticks):
        xy, heading, kappa = path.pose_at_arc(s)
        ref = tr.sample(3.0 + np.clip(s, 0, None))
        m = s >= 0
        np.testing.assert_allclose(xy[m], ref.pos_map_m[m, :2], atol=1e-10)
        np.testing.assert_allclose(np.cos(heading[m] - ref.heading_rad[m]), 1.0, atol=1e-12)
        t = np.linspace(3.0, 13.0, 77)
        np.testing.assert_allclose(path.arc_at_time(t), tr.sample(t).arc_length_m, atol=1e-10)
        np.testing.assert_allclose(path.z_at_time(t), tr.sample(t).pos_map_m[:, 2], atol=1e-10)


def test_append_trajectory_stops_before_a_migration_and_continues_after_reset():
    segs = (
        LeaderSegment(2.0, 1.0, 0.0, 0.0),
        LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=math.pi / 2),
        LeaderSegment(2.0, 1.0, 0.0, 0.0),
    )
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, segs, migration_radius_m=0.5)
    path = LeaderPath()
    assert path.append_trajectory(tr, 1.0) is None
    t_m = path.append_trajectory(tr, 4.0)
    assert t_m == pytest.approx(2.0)
    np.testing.assert_allclose(path.end_pos_map_m, [2.0, 0.0, 1.0], atol=1e-12)
    assert path.end_heading_rad == pytest.approx(0.0)
    st = tr.state_at(t_m)
    path.reset(st.pos_map_m, st.heading_rad, t_m)
    assert path.append_trajectory(tr, 4.0) is None
    np.testing.assert_allclose(path.end_pos_map_m, tr.state_at(4.0).pos_map_m, atol=1e-12)
    # after the reset the history behind the leader is straight along the new heading
    xy, heading, _ = path.pose_at_arc(path.end_arc_m - 2.0)
    np.testing.assert_allclose(xy, st.pos_map_m[:2] - np.array([0.0, 1.0]), atol=1e-12)
    assert heading == pytest.approx(math.pi / 2)


def test_path_rejects_time_going_back_backwards_motion_and_turns_in_place():
    path = LeaderPath(1.0, [0.0, 0.0, 1.0], 0.0)
    with pytest.raises(FormationError, match="before the latest sample"):
        path.append(0.5, [1.0, 0.0, 1.0], 0.0)
    with pytest.raises(FormationError, match="backwards"):
        path.append(2.0, [-1.0, 0.0, 1.0], 0.0)
    with pytest.raises(FormationError, match="without horizontal motion"):
        path.append(2.0, [0.0, 0.0, 1.0], 0.3)
    path.append(2.0, [0.0, 0.0, 1.5], 0.0)  # a pure climb only updates z
    assert len(path) == 1 and path.end_pos_map_m[2] == 1.5
    with pytest.raises(FormationError, match="empty"):
        LeaderPath().pose_at_arc(0.0)


def test_keep_m_prunes_old_samples_without_changing_recent_queries():
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(100.0, 1.0, 0.0, 0.3),))
    full, pruned = LeaderPath(), LeaderPath(keep_m=2.0, capacity=8)
    for t in np.arange(0.0, 100.0001, 0.1):
        full.append_trajectory(tr, t)
        pruned.append_trajectory(tr, t)
    assert len(pruned) < 40 < len(full)
    s = full.end_arc_m - np.linspace(0.0, 2.0, 21)
    np.testing.assert_allclose(pruned.pose_at_arc(s)[0], full.pose_at_arc(s)[0], atol=1e-12)
    cp = pruned.copy()
    cp.append_trajectory(tr, 100.0)  # same time: nothing changes
    cp.reset([0, 0, 0], 0.0)
    assert pruned.end_arc_m == pytest.approx(100.0)


# --- follower desired states ----------------------------------------------------------------------


def test_straight_line_followers_sit_on_their_slots_with_leader_velocity():
    shape = load_shape("paper-10")
    tr = LeaderTrajectory(0.0, (1.0, 1.0, 1.5), 0.4, (LeaderSegment(10.0, 0.7, 0.2, 0.0),))
    path = LeaderPath()
    path.append_trajectory(tr, 3.0)
    st = tr.state_at(3.0)
    fs = follower_desired_states(shape, path, st.v_h_m_s, st.v_v_m_s)
    np.testing.assert_allclose(fs.pos_map_m, straight_slots_map_m(shape, st.pos_map_m, 0.4), atol=1e-12)
    np.testing.assert_allclose(
        fs.vel_map_m_s, np.tile([0.7 * math.cos(0.4), 0.7 * math.sin(0.4), 0.2], (10, 1)), atol=1e-12
    )
    np.testing.assert_allclose(fs.acc_map_m_s2, 0.0, atol=1e-12)
    np.testing.assert_allclose(fs.yaw_rad, 0.4)
    assert fs.ids == shape.ids


def test_circular_arc_followers_on_concentric_arcs_with_scaled_speeds():
    shape = load_shape("paper-4")
    v, om = 1.0, 0.8  # R = 1.25 m
    R = v / om
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(6.0, v, 0.0, om),))
    path = LeaderPath()
    path.append_trajectory(tr, 5.0)
    st = tr.state_at(5.0)
    fs = follower_desired_states(shape, path, st.v_h_m_s, st.v_v_m_s)
    centre = np.array([0.0, R])
    rel = fs.pos_map_m[:, :2] - centre
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), R - shape.q_m, atol=1e-12)
    # follower i is where the leader was p_i / v seconds ago, shifted by q along the radius
    ang = np.arctan2(rel[:, 0], -rel[:, 1]) - om * (5.0 - shape.p_m / v)
    np.testing.assert_allclose(np.cos(ang), 1.0, atol=1e-12)
    speed = np.linalg.norm(fs.vel_map_m_s[:, :2], axis=1)
    np.testing.assert_allclose(speed, v * (1 - shape.q_m * om / v), atol=1e-12)
    np.testing.assert_allclose(fs.speed_factor, 1 - shape.q_m / R, atol=1e-12)
    # centripetal acceleration v_i^2 / (R - q_i), towards the centre
    acc = fs.acc_map_m_s2[:, :2]
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), speed**2 / (R - shape.q_m), atol=1e-12)
    np.testing.assert_allclose(
        np.sum(acc * rel, axis=1) / np.linalg.norm(rel, axis=1), -np.linalg.norm(acc, axis=1), atol=1e-12
    )
    np.testing.assert_allclose(fs.yaw_rate_rad_s, om, atol=1e-12)
    np.testing.assert_allclose(fs.pos_map_m[:, 2], 1.0 + shape.h_m)


def test_paper_4_outer_follower_runs_rho_max_times_leader_speed_at_r_min():
    shape = load_shape("paper-4")
    R = r_min_m(shape, 1.4)
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(5.0, 1.0, 0.0, -1.0 / R),))  # right turn
    path = LeaderPath()
    path.append_trajectory(tr, 3.0)
    fs = follower_desired_states(shape, path, 1.0)
    np.testing.assert_allclose(fs.speed_factor, 1 + shape.q_m / R, atol=1e-12)
    assert fs.speed_factor.max() == pytest.approx(1.4)


def test_followers_on_the_virtual_straight_history_before_an_arc_starts():
    shape = load_shape("paper-4")
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(5.0, 1.0, 0.0, 0.5),))
    path = LeaderPath()
    path.append_trajectory(tr, 0.6)  # leader 0.6 m into the arc: followers at p=0.9 still behind the start
    fs = follower_desired_states(shape, path, 1.0)
    np.testing.assert_allclose(fs.pos_map_m[2:, :2], [[-0.3, 0.4], [-0.3, -0.4]], atol=1e-12)
    np.testing.assert_allclose(fs.vel_map_m_s[2:], [[1, 0, 0], [1, 0, 0]], atol=1e-12)
    assert fs.acc_map_m_s2[2:].max() == pytest.approx(0.0, abs=1e-12)


def test_feed_forward_equals_finite_differences_of_positions():
    shape = load_shape("paper-10")
    segs = (
        LeaderSegment(1.0, 0.8, 0.0, 0.0),
        LeaderSegment(2.5, 0.8, 0.1, 0.6),
        LeaderSegment(2.0, 0.6, -0.2, -0.9),
        LeaderSegment(1.5, 1.0, 0.0, 0.2),
    )
    tr = LeaderTrajectory(0.0, (2.0, -1.0, 1.2), -0.5, segs)
    path = LeaderPath()
    path.append_trajectory(tr, tr.end_time_s)
    h = 1e-4
    rng = np.random.default_rng(3)
    t = rng.uniform(0.0, tr.end_time_s, 400)
    # keep times whose +-h window crosses no trajectory knot and no follower crosses a path knot
    tk = tr.knot_times_s
    sk = np.concatenate([[0.0], np.cumsum([sg.v_h_m_s * sg.duration_s for sg in segs])])  # arc at the knots
    s_now = tr.sample(t).arc_length_m
    si = s_now[:, None] - shape.p_m
    ok = (np.min(np.abs(t[:, None] - tk), axis=1) > 3 * h) & np.all(
        np.min(np.abs(si[..., None] - sk), axis=-1) > 3 * h, axis=1
    )
    t = t[ok]
    assert t.size > 100

    def states(tt):
        st = tr.sample(tt)
        return follower_desired_states(
            shape,
            path,
            st.v_h_m_s,
            st.v_v_m_s,
            leader_arc_m=path.arc_at_time(tt),
            leader_z_m=path.z_at_time(tt),
        )

    f0, fm, fp = states(t), states(t - h), states(t + h)
    assert f0.pos_map_m.shape == (t.size, 10, 3)
    vel_fd = (fp.pos_map_m - fm.pos_map_m) / (2 * h)
    acc_fd = (fp.pos_map_m - 2 * f0.pos_map_m + fm.pos_map_m) / h**2
    np.testing.assert_allclose(f0.vel_map_m_s, vel_fd, atol=1e-7)
    np.testing.assert_allclose(f0.acc_map_m_s2, acc_fd, atol=2e-5)
    yaw_fd = np.angle(np.exp(1j * (fp.yaw_rad - fm.yaw_rad))) / (2 * h)
    np.testing.assert_allclose(f0.yaw_rate_rad_s, yaw_fd, atol=1e-7)


def test_curvature_window_spreads_an_off_axis_followers_speed_step_into_its_acceleration():
    # straight, then a right arc (k = -1): the follower at q = -0.5 (inside) slows from 0.6 to 0.3 m/s
    shape = FormationShape("one", 0.15, (FollowerSlot(1, 1.0, -0.5, 0.0),))
    v = 0.6
    segs = (LeaderSegment(2.0, v, 0.0, 0.0), LeaderSegment(3.0, v, 0.0, -v))
    tr = LeaderTrajectory(0.0, (0.0, 0.0, 1.0), 0.0, segs)
    w = 0.05
    step_s = 1.2 + 1.0  # the leader's arc when the follower (p = 1) reaches the arc's start

    def tangential_acc(s_leader, window):
        path = LeaderPath()
        path.append_trajectory(tr, s_leader / v)
        fs = follower_desired_states(shape, path, v, curvature_window_m=window)
        vel = fs.vel_map_m_s[0, :2]
        return float(fs.acc_map_m_s2[0, :2] @ (vel / np.linalg.norm(vel))), float(np.linalg.norm(vel))

    assert tangential_acc(step_s - 0.02, None)[0] == pytest.approx(0.0, abs=1e-9)  # exact: no rate yet
    for ds in (-0.04, -0.01, 0.01, 0.04):  # inside the window: v^2 * (f_after - f_before) / 2w
        acc, _speed = tangential_acc(step_s + ds, w)
        assert acc == pytest.approx(v * v * (0.5 - 1.0) / (2 * w), rel=1e-6)
    for ds in (-0.06, 0.06):  # outside it: none
        assert tangential_acc(step_s + ds, w)[0] == pytest.approx(0.0, abs=1e-9)
    # over the window (2w of arc at v: 2w / v seconds) the acceleration adds up to the speed step
    assert v * v * (0.5 - 1.0) / (2 * w) * (2 * w / v) == pytest.approx(
        tangential_acc(step_s + 0.1, None)[1] - tangential_acc(step_s - 0.1, None)[1], rel=1e-9)


def test_vectorised_times_equal_one_call_per_time_and_fixed_yaw():
    shape = load_shape("paper-4")
    tr = LeaderTrajectory(
        0.0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(2.0, 1.0, 0.0, 0.0), LeaderSegment(3.0, 1.0, 0.1, 0.7))
    )
    path = LeaderPath()
    path.append_trajectory(tr, 5.0)
    t = np.linspace(0.5, 5.0, 7)
    st = tr.sample(t)
    many = follower_desired_states(
        shape,
        path,
        st.v_h_m_s,
        st.v_v_m_s,
        leader_arc_m=st.arc_length_m,
        leader_z_m=st.pos_map_m[:, 2],
        fixed_yaw_rad=1.0,
    )
    for k, tk in enumerate(t):
        p = LeaderPath()
        p.append_trajectory(tr, tk)
        one = follower_desired_states(shape, p, st.v_h_m_s[k], st.v_v_m_s[k], fixed_yaw_rad=1.0)
        np.testing.assert_allclose(many.pos_map_m[k], one.pos_map_m, atol=1e-12)
        np.testing.assert_allclose(many.vel_map_m_s[k], one.vel_map_m_s, atol=1e-12)
        np.testing.assert_allclose(many.acc_map_m_s2[k], one.acc_map_m_s2, atol=1e-12)
    np.testing.assert_array_equal(many.yaw_rad, 1.0)
    np.testing.assert_array_equal(many.yaw_rate_rad_s, 0.0)


def test_deforming_shape_feed_forward_equals_finite_differences():
    shape = load_shape("paper-4")
    tr = LeaderTrajectory(
        0.0, (0.0, 0.0, 1.0), 0.3, (LeaderSegment(1.0, 1.0, 0.0, 0.0), LeaderSegment(4.0, 0.9, 0.0, 0.5))
    )
    path = LeaderPath()
    path.append_trajectory(tr, 5.0)

    def lam(t):  # compress to 0.6 and back, smoothly
        return 0.8 + 0.2 * math.cos(t)

    def at(t):
        st = tr.state_at(t)
        sh = shape.scaled_lateral(lam(t))
        qd = -0.2 * math.sin(t) * shape.q_m
        qdd = -0.2 * math.cos(t) * shape.q_m
        return follower_desired_states(
            sh,
            path,
            st.v_h_m_s,
            leader_arc_m=st.arc_length_m,
            leader_z_m=st.pos_map_m[2],
            lateral_rate_m_s=qd,
            lateral_acc_m_s2=qdd,
        )

    h = 1e-4
    for t in (2.5, 3.1, 4.2):  # the followers are on the arc
        f0, fm, fp = at(t), at(t - h), at(t + h)
        np.testing.assert_allclose(f0.vel_map_m_s, (fp.pos_map_m - fm.pos_map_m) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(
            f0.acc_map_m_s2, (fp.pos_map_m - 2 * f0.pos_map_m + fm.pos_map_m) / h**2, atol=2e-5
        )
