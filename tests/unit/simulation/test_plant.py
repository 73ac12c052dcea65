"""Follower plant: tracks with feed-forward, respects its limits, is deterministic per seed."""

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.simulation.plant import FollowerPlant, PlantParams


def _track_ramp(params, seed=0, speed=1.0, t_end=6.0, dt=0.05):
    plant = FollowerPlant(np.zeros((1, 3)), np.zeros(1), params, seed=seed)
    plant.vel_map_m_s[:] = (speed, 0, 0)
    errs = []
    for k in range(int(t_end / dt)):
        t = k * dt
        pd = np.array([[speed * t, 0.0, 0.0]])
        plant.step(dt, pd, np.array([[speed, 0, 0]]), np.zeros((1, 3)), np.zeros(1))
        errs.append(np.linalg.norm(plant.pos_map_m - pd - [speed * dt, 0, 0]))
    return plant, np.array(errs)


def test_noise_free_plant_tracks_a_constant_velocity_setpoint_exactly():
    _, errs = _track_ramp(PlantParams(accel_noise_m_s2=0.0))
    assert errs.max() < 1e-9


def test_step_response_settles_without_large_overshoot():
    plant = FollowerPlant(np.zeros((1, 3)), np.zeros(1), PlantParams(accel_noise_m_s2=0.0))
    xs = []
    for _ in range(200):
        plant.step(0.05, np.array([[1.0, 0, 0]]), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1))
        xs.append(plant.pos_map_m[0, 0])
    assert abs(xs[-1] - 1.0) < 1e-3 and max(xs) < 1.05


def test_speed_and_acceleration_limits_hold_for_a_far_setpoint():
    params = PlantParams(accel_noise_m_s2=0.0, v_h_max_m_s=1.5, a_h_max_m_s2=2.0)
    plant = FollowerPlant(np.zeros((2, 3)), np.zeros(2), params)
    v_prev = plant.vel_map_m_s.copy()
    for _ in range(100):
        plant.step(0.05, np.array([[50.0, 50.0, 0], [-50, 0, 0]]), np.zeros((2, 3)), np.zeros((2, 3)),
                   np.zeros(2))
        v = plant.vel_map_m_s
        assert np.all(np.linalg.norm(v[:, :2], axis=1) <= 1.5 + 1e-9)
        assert np.all(np.linalg.norm((v - v_prev)[:, :2], axis=1) / 0.05 <= 2.0 + 1e-6)
        v_prev = v.copy()


def test_noise_is_deterministic_per_seed_and_differs_between_seeds():
    a, ea = _track_ramp(PlantParams(accel_noise_m_s2=0.2), seed=3)
    b, eb = _track_ramp(PlantParams(accel_noise_m_s2=0.2), seed=3)
    c, ec = _track_ramp(PlantParams(accel_noise_m_s2=0.2), seed=4)
    np.testing.assert_array_equal(ea, eb)
    assert not np.allclose(ea, ec)
    assert 0.0 < ea.max() < 0.1


def test_yaw_turns_the_short_way_at_a_limited_rate():
    plant = FollowerPlant(np.zeros((1, 3)), np.array([3.0]), PlantParams(yaw_rate_max_rad_s=1.0))
    plant.step(0.1, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.array([-3.0]))
    assert plant.yaw_rad[0] == pytest.approx(3.1)  # through +pi, not back across 0


def test_negative_gain_is_refused():
    with pytest.raises(InputError, match="kp_1_s2"):
        PlantParams(kp_1_s2=-1.0)
