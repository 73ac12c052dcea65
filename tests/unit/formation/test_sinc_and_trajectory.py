"""Unnormalised sinc and the leader's exact-arc kinematic model against closed forms."""

import math

import numpy as np
import pytest

from swarmpilot.formation import FormationError, LeaderSegment, LeaderTrajectory, sinc_unnormalised


def test_sinc_is_exactly_one_at_zero():
    assert sinc_unnormalised(0.0) == 1.0
    assert sinc_unnormalised(np.zeros(3)).tolist() == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("x", [1e-12, -1e-12, 1e-6, -1e-6, 9.9e-5, 1.01e-4, 0.3, 2.0, -3.0])
def test_sinc_matches_sin_over_x_near_and_away_from_zero(x):
    # reference: series to x^8 (exact to double precision for |x| <= 1e-3) or sin(x)/x
    ref = 1 - x**2 / 6 + x**4 / 120 - x**6 / 5040 if abs(x) < 1e-3 else math.sin(x) / x
    assert sinc_unnormalised(x) == pytest.approx(ref, rel=1e-15, abs=1e-16)
    assert sinc_unnormalised(np.array([x]))[0] == pytest.approx(ref, rel=1e-15, abs=1e-16)


def test_sinc_is_not_numpys_normalised_sinc():
    assert sinc_unnormalised(math.pi) == pytest.approx(0.0, abs=1e-15)
    assert np.sinc(1.0) == pytest.approx(0.0, abs=1e-15)
    assert sinc_unnormalised(1.0) == pytest.approx(math.sin(1.0))


def test_straight_line_with_climb():
    tr = LeaderTrajectory(2.0, (1.0, 2.0, 0.5), 0.3, (LeaderSegment(5.0, 0.8, 0.1, 0.0),))
    st = tr.state_at(4.5)
    np.testing.assert_allclose(
        st.pos_map_m, [1 + 2.0 * math.cos(0.3), 2 + 2.0 * math.sin(0.3), 0.75], atol=1e-12
    )
    assert st.heading_rad == pytest.approx(0.3)
    assert (st.v_h_m_s, st.v_v_m_s, st.omega_rad_s) == (0.8, 0.1, 0.0)
    assert st.arc_length_m == pytest.approx(2.0)
    assert tr.end_time_s == 7.0


@pytest.mark.parametrize("omega", [0.5, -0.5, 1e-13])
def test_arc_matches_closed_form_circle(omega):
    v, phi0, p0 = 1.2, -0.7, np.array([3.0, -1.0, 2.0])
    tr = LeaderTrajectory(0.0, tuple(p0), phi0, (LeaderSegment(10.0, v, 0.0, omega),))
    t = np.linspace(0.0, 10.0, 41)
    st = tr.sample(t)
    phi = phi0 + omega * t
    if abs(omega) > 1e-9:
        r = v / omega  # signed radius, centre to the left for omega > 0
        c = p0[:2] + r * np.array([-math.sin(phi0), math.cos(phi0)])
        xy = c + r * np.stack([np.sin(phi), -np.cos(phi)], axis=1)
    else:
        xy = p0[:2] + np.outer(v * t, [math.cos(phi0), math.sin(phi0)])
    np.testing.assert_allclose(st.pos_map_m[:, :2], xy, atol=1e-11)
    np.testing.assert_allclose(np.cos(st.heading_rad), np.cos(phi), atol=1e-12)
    np.testing.assert_allclose(np.sin(st.heading_rad), np.sin(phi), atol=1e-12)
    np.testing.assert_allclose(st.arc_length_m, v * t, atol=1e-12)


def _multi():
    segs = (
        LeaderSegment(2.0, 1.0, 0.0, 0.0),
        LeaderSegment(1.5, 0.8, 0.2, 0.6),
        LeaderSegment(0.0, 0.8, 0.0, 0.0),
        LeaderSegment(2.0, 0.5, -0.1, -0.4),
        LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=math.pi / 2),
        LeaderSegment(1.0, 0.7, 0.0, 0.0),
    )
    return LeaderTrajectory(10.0, (0.0, 0.0, 1.0), 0.2, segs, migration_radius_m=0.8)


def test_vectorised_sample_equals_scalar_state_at_including_before_and_after():
    tr = _multi()
    t = np.concatenate(
        [[5.0, 10.0], np.linspace(10.0, tr.end_time_s, 37), tr.knot_times_s, [tr.end_time_s + 3]]
    )
    st = tr.sample(t)
    for i, ti in enumerate(t):
        one = tr.state_at(ti)
        np.testing.assert_allclose(st.pos_map_m[i], one.pos_map_m, atol=1e-12)
        assert st.heading_rad[i] == pytest.approx(one.heading_rad, abs=1e-12)
        for k in ("v_h_m_s", "v_v_m_s", "omega_rad_s", "arc_length_m"):
            assert getattr(st, k)[i] == pytest.approx(getattr(one, k), abs=1e-12)


def test_knots_are_continuous_and_hold_after_end_and_before_start():
    tr = _multi()
    for j, t in enumerate(tr.knot_times_s[1:-1], start=1):
        before = tr.state_at(t - 1e-9)
        assert np.linalg.norm(before.pos_map_m - tr.knots[j]) < 2e-9
    end = tr.state_at(tr.end_time_s + 5.0)
    np.testing.assert_allclose(end.pos_map_m, tr.knots[-1])
    assert (end.v_h_m_s, end.v_v_m_s, end.omega_rad_s) == (0.0, 0.0, 0.0)
    start = tr.state_at(0.0)
    np.testing.assert_allclose(start.pos_map_m, [0.0, 0.0, 1.0])
    assert start.heading_rad == pytest.approx(0.2) and start.v_h_m_s == 0.0


