"""Covariance consistency on simulated sensor data: NIS per measurement kind and position NEES."""

import numpy as np
import pytest

from swarmpilot.estimation.synthetic import run_formation


def _nis(result, kind):
    vals = [v for s in result.stats for v in s.nis.get(kind, [])]
    return float(np.mean(vals)), len(vals)


@pytest.fixture(scope="module")
def flow_only():
    return run_formation("corridor", 10.0, seed=2, neighbours=False, global_fix=True, n_vehicles=2,
                         nis_log=10**5)


@pytest.fixture(scope="module")
def with_neighbours():
    return run_formation("hover", 6.0, seed=3, neighbours=True, n_vehicles=3, nis_log=10**5)


def test_innovations_of_flow_and_range_match_their_degrees_of_freedom(flow_only):
    nis_flow, n_flow = _nis(flow_only, "flow")
    nis_range, n_range = _nis(flow_only, "range")
    nis_fix, n_fix = _nis(flow_only, "fix")
    assert n_flow > 250 and n_range > 350 and n_fix >= 16
    assert 1.3 <= nis_flow <= 2.8  # 2 dof
    assert 0.5 <= nis_range <= 1.5  # 1 dof
    assert 1.5 <= nis_fix <= 5.0  # 3 dof, few samples


def test_position_nees_is_close_to_three_without_neighbours(flow_only):
    assert 1.5 <= flow_only.nees(t_from_s=1.0) <= 5.0


def test_covariance_intersection_keeps_the_filter_conservative_not_overconfident(with_neighbours):
    nees = with_neighbours.nees(t_from_s=1.0)
    assert 0.3 <= nees <= 3.5  # CI may be pessimistic (< 3), never badly overconfident
    nis_nb, n = _nis(with_neighbours, "neighbour")
    assert n > 400 and nis_nb <= 3.5
    assert with_neighbours.relative_rms_m() <= 0.10
