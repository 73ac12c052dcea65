"""Measurement-level cameras: the batched measure() and MeasurementFleet against the per-pattern reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import Simulator, SimWorld, SpawnPose
from sitl.camera_hook import WorldSnapshot
from sitl.cameras import (
    MeasurementFleet,
    MeasurementNoise,
    PatternPlacement,
    _measure_reference,
    _reference_ring_measure,
    cube_occluder,
    measure,
    vehicle_patterns,
)
from swarmpilot.config import load_world
from swarmpilot.errors import InputError
from swarmpilot.geometry.frames import quat_wxyz_from_euler, rotation_matrix_from_quat_wxyz
from swarmpilot.geometry.shapes import ConvexPolytope
from swarmpilot.vision.camera import default_camera, ring_cameras
from swarmpilot.vision.localization import detection_covariance

# Tolerances of the differential tests: both paths evaluate the same formulas in a different order
# (einsum vs matmul), so they agree to rounding, far below the detector's noise (~1e-4 m, 0.25 px).
POS_TOL_M = 1e-10
PX_TOL = 1e-7
COV_REL_TOL = 1e-9

NO_NOISE = MeasurementNoise(add_noise=False)

WORLD = """
version: 1
bounds: {min_m: [-2, -2, 0], max_m: [8, 8, 3]}
obstacles:
  - {id: pillar, box: {min_m: [2.0, 2.0, 0], max_m: [2.4, 2.4, 3]}}
  - {id: wall, box: {min_m: [4.5, -1.0, 0], max_m: [4.7, 2.5, 3]}}
  - {id: low, box: {min_m: [0.5, 3.5, 0], max_m: [1.5, 3.9, 1.0]}, hidden: true}
