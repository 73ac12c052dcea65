"""Per-vehicle Kalman filter: measurement models against synthetic truth, gating, bad inputs, delays, CI."""

import math

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.estimation.filter import FilterParams, VehicleFilter, ci_weight
from swarmpilot.estimation.synthetic import attitude_from_acc, quat_from_rot
from swarmpilot.estimation.types import (
    FlowSample,
    GlobalFix,
    ImuSample,
    NeighbourEstimate,
    NeighbourObservation,
    RangeSample,
)

G = 9.80665


def _tilted_rot(roll_deg=8.0, pitch_deg=-5.0, yaw_deg=30.0):
    cr, sr = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    cp, sp = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    cy, sy = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _filter_at(pos, vel, rot, t=0.0, params=None, pos_sigma=0.05, vel_sigma=0.05):
    """A filter whose last IMU sample holds `rot` and reads the specific force of unaccelerated flight."""
    f = VehicleFilter(params)
    f.initialize(t, pos, pos_sigma, vel, vel_sigma)
    f.add(ImuSample(t + 1e-3, tuple(rot.T @ np.array([0, 0, G])), quat_from_rot(rot)))
    return f


def _flow_flu(v_map, rot, d, T=1 / 15, omega_flu=(0.2, -0.1, 0.05)):
    v_b = rot.T @ np.asarray(v_map)
    w = np.asarray(omega_flu)
    flow = ((w[0] + v_b[1] / d) * T, (w[1] - v_b[0] / d) * T)
    return flow, (w[0] * T, w[1] * T)


def test_imu_prediction_integrates_acceleration_rotated_by_attitude():
    rot = _tilted_rot()
    a_map = np.array([0.4, -0.2, 0.1])
    f = VehicleFilter()
    f.initialize(0.0, [0, 0, 1], 0.05, [0.3, 0, 0], 0.05)
    spec = rot.T @ (a_map + [0, 0, G])
    for k in range(1, 101):
        f.add(ImuSample(k * 0.01, tuple(spec), quat_from_rot(rot)))
    e = f.estimate()
    t = 1.0 - 0.01  # the first sample starts the zero-order hold
    assert np.allclose(e.vel_map_m_s, np.array([0.3, 0, 0]) + a_map * t, atol=1e-9)
    assert np.allclose(e.pos_map_m, np.array([0.3 * 1.0, 0, 1]) + 0.5 * a_map * t**2, atol=1e-3)


def test_flow_gives_the_true_velocity_when_tilted_and_rotating():
    rot = _tilted_rot()
    v_true = np.array([0.7, -0.4, 0.1])
    h = 1.3
    d = h / rot[2, 2]
    f = _filter_at([0, 0, h], [0, 0, 0], rot, vel_sigma=2.0)
    for k in range(8):
        flow, gyro = _flow_flu(v_true, rot, d)
        f.add(FlowSample(0.1 + k / 15, 1 / 15, flow, gyro, d, 200))
    vb = rot.T @ (np.asarray(f.estimate().vel_map_m_s) - v_true)
    assert np.abs(vb[:2]).max() < 0.03  # horizontal body velocity observed; vertical from the prior


def test_flow_from_frd_matches_the_simulator_convention():
    # sitl/sensors.py: flow_x = w_x - v_y / d, flow_y = w_y + v_x / d in body FRD
    rot = _tilted_rot(5, 4, -60)
    v_true = np.array([-0.5, 0.6, 0.0])
    h = 0.9
    d = h / rot[2, 2]
    v_flu = rot.T @ v_true
    v_frd = v_flu * [1, -1, -1]
    w_frd = np.array([0.1, 0.3, -0.2])
    T = 0.07
    f = _filter_at([0, 0, h], [0, 0, 0], rot, vel_sigma=2.0)
    for k in range(8):
        flow_frd = ((w_frd[0] - v_frd[1] / d) * T, (w_frd[1] + v_frd[0] / d) * T)
        s = FlowSample.from_frd(0.1 + k * T, T, flow_frd, w_frd * T, d, 255)
        assert f.add(s)
    vb = rot.T @ (np.asarray(f.estimate().vel_map_m_s) - v_true)
    assert np.abs(vb[:2]).max() < 0.03


def test_flow_without_distance_uses_own_height_and_tilt():
    rot = _tilted_rot(10, 0, 0)
    v_true = np.array([0.5, 0.0, 0.0])
    h = 2.0
    f = _filter_at([0, 0, h], [0, 0, 0], rot, vel_sigma=2.0, pos_sigma=0.01)
    for k in range(8):
        flow, gyro = _flow_flu(v_true, rot, h / rot[2, 2])
        f.add(FlowSample(0.1 + k / 15, 1 / 15, flow, gyro, math.nan, 200))
    assert abs(f.estimate().vel_map_m_s[0] - 0.5) < 0.03


