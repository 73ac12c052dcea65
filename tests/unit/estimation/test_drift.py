"""The drift filter of autopilot_fix: fixes, neighbours by covariance intersection, the lag, bad input."""

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.estimation.drift import DriftFilter, DriftParams, ci_linear_update, ci_marginal_update


def _fly(flt, rng, truth_drift, lag_s, t_end_s, rate_hz=1.0, sigma_m=0.05, vel=lambda t: np.zeros(3)):
    """Fixes of an autopilot whose estimate is truth + truth_drift(t) - lag * v(t)."""
    t = 0.0
    while t < t_end_s:
        t += 1.0 / rate_hz
        v = vel(t)
        z = truth_drift(t) - lag_s * v + rng.normal(size=3) * sigma_m
        flt.update_fix(t, z, sigma_m, v)
    return t


# the model's structure is tested with little process noise, so that it converges tightly
QUIET = DriftParams(drift_walk_m2_s=1e-6, rate_walk_m2_s3=1e-6, lag_walk_s2_s=1e-7)


def test_a_constant_drift_is_found_from_noisy_fixes():
    rng = np.random.default_rng(1)
    flt = DriftFilter(QUIET)
    d0 = np.array([0.3, -0.2, 0.05])
    _fly(flt, rng, lambda t: d0, 0.0, 30.0, rate_hz=5.0)
    assert flt.drift_m() == pytest.approx(d0, abs=0.025)


def test_with_the_default_noise_the_covariance_is_consistent_with_the_error_nees():
    """1 Hz / 5 cm fixes of a drift that walks as the model says; NEES averaged over the flight ~ 3."""
    rng = np.random.default_rng(8)
    flt = DriftFilter()
    p = flt.params
    d, r, nees = np.zeros(3), np.zeros(3), []
    for k in range(1, 400):
        r = r + rng.normal(size=3) * np.sqrt(p.rate_walk_m2_s3)
        d = d + r + rng.normal(size=3) * np.sqrt(p.drift_walk_m2_s)
        flt.update_fix(float(k), d + rng.normal(size=3) * 0.05, 0.05)
        if k > 20:
            e = flt.drift_m() - d
            nees.append(float(e @ np.linalg.solve(flt.drift_cov_m2(), e)))
    assert 2.0 < np.mean(nees) < 4.5


def test_with_a_small_vertical_walk_the_height_correction_stays_put_while_the_horizontal_one_follows():
    """A rangefinder height does not drift: fix noise must not move the z correction the way a
    walking horizontal drift moves x and y."""
    rng = np.random.default_rng(5)
    stiff, loose = DriftFilter(DriftParams(vertical_walk_scale=0.01)), DriftFilter()
    zs = {id(stiff): [], id(loose): []}
    for k in range(1, 181):  # 3 minutes of 1 Hz / 5 cm fixes; x drifts 2 cm/s, z stays at 0.1 m
        z = np.array([0.02 * k, 0.0, 0.1]) + rng.normal(size=3) * 0.05
        for flt in (stiff, loose):
            flt.update_fix(float(k), z, 0.05)
            if k > 60:
                zs[id(flt)].append(flt.drift_m()[2])
    for flt in (stiff, loose):
        assert flt.drift_m()[0] == pytest.approx(0.02 * 180, abs=0.1)  # x followed in both
    rms_stiff, rms_loose = (float(np.sqrt(np.mean((np.array(zs[id(f)]) - 0.1) ** 2))) for f in (stiff, loose))
    assert rms_stiff < 0.75 * rms_loose and rms_stiff < 0.03  # seeds 5-7: 0.021-0.024 against 0.032-0.039
    with pytest.raises(InputError, match="vertical_walk_scale"):
        DriftParams(vertical_walk_scale=-1.0)


def test_a_drift_growing_at_a_constant_rate_is_followed_with_its_rate():
    rng = np.random.default_rng(2)
    flt = DriftFilter(QUIET)
    rate = np.array([0.08, -0.03, 0.0])
    t = _fly(flt, rng, lambda t: rate * t, 0.0, 20.0, rate_hz=10.0, sigma_m=0.02)
    assert flt.rate_m_s == pytest.approx(rate, abs=0.02)
    assert flt.drift_m() == pytest.approx(rate * t, abs=0.03)


