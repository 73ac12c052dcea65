"""FormationShape validation, straight slots and the limits of a shape."""

import math
import pathlib

import numpy as np
import pytest
import yaml

from swarmpilot.errors import InputError
from swarmpilot.formation import (
    FollowerSlot,
    FormationError,
    FormationShape,
    check_singularity,
    follower_speed_factors,
    r_min_m,
    straight_slots_map_m,
)

CONFIG = pathlib.Path(__file__).resolve().parents[3] / "config" / "formations"


def load_shape(name: str) -> FormationShape:
    data = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    return FormationShape(
        data["name"],
        data["vehicle_radius_m"],
        tuple(FollowerSlot(f["id"], f["p_m"], f["q_m"], f["h_m"]) for f in data["followers"]),
    )


def test_paper_shapes_load_and_expose_arrays():
    s4 = load_shape("paper-4")
    assert s4.n == 4 and s4.ids == (1, 2, 3, 4)
    np.testing.assert_array_equal(s4.p_m, [0.5, 0.5, 0.9, 0.9])
    np.testing.assert_array_equal(s4.q_m, [0.4, -0.4, 0.4, -0.4])
    np.testing.assert_array_equal(s4.h_m, [0.0, 0.0, 0.2, 0.2])
    assert s4.min_separation_m == pytest.approx(0.3)
    s10 = load_shape("paper-10")
    assert s10.n == 10 and s10.ids == tuple(range(1, 11))


def test_r_min_is_one_metre_for_paper_4_shape():
    assert r_min_m(load_shape("paper-4"), 1.4) == pytest.approx(1.0, abs=1e-12)
    assert r_min_m(load_shape("paper-4")) == pytest.approx(1.0, abs=1e-12)


def test_r_min_rejects_rho_max_not_above_one():
    with pytest.raises(FormationError, match="rho_max"):
        r_min_m(load_shape("paper-4"), 1.0)


def test_formation_error_is_an_input_error():
    assert issubclass(FormationError, InputError) and issubclass(FormationError, ValueError)


def test_duplicate_id_is_rejected_naming_the_id():
    with pytest.raises(FormationError, match="duplicate follower id 7"):
        FormationShape.from_slots("x", 0.15, [(7, 0.5, 0.4, 0.0), (7, 0.5, -0.4, 0.0)])


@pytest.mark.parametrize("p", [0.0, -0.3])
def test_non_positive_p_is_rejected(p):
    with pytest.raises(FormationError, match="follower 3: p_m must be > 0"):
        FormationShape.from_slots("x", 0.15, [(1, 0.5, 0.4, 0.0), (3, p, -0.4, 0.0)])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_rejected(bad):
    with pytest.raises(FormationError, match="finite"):
        FollowerSlot(1, 0.5, bad, 0.0)
    with pytest.raises(FormationError, match="vehicle_radius_m"):
        FormationShape.from_slots("x", bad, [(1, 0.5, 0.4, 0.0)])


def test_empty_and_non_positive_radius_are_rejected():
    with pytest.raises(FormationError, match="at least one follower"):
        FormationShape("x", 0.15, ())
    with pytest.raises(FormationError, match="vehicle_radius_m must be > 0"):
        FormationShape.from_slots("x", 0.0, [(1, 0.5, 0.4, 0.0)])


def test_separation_violation_names_both_ids_and_distance():
    with pytest.raises(FormationError, match=r"followers 2 and 5 are 0\.200 m apart.*0\.300 m"):
        FormationShape.from_slots("x", 0.15, [(1, 0.5, 0.8, 0.0), (2, 0.5, 0.0, 0.0), (5, 0.5, 0.0, 0.2)])


def test_separation_uses_explicit_minimum_when_given():
    FormationShape.from_slots("x", 0.15, [(1, 0.5, 0.0, 0.0), (2, 0.5, 0.25, 0.0)], min_separation_m=0.2)
    with pytest.raises(FormationError, match="minimum separation 0.400"):
        FormationShape.from_slots("x", 0.15, [(1, 0.5, 0.0, 0.0), (2, 0.5, 0.35, 0.0)], min_separation_m=0.4)


def test_scaled_lateral_scales_q_and_revalidates_separation():
    s4 = load_shape("paper-4")
    half = s4.scaled_lateral(0.5)
    np.testing.assert_allclose(half.q_m, [0.2, -0.2, 0.2, -0.2])
    np.testing.assert_array_equal(half.p_m, s4.p_m)
    with pytest.raises(FormationError, match="minimum separation"):
        s4.scaled_lateral(0.3)  # 1 and 2 would be 0.24 m apart


