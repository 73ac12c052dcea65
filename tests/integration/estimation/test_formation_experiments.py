"""The Done-when experiments of issue 3 on synthetic data (60 s, 4 MAVs): flow + IMU + range only drifts;
with three neighbours (covariance intersection) the relative error stays <= 0.10 m RMS, hover and corridor."""

import pytest

from swarmpilot.estimation.synthetic import run_formation

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    return {(kind, nb): run_formation(kind, 60.0, seed=0, neighbours=nb)
            for kind in ("hover", "corridor") for nb in (False, True)}


@pytest.mark.parametrize("kind", ["hover", "corridor"])
def test_flow_imu_and_range_alone_drift_and_neighbours_bound_the_relative_error(runs, kind):
    alone, together = runs[(kind, False)], runs[(kind, True)]
    assert alone.horizontal_drift_m()[-1].mean() > 0.1  # no absolute reference: it drifts
    assert together.relative_rms_m() <= 0.10
    assert together.relative_rms_m() < 0.5 * alone.relative_rms_m()
    assert 0.3 <= together.nees() <= 3.5
    assert 1.0 <= alone.nees() <= 8.0