def test_rangefinder_gives_height_from_slant_distance_and_tilt():
    rot = _tilted_rot(15, 10, 0)
    f = _filter_at([0, 0, 1.0], [0, 0, 0], rot, pos_sigma=0.3)
    h = 1.4
    for k in range(10):
        assert f.add(RangeSample(0.1 + 0.05 * k, h / rot[2, 2], 0.05, 8.0))
    assert abs(f.estimate().pos_map_m[2] - h) < 0.01


def test_global_fix_pulls_the_position_and_an_outlier_fix_is_gated():
    f = _filter_at([0, 0, 1], [0, 0, 0], np.eye(3), pos_sigma=0.5)
    assert f.add(GlobalFix(0.1, (0.3, -0.2, 1.0), 0.05))
    assert np.allclose(f.estimate().pos_map_m, [0.3, -0.2, 1.0], atol=0.01)
    before = f.estimate().pos_map_m
    assert not f.add(GlobalFix(0.2, (5.0, 0.0, 1.0), 0.05))
    assert f.stats.rejected[("fix", "gate")] == 1
    assert np.allclose(f.estimate().pos_map_m, before, atol=1e-3)  # only the 0.1 s prediction moved it


def test_flow_outlier_is_gated_by_mahalanobis_distance():
    rot = np.eye(3)
    f = _filter_at([0, 0, 1], [0, 0, 0], rot, vel_sigma=0.05)
    flow, gyro = _flow_flu([3.0, 0, 0], rot, 1.0)
    assert not f.add(FlowSample(0.1, 1 / 15, flow, gyro, 1.0, 200))
    assert f.stats.rejected[("flow", "gate")] == 1


@pytest.mark.parametrize("sample, reason", [
    (FlowSample(0.2, 1 / 15, (math.nan, 0.0), (0.0, 0.0), 1.0, 200), "nan"),
    (FlowSample(0.2, 1 / 15, (0.0, 0.0), (0.0, 0.0), 0.0, 200), "zero_distance"),
    (FlowSample(0.2, 1 / 15, (0.0, 0.0), (0.0, 0.0), 1.0, 0), "quality_zero"),
    (FlowSample(0.2, 1 / 15, (0.0, 0.0), (0.0, 0.0), 1.0, 20), "low_quality"),
    (FlowSample(0.2, 0.0, (0.0, 0.0), (0.0, 0.0), 1.0, 200), "integration_time"),
    (RangeSample(0.2, math.nan), "nan"),
    (RangeSample(0.2, 0.0), "zero_distance"),
    (RangeSample(0.2, 12.0, 0.05, 8.0), "out_of_range"),
    (GlobalFix(0.2, (math.nan, 0, 0), 0.05), "nan"),
    (ImuSample(0.2, (math.nan, 0, G), (1, 0, 0, 0)), "nan"),
    (ImuSample(math.nan, (0, 0, G), (1, 0, 0, 0)), "nan"),
])
def test_bad_inputs_are_rejected_counted_and_never_propagated(sample, reason):
    f = _filter_at([0, 0, 1], [0.2, 0, 0], np.eye(3))
    x0, p0 = f.x.copy(), f.P.copy()
    assert not f.add(sample)
    kind = {FlowSample: "flow", RangeSample: "range", GlobalFix: "fix", ImuSample: "imu"}[type(sample)]
    assert f.stats.rejected[(kind, reason)] == 1
    assert np.isfinite(f.x).all() and np.isfinite(f.P).all()
    if f.t_s == 1e-3:  # nothing moved the clock: state untouched
        assert np.array_equal(f.x, x0) and np.array_equal(f.P, p0)


def test_out_of_order_too_old_and_unknown_inputs_are_rejected_and_counted():
    f = _filter_at([0, 0, 1], [0, 0, 0], np.eye(3))
    imu = ImuSample(0.5, (0, 0, G), (1, 0, 0, 0))
    assert f.add(imu)
    assert not f.add(ImuSample(0.4, (0, 0, G), (1, 0, 0, 0)))
    assert f.stats.rejected[("imu", "out_of_order")] == 1
    assert f.add(RangeSample(0.45, 1.0))  # delayed but newer than the last range sample: replayed
    assert not f.add(RangeSample(0.44, 1.0))
    assert f.stats.rejected[("range", "out_of_order")] == 1
    for k in range(1, 80):
        f.add(ImuSample(0.5 + 0.01 * k, (0, 0, G), (1, 0, 0, 0)))
    assert not f.add(GlobalFix(0.1, (0, 0, 1), 0.05))
    assert f.stats.rejected[("fix", "too_old")] == 1
    assert not f.add("not a sample")
    assert f.stats.rejected[("unknown", "type")] == 1
    assert not VehicleFilter().add(imu)  # before initialize()


def _feed(f, events):
    for e in events:
        f.add(e)
    return f