def test_turn_pivots_about_the_point_migration_radius_behind_and_is_listed():
    tr = _multi()
    ((t_m, alpha),) = tr.migrations
    assert t_m == pytest.approx(10.0 + 2 + 1.5 + 0 + 2) and alpha == pytest.approx(math.pi / 2)
    j = int(np.flatnonzero(tr.knot_times_s[:-1] == t_m)[-1])
    phi = tr.knot_headings_rad[j]
    pivot_before = tr.knots[j][:2] - 0.8 * np.array([math.cos(phi), math.sin(phi)])
    after = tr.state_at(t_m)
    pivot_after = after.pos_map_m[:2] - 0.8 * np.array(
        [math.cos(after.heading_rad), math.sin(after.heading_rad)]
    )
    np.testing.assert_allclose(pivot_after, pivot_before, atol=1e-12)
    assert math.cos(after.heading_rad - phi) == pytest.approx(0.0, abs=1e-12)


def test_turn_without_migration_radius_rotates_in_place():
    tr = LeaderTrajectory(0.0, (1.0, 1.0, 1.0), 0.0, (LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=-1.0),))
    st = tr.state_at(0.5)
    np.testing.assert_allclose(st.pos_map_m, [1, 1, 1])
    assert st.heading_rad == pytest.approx(-1.0)


def test_alpha_turn_is_allowed_only_when_stopped():
    with pytest.raises(FormationError, match="needs v_h_m_s == 0"):
        LeaderSegment(1.0, 0.5, 0.0, 0.0, alpha_rad=0.3)
    LeaderSegment(1.0, 0.0, 0.0, 0.0, alpha_rad=0.3)
    LeaderSegment(1.0, 1e-12, 0.0, 0.0, alpha_rad=0.3)  # solver noise counts as stopped


@pytest.mark.parametrize(
    "args, match",
    [
        ((-1.0, 1.0, 0.0, 0.0), "duration_s"),
        ((1.0, -0.5, 0.0, 0.0), "v_h_m_s"),
        ((1.0, math.nan, 0.0, 0.0), "finite"),
    ],
)
def test_bad_segments_are_rejected(args, match):
    with pytest.raises(FormationError, match=match):
        LeaderSegment(*args)


def test_bad_trajectory_start_is_rejected():
    with pytest.raises(FormationError, match="start_pos_map_m"):
        LeaderTrajectory(0.0, (0.0, 1.0), 0.0, ())
    with pytest.raises(FormationError, match="migration_radius_m"):
        LeaderTrajectory(0.0, (0.0, 1.0, 1.0), 0.0, (), migration_radius_m=-1.0)
    empty = LeaderTrajectory(0.0, (0.0, 1.0, 1.0), 0.0, ())
    assert empty.end_time_s == 0.0 and empty.sample([1.0, 2.0]).pos_map_m.shape == (2, 3)


def test_brake_to_rest_keeps_the_path_and_its_end_point_and_stops_within_the_acceleration_limit():
    from swarmpilot.formation import brake_to_rest

    segs = (LeaderSegment(2.0, 0.5, 0.0, 0.0), LeaderSegment(0.6, 0.5, 0.05, 0.4),
            LeaderSegment(0.4, 0.5, 0.0, -0.3))
    a, step = 0.25, 0.25
    braked = brake_to_rest(segs, a, step)
    old = LeaderTrajectory(1.0, (0.0, 0.0, 1.0), 0.3, segs)
    new = LeaderTrajectory(1.0, (0.0, 0.0, 1.0), 0.3, braked)
    end_old, end_new = old.state_at(old.end_time_s), new.state_at(new.end_time_s)
    np.testing.assert_allclose(end_new.pos_map_m, end_old.pos_map_m, atol=1e-9)
    assert end_new.heading_rad == pytest.approx(end_old.heading_rad, abs=1e-9)
    assert new.end_time_s - old.end_time_s == pytest.approx(0.5 / (2 * a), abs=1e-9)  # v / 2a later
    # the same path: positions at equal arc length agree (sampled through the braking stretch)
    s = np.linspace(0.0, 0.999 * (0.5 * 3.0), 200)
    t_old = np.interp(s, old.sample(np.linspace(1.0, 4.0, 3001)).arc_length_m, np.linspace(1.0, 4.0, 3001))
    t_new = np.interp(s, new.sample(np.linspace(1.0, 5.0, 4001)).arc_length_m, np.linspace(1.0, 5.0, 4001))
    np.testing.assert_allclose(new.sample(t_new).pos_map_m, old.sample(t_old).pos_map_m, atol=2e-3)
    speeds = [0.5] + [sg.v_h_m_s for sg in braked] + [0.0]
    assert max(abs(b - c) for b, c in zip(speeds, speeds[1:])) <= a * step + 1e-9
    assert braked[-1].v_h_m_s <= a * step / 2 + 1e-9


def test_brake_to_rest_leaves_a_slow_end_or_a_turn_alone():
    from swarmpilot.formation import brake_to_rest

    slow = (LeaderSegment(2.0, 0.5, 0.0, 0.0), LeaderSegment(1.0, 0.05, 0.0, 0.0))
    assert brake_to_rest(slow, 0.25, 0.25) == slow
    turn = (LeaderSegment(0.2, 0.5, 0.0, 0.0), LeaderSegment(0.5, 0.0, 0.0, 0.0, 1.0),
            LeaderSegment(0.5, 0.5, 0.0, 0.0))  # the turn lies within the 0.5 m braking distance
    assert brake_to_rest(turn, 0.25, 0.25) == turn