"""


def _world(tmp_path) -> SimWorld:
    p = tmp_path / "w.yaml"
    p.write_text(WORLD)
    return SimWorld(load_world(str(p)))


def _random_fleet(rng: np.random.Generator, n: int, world: SimWorld, t_s: float = 0.0) -> WorldSnapshot:
    """n vehicles in a 6 x 6 m square at 0.4-2 m, random yaw, up to ~10 degrees of tilt."""
    yaw = rng.uniform(-math.pi, math.pi, n)
    q = quat_wxyz_from_euler(rng.normal(0.0, 0.08, n), rng.normal(0.0, 0.08, n), yaw)
    pos = np.column_stack([rng.uniform(-1.0, 5.0, (n, 2)), rng.uniform(0.4, 2.0, n)])
    return WorldSnapshot(t_s, pos, q, yaw, np.full(n, 0.15), np.zeros(n, bool), world)


def _assert_same(got: list, ref: list, noisy: bool = False) -> None:
    assert [m.pattern_id for m in got] == [m.pattern_id for m in ref]
    for a, b in zip(got, ref, strict=True):
        assert a.true_position_cam_m == pytest.approx(b.true_position_cam_m, abs=POS_TOL_M)
        scale = np.abs(np.array(b.cov_cam_m2)).max()
        assert np.abs(np.array(a.cov_cam_m2) - np.array(b.cov_cam_m2)).max() <= COV_REL_TOL * scale
        if not noisy:
            assert a.position_cam_m == pytest.approx(b.position_cam_m, abs=POS_TOL_M)
            assert (a.u_px, a.v_px) == pytest.approx((b.u_px, b.v_px), abs=PX_TOL)
            continue
        # Same three standard normals per detection, mapped by a different square root of the same
        # covariance (the reference's SVD basis across the line of sight is arbitrary): the noise's
        # component along the line of sight and its size across it are the same.
        t = np.array(b.true_position_cam_m)
        u = t / np.linalg.norm(t)
        na, nb = np.array(a.position_cam_m) - t, np.array(b.position_cam_m) - t
        assert abs(na @ u) == pytest.approx(abs(nb @ u), abs=POS_TOL_M)
        across_a, across_b = np.linalg.norm(na - (na @ u) * u), np.linalg.norm(nb - (nb @ u) * u)
        assert across_a == pytest.approx(across_b, abs=POS_TOL_M)


def _random_patterns(rng: np.random.Generator, k: int) -> list:
    out = []
    for j in range(k):
        c = rng.uniform([-1.0, -4.0, -1.0], [9.0, 4.0, 3.0])
        n = rng.normal(size=3)
        if j % 3 == 0:
            out.append(PatternPlacement(tuple(c), tuple(n / np.linalg.norm(n)), j,
                                        outer_diameter_m=float(rng.uniform(0.05, 0.3))))
        else:
            out.append((c, n, j))  # tuple form, normal not unit
    return out


def test_batched_measure_gives_the_references_detections_for_random_patterns_and_occluders() -> None:
    rng = np.random.default_rng(11)
    cam = default_camera()
    total = blocked = 0
    for _ in range(12):
        yaw = rng.uniform(-0.5, 0.5)
        q = quat_wxyz_from_euler(rng.normal(0, 0.2), rng.normal(0, 0.2), yaw)
        rot = rotation_matrix_from_quat_wxyz(q)
        pose = cam.pose_in_map(rng.uniform(-0.5, 0.5, 3) + [0.0, 0.0, 1.0], rot)
        pats = _random_patterns(rng, 120)
        occ = [cube_occluder(rng.uniform([1, -3, 0], [7, 3, 2]), rng.uniform(-3, 3)) for _ in range(8)]
        occ.append(ConvexPolytope.from_box(rng.uniform([2, -2, 0], [5, 1, 1]), rng.uniform([5.5, 1.5, 1.5],
                                                                                           [6, 2, 2.5])))
        ref = _measure_reference(cam, pose, pats, occ, None, NO_NOISE)
        _assert_same(measure(cam, pose, pats, occ, None, NO_NOISE), ref)
        total += len(ref)
        blocked += len(_measure_reference(cam, pose, pats, (), None, NO_NOISE)) - len(ref)
    # the scenes exercise both outcomes: detections, and detections removed by occluders
    assert total >= 50 and blocked >= 10


def test_batched_noise_uses_the_references_draws_and_covariance() -> None:
    rng = np.random.default_rng(5)
    cam = default_camera()
    pose = cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))
    xs, ys = rng.uniform(0.5, 7.5, 40), rng.uniform(-2.0, 2.0, 40)
    pats = [PatternPlacement((float(x), float(y), 1.0 + 0.1 * float(y)), (-1.0, 0.0, 0.0), k)
            for k, (x, y) in enumerate(zip(xs, ys, strict=True))]
    ra, rb = np.random.default_rng(42), np.random.default_rng(42)
    got = measure(cam, pose, pats, (), ra)
    ref = _measure_reference(cam, pose, pats, (), rb)
    assert len(ref) >= 20
    _assert_same(got, ref, noisy=True)
    assert ra.standard_normal() == rb.standard_normal()  # same number of draws
    # the noise is not zero and has the calibrated size: whitened errors have mean square ~ 1 per axis
    w = [np.linalg.solve(np.linalg.cholesky(detection_covariance(m.true_position_cam_m, cam)),
                         np.subtract(m.position_cam_m, m.true_position_cam_m)) for m in got]
    assert 0.5 < float(np.mean(np.square(w))) < 1.6


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fleet_gives_each_vehicle_what_the_per_vehicle_reference_ring_sees(tmp_path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    world = _world(tmp_path)
    snap = _random_fleet(rng, 10, world)
    cams = ring_cameras()
    fleet = MeasurementFleet(cams, noise=NO_NOISE)
    noisy = MeasurementFleet(cams, seed=100)
    seen = 0
    for i in range(10):
        src = fleet.source(i)
        src.update(i, snap)
        ref = _reference_ring_measure(cams, snap, i, None, 8.0, NO_NOISE)
        nsrc = noisy.source(i)
        nsrc.update(i, snap)
        nref = _reference_ring_measure(cams, snap, i, np.random.default_rng(100 + i), 8.0)
        for c in range(4):
            _assert_same(src.last[c], ref[c])
            _assert_same(nsrc.last[c], nref[c], noisy=True)
        seen += sum(len(x) for x in ref)
        assert src.count == sum(len(x) for x in ref) and src.last_t_s == snap.t_s
    assert seen >= 40


def test_fleet_respects_the_neighbour_range_and_never_reports_its_own_patterns(tmp_path) -> None:
    world = _world(tmp_path)
    snap = _random_fleet(np.random.default_rng(9), 12, world)
    cams = ring_cameras()
    fleet = MeasurementFleet(cams, noise=NO_NOISE, neighbour_range_m=2.5)
    for i in range(12):
        src = fleet.source(i)
        src.update(i, snap)
        ids = {m.pattern_id for ms in src.last for m in ms}
        assert i not in ids
        assert all(np.linalg.norm(snap.pos_map_m[j] - snap.pos_map_m[i]) <= 2.5 for j in ids)
        ref = _reference_ring_measure(cams, snap, i, None, 2.5, NO_NOISE)
        for c in range(4):
            _assert_same(src.last[c], ref[c])


def test_a_neighbour_behind_a_wall_or_behind_another_vehicle_is_not_seen(tmp_path) -> None:
    world = _world(tmp_path)  # wall at x 4.5-4.7 for y in -1..2.5
    pos = np.array([[3.5, 0.0, 1.0], [6.0, 0.0, 1.0],   # 1 sees 2 only through the wall
                    [3.5, 3.5, 1.0], [5.5, 3.5, 1.0],   # clear line of sight (wall ends at y 2.5)
                    [0.0, 6.0, 1.0], [1.0, 6.0, 1.0], [2.5, 6.0, 1.0]])  # 5 hides 6 from 4
    n = len(pos)
    yaw = np.zeros(n)
    snap = WorldSnapshot(0.0, pos, quat_wxyz_from_euler(yaw, yaw, yaw), yaw, np.full(n, 0.15),
                         np.zeros(n, bool), world)
    fleet = MeasurementFleet(noise=NO_NOISE, neighbour_range_m=2.6)
    seen = []
    for i in range(n):
        src = fleet.source(i)
        src.update(i, snap)
        seen.append({m.pattern_id for ms in src.last for m in ms})
    assert 1 not in seen[0] and 0 not in seen[1]
    assert 3 in seen[2] and 2 in seen[3]
    assert 5 in seen[4] and 6 not in seen[4] and 6 in seen[5]
    # the front camera (index 0, looking +x) of vehicle 2 sees vehicle 3's back face (pattern 2)
    front = fleet.source(2)
    front.update(2, snap)
    assert [m.pattern_id for m in front.last[0]] == [3]
    assert front.last[0][0].true_position_cam_m == pytest.approx((0.0, 0.0, 2.0 - 0.1 - 0.05), abs=1e-9)


def test_measure_applies_range_incidence_size_and_field_of_view_limits() -> None:
    cam = default_camera()
    pose = cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))  # looking along map +x from (0.05, 0, 1)
    cfg = MeasurementNoise(add_noise=False, max_range_m=5.0)
    pats = [PatternPlacement((3.0, 0.0, 1.0), (-1.0, 0.0, 0.0), 0),      # seen
            PatternPlacement((6.0, 0.0, 1.0), (-1.0, 0.0, 0.0), 1),      # beyond 5 m
            PatternPlacement((3.0, 0.0, 1.0), (1.0, 0.0, 0.0), 2),       # back face
            PatternPlacement((3.0, 0.0, 1.0), (0.0, 1.0, 0.0), 3),       # edge-on (90 degrees)
            PatternPlacement((-2.0, 0.0, 1.0), (1.0, 0.0, 0.0), 4),      # behind the camera
            PatternPlacement((1.0, 3.0, 1.0), (-1.0, 0.0, 0.0), 5),      # outside the field of view
            PatternPlacement((3.0, 0.0, 1.0), (-1.0, 0.0, 0.0), 6, outer_diameter_m=0.05)]  # < 6 px
    got = measure(cam, pose, pats, noise=cfg)
    assert [m.pattern_id for m in got] == [0]
    _assert_same(got, _measure_reference(cam, pose, pats, noise=cfg))
    assert measure(cam, pose, [], noise=cfg) == []


def test_bad_inputs_are_rejected_with_one_line_errors() -> None:
    cam = default_camera()
    pose = cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))
    with pytest.raises(InputError, match="patterns_world"):
        measure(cam, pose, [((1.0, 0.0), (1.0, 0.0, 0.0), 0)])
    with pytest.raises(InputError, match="cam_pose_map"):
        measure(cam, (np.ones((3, 3)), np.zeros(3)), vehicle_patterns([2.0, 0.0, 1.0], 0.0))
    with pytest.raises(InputError, match="rate_hz"):
        MeasurementFleet(rate_hz=0.0)


def test_the_simulator_drives_fleet_sources_at_their_rate() -> None:
    fleet = MeasurementFleet(rate_hz=10.0, noise=NO_NOISE)
    spawns = [SpawnPose((1.0 + 1.5 * k, 1.0, 0.0), 0.0) for k in range(3)]
    sim = Simulator(vehicles=spawns, transport="loopback", gcs_link=False, perception_udp=False,
                    camera_factory=fleet.source)
    sim.open()
    try:
        sim.run_for(1.0)
        srcs = sim.cameras
        assert [s.vehicle_index for s in srcs] == [0, 1, 2]
        # vehicles in a row along +x: the middle one sees both neighbours (front and back camera)
        assert {m.pattern_id for ms in srcs[1].last for m in ms} == {0, 2}
        assert [m.pattern_id for m in srcs[1].last[0]] == [2]
        assert [m.pattern_id for m in srcs[1].last[2]] == [0]
        assert srcs[1].last_t_s == pytest.approx(0.9, abs=0.01)
        # 10 frames in 1 s; vehicle 0 sees vehicle 1 only (vehicle 2 is hidden behind vehicle 1's cube)
        assert srcs[0].count == 10 and [m.pattern_id for m in srcs[0].last[0]] == [1]
    finally:
        sim.close()