def test_straight_slots_follow_the_leader_frame():
    s4 = load_shape("paper-4")
    leader = np.array([3.0, -1.0, 1.5])
    # heading +y: behind is -y, left is -x
    slots = straight_slots_map_m(s4, leader, math.pi / 2)
    expected = leader + np.stack([-s4.q_m, -s4.p_m, s4.h_m], axis=1)
    np.testing.assert_allclose(slots, expected, atol=1e-12)
    slots0 = straight_slots_map_m(s4, leader, 0.0)
    np.testing.assert_allclose(slots0, leader + s4.slots_leader_frame_m(), atol=1e-12)


def test_speed_factors_and_singularity():
    s4 = load_shape("paper-4")
    np.testing.assert_allclose(follower_speed_factors(s4, 1.0), [0.6, 1.4, 0.6, 1.4])
    assert follower_speed_factors(s4, np.array([0.0, 1.0, -1.0])).shape == (3, 4)
    assert check_singularity(s4, 2.0)
    assert not check_singularity(s4, 2.5)  # 1 - 0.4 * 2.5 = 0
    assert not check_singularity(s4, np.array([0.0, -3.0]))


def test_envelope_of_paper_4_shape_is_its_circumscribed_sphere():
    centre, radius = load_shape("paper-4").envelope()
    np.testing.assert_allclose(centre, [-0.7, 0.0, 0.1], atol=1e-12)
    assert radius == pytest.approx(math.sqrt(0.2**2 + 0.4**2 + 0.1**2), abs=1e-12)


def test_spread_apart_separates_stacked_points_along_the_heading_and_keeps_spaced_ones():
    import math

    import numpy as np

    from swarmpilot.formation import spread_apart_xy

    pts = np.array([[1.0, 1.0], [1.0, 1.0], [3.0, 1.0]])  # a stacked pair and one far away
    out = spread_apart_xy(pts, 0.4, math.pi / 2)
    assert out[0] == pytest.approx([1.0, 1.2]) and out[1] == pytest.approx([1.0, 0.8])  # along +y
    assert out[2] == pytest.approx([3.0, 1.0])
    grid = np.array([[x, y] for x in (1.0, 1.25, 1.5) for y in (0.7, 1.1, 1.5)] * 2)[:10]
    out = spread_apart_xy(grid, 0.4)
    d = np.linalg.norm(out[:, None] - out[None], axis=-1) + np.eye(len(out)) * 9
    assert d.min() >= 0.4 - 1e-6
    assert np.array_equal(out, spread_apart_xy(grid, 0.4))  # deterministic


def test_spread_apart_never_moves_a_point_nearer_a_wall_and_its_partner_takes_the_whole_deficit():
    import numpy as np

    from swarmpilot.formation import spread_apart_xy

    wall_x_m = 1.35  # a wall face at x = 1.35: point 1 stands 0.25 m from it

    def clearance(xy):
        return wall_x_m - float(xy[0])

    pts = np.array([[0.7, 0.0], [1.1, 0.0]])  # 0.4 m apart along x, the wall beyond point 1
    free = spread_apart_xy(pts, 0.6)
    assert free[1] == pytest.approx([1.2, 0.0])  # without the wall: half the deficit, towards it
    out = spread_apart_xy(pts, 0.6, clearance_fn=clearance, min_clearance_m=0.4)
    assert out[1] == pytest.approx([1.1, 0.0])  # not one millimetre nearer the wall
    assert out[0] == pytest.approx([0.5, 0.0])  # the other point moved the full 0.2 m
    both = spread_apart_xy(pts, 0.6, clearance_fn=lambda xy: min(clearance(xy), float(xy[0]) - 0.6),
                           min_clearance_m=0.4)
    np.testing.assert_allclose(both, pts)  # both hemmed in: the pair stays as it was


def test_spread_apart_takes_one_spacing_per_pair_and_refuses_a_matrix_of_the_wrong_size():
    from swarmpilot.formation import FormationError, spread_apart_xy

    pts = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, 0.5]])
    spacing = np.array([[0.0, 0.6, 0.4], [0.6, 0.0, 0.4], [0.4, 0.4, 0.0]])
    out = spread_apart_xy(pts, spacing)
    d = np.linalg.norm(out[:, None] - out[None, :], axis=-1)
    assert d[0, 1] == pytest.approx(0.6, abs=1e-6)  # the pair that asked for 0.6
    assert d[0, 2] >= 0.4 - 1e-9 and d[1, 2] >= 0.4 - 1e-9
    with pytest.raises(FormationError, match="spacing_m"):
        spread_apart_xy(pts, np.ones((2, 2)))