def test_delayed_measurement_gives_the_same_result_as_on_time():
    rng = np.random.default_rng(3)
    rot = _tilted_rot(3, -2, 45)
    imus = [ImuSample(0.01 * k, tuple(rot.T @ [0.05, 0, G] + rng.normal(size=3) * 0.02), quat_from_rot(rot))
            for k in range(1, 60)]
    meas = [RangeSample(0.205, 1.02 / rot[2, 2]), GlobalFix(0.305, (0.02, -0.01, 1.0), 0.05)]
    flow, gyro = _flow_flu([0.1, 0, 0], rot, 1.0 / rot[2, 2])
    meas.append(FlowSample(0.4, 1 / 15, flow, gyro, 1.0 / rot[2, 2], 200))
    on_time = sorted(imus + meas, key=lambda s: s.t_s if not isinstance(s, FlowSample) else s.t_s - 1 / 30)
    late = list(imus)  # each measurement arrives 0.12 s after its time
    for m in meas:
        late.insert(next(i for i, s in enumerate(late) if s.t_s > m.t_s + 0.12), m)
    a = VehicleFilter()
    b = VehicleFilter()
    for f in (a, b):
        f.initialize(0.0, [0, 0, 1], 0.1, [0, 0, 0], 0.1)
    _feed(a, on_time)
    _feed(b, late)
    assert b.stats.replays == 3
    assert np.allclose(a.x, b.x, atol=1e-9) and np.allclose(a.P, b.P, atol=1e-12)
    assert sum(b.stats.accepted.values()) == sum(a.stats.accepted.values())


def _neighbour(id_, pos, cov, t=0.0):
    return NeighbourEstimate(id_, t, tuple(pos), (0, 0, 0), np.asarray(cov))


def test_neighbour_observation_corrects_own_position_from_broadcast():
    f = _filter_at([0.2, 0.0, 1.0], [0, 0, 0], np.eye(3), pos_sigma=0.2)
    nb = _neighbour(7, [1.5, 0.5, 1.0], np.eye(3) * 0.01**2, t=0.01)
    obs = NeighbourObservation(0.01, 7, (1.5, 0.5, 0.0), np.eye(3) * 0.01**2)
    assert f.add(obs, nb)
    assert np.allclose(f.estimate().pos_map_m, [0.0, 0.0, 1.0], atol=0.02)
    assert not f.add(NeighbourObservation(0.02, 7, (1.5, 0.5, 0.0), np.eye(3) * 1e-4))  # no estimate given
    assert f.stats.rejected[("neighbour", "no_estimate")] == 1
    stale = _neighbour(7, [1.5, 0.5, 1.0], np.eye(3) * 1e-4, t=-5.0)
    assert not f.add(NeighbourObservation(0.03, 7, (1.5, 0.5, 0.0), np.eye(3) * 1e-4), stale)
    assert f.stats.rejected[("neighbour", "stale_estimate")] == 1


def test_covariance_intersection_does_not_collapse_on_repeated_information():
    f = _filter_at([0.0, 0.0, 1.0], [0, 0, 0], np.eye(3), pos_sigma=0.05)
    nb = _neighbour(2, [1.0, 0.0, 1.0], np.eye(3) * 0.03**2, t=0.01)
    r_rel = np.eye(3) * 0.01**2
    for k in range(50):  # the same neighbour estimate, fused over and over
        f.add(NeighbourObservation(0.01 + 1e-4 * k, 2, (1.0, 0.0, 0.0), r_rel), nb)
    var = np.diag(f.estimate().pos_cov_m2)
    bound = min(0.05**2, 0.03**2 + 0.01**2)
    assert (var >= 0.95 * bound).all()  # a naive Kalman update would give bound / 50
    assert np.isfinite(f.P).all() and np.linalg.eigvalsh(f.P).min() > 0


def test_ci_weight_prefers_the_tighter_estimate():
    assert ci_weight(np.eye(3) * 0.01, np.eye(3) * 1.0) > 0.9
    assert ci_weight(np.eye(3) * 1.0, np.eye(3) * 0.01) < 0.1


def test_covariance_stays_symmetric_and_positive_definite():
    rng = np.random.default_rng(0)
    f = _filter_at([0, 0, 1], [0, 0, 0], _tilted_rot())
    for k in range(1, 400):
        t = 0.02 * k
        f.add(ImuSample(t, tuple(rng.normal(size=3) * 0.1 + [0, 0, G]), quat_from_rot(_tilted_rot(2, 1, k))))
        if k % 3 == 0:
            f.add(FlowSample(t, 0.06, tuple(rng.normal(size=2) * 0.01), (0.0, 0.0), 1.0, 200))
        if k % 5 == 0:
            f.add(RangeSample(t, 1.0 + rng.normal() * 0.01))
    assert np.array_equal(f.P, f.P.T) and np.linalg.eigvalsh(f.P).min() > 0


def test_filter_params_are_validated():
    with pytest.raises(InputError, match="range_sigma_m"):
        FilterParams(range_sigma_m=-1)
    with pytest.raises(InputError, match="gate_probability"):
        FilterParams(gate_probability=1.5)
    with pytest.raises(InputError):
        VehicleFilter().initialize(0.0, [math.nan, 0, 0])


def test_attitude_from_acc_tilts_thrust_towards_the_acceleration():
    r = attitude_from_acc(np.array([1.0, 0, 0]), 0.0)
    assert r[0, 2] > 0 and abs(np.linalg.det(r) - 1) < 1e-12