def test_the_lag_of_the_autopilot_estimate_is_learned_from_fixes_taken_at_changing_velocities():
    rng = np.random.default_rng(3)
    flt = DriftFilter(QUIET)

    def vel(t):  # a vehicle flying circles at 1 m/s: the lag's drift turns with the velocity
        return np.array([np.cos(0.7 * t), np.sin(0.7 * t), 0.0])

    t = _fly(flt, rng, lambda t: np.array([0.1, 0.0, 0.0]), 0.18, 60.0, rate_hz=2.0, vel=vel)
    assert flt.lag_s == pytest.approx(0.18, abs=0.03)
    assert flt.drift_m(vel(t)) == pytest.approx(np.array([0.1, 0.0, 0.0]) - 0.18 * vel(t), abs=0.02)


def test_a_wild_fix_is_gated_and_three_agreeing_ones_restart_the_filter_there():
    rng = np.random.default_rng(4)
    flt = DriftFilter()
    _fly(flt, rng, lambda t: np.zeros(3), 0.0, 10.0, rate_hz=5.0, sigma_m=0.02)
    assert not flt.update_fix(10.1, (3.0, 0.0, 0.0), 0.02)
    assert flt.stats.rejected[("fix", "gate")] == 1 and np.abs(flt.drift_m()).max() < 0.05
    for k in range(3):
        flt.update_fix(10.2 + 0.1 * k, (1.0, 0.0, 0.0), 0.02)
    assert flt.stats.restarts == 1 and flt.drift_m()[0] == pytest.approx(1.0, abs=1e-9)


def test_bad_input_is_rejected_and_counted_never_propagated():
    flt = DriftFilter()
    assert not flt.update_relative(0.0, (0.1, 0.0, 0.0), np.eye(3) * 0.01)  # no fix yet: no map frame
    assert flt.stats.rejected[("neighbour", "not_initialized")] == 1
    assert flt.update_fix(1.0, (0.1, 0.0, 0.0), 0.05)
    assert not flt.update_fix(1.1, (np.nan, 0.0, 0.0), 0.05)
    assert not flt.update_fix(1.2, (0.1, 0.0, 0.0), 0.05, (np.inf, 0.0, 0.0))
    assert not flt.update_relative(1.3, (0.1, 0.0, 0.0), np.zeros((3, 3)))  # singular
    assert not flt.update_fix(0.5, (0.1, 0.0, 0.0), 0.05)  # older than the filter by 0.5 s
    assert flt.stats.rejected[("fix", "nan")] == 2 and flt.stats.rejected[("neighbour", "singular")] == 1
    assert flt.stats.rejected[("fix", "out_of_order")] == 1
    assert np.isfinite(flt.x).all() and np.isfinite(flt.P).all()
    with pytest.raises(InputError, match="gate_probability"):
        DriftParams(gate_probability=1.5)


def test_neighbours_pull_a_vehicle_towards_them_without_making_it_overconfident():
    rng = np.random.default_rng(6)
    flt = DriftFilter()
    flt.update_fix(0.0, (0.2, 0.0, 0.0), 0.1)  # one coarse fix: 0.2 m off the truth (drift 0)
    sigma0 = np.sqrt(flt.drift_cov_m2()[0, 0])
    for k in range(150):  # 10 s of 15 Hz detections through a neighbour known to 3 cm
        z = rng.normal(size=3) * 0.03
        flt.update_relative(0.07 * (k + 1), z, np.eye(3) * 0.03**2)
    assert abs(flt.drift_m()[0]) < 0.05
    # covariance intersection: never more confident than the neighbour's information alone allows
    assert np.sqrt(flt.drift_cov_m2()[0, 0]) >= 0.03 * 0.9 and np.sqrt(flt.drift_cov_m2()[0, 0]) < sigma0


def test_ci_of_a_marginal_is_the_linear_form_with_a_selector():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(7, 7))
    P = A @ A.T + np.eye(7)
    x = rng.normal(size=7)
    z, R = rng.normal(size=3), np.diag([0.2, 0.3, 0.4])
    xa, Pa = ci_marginal_update(x, P, slice(0, 3), z, R)
    xb, Pb = ci_linear_update(x, P, np.eye(7)[:3], z, R)
    assert xa == pytest.approx(xb) and Pa == pytest.approx(Pb)
    assert np.linalg.eigvalsh(Pa).min() > 0
