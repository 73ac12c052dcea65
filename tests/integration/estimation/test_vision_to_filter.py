"""Rendered ring images -> detections -> identity association -> filter, for one MAV of the formation."""

import math

import numpy as np

from sitl.cameras import cube_occluder, render, vehicle_patterns
from swarmpilot.estimation import NeighbourEstimate, VehicleFilter
from swarmpilot.estimation.synthetic import FORMATION_4_M
from swarmpilot.vision.association import CameraRing, associate
from swarmpilot.vision.camera import ring_cameras, rot_z


def test_three_neighbours_are_identified_and_correct_a_displaced_estimate():
    yaw = math.radians(15.0)
    centres = FORMATION_4_M * 1.5 + [0.0, 0.0, 1.2]
    yaws = [yaw + 0.1 * k for k in range(4)]
    pats, occ = [], []
    for k, (c, y) in enumerate(zip(centres, yaws, strict=True)):
        pats += vehicle_patterns(c, y, k)
        occ.append(cube_occluder(c, y))
    own, r_mb = centres[0], rot_z(yaws[0])
    cams = ring_cameras()
    rng = np.random.default_rng(4)
    # the observer's own cube does not hide what its cameras (outside it) see
    images = {c.name: render(c, c.pose_in_map(own, r_mb), pats[4:], occ[1:], rng) for c in cams}
    dets = CameraRing(cams).observe(images, r_mb)
    assert len(dets) >= 3
    broadcast = [NeighbourEstimate(k, 0.0, tuple(centres[k] + rng.normal(size=3) * 0.02), (0, 0, 0),
                                   np.eye(3) * 0.03**2, yaws[k]) for k in (1, 2, 3)]
    res = associate(dets, 0.0, own, np.eye(3) * 0.05**2, broadcast)
    assert sorted(o.neighbour_id for o in res.observations) == [1, 2, 3]
    for o in res.observations:
        truth = centres[o.neighbour_id] - own
        assert np.linalg.norm(np.asarray(o.rel_pos_map_m) - truth) < 0.02 * np.linalg.norm(truth) + 0.01
    f = VehicleFilter()
    f.initialize(0.0, own + [0.12, -0.08, 0.0], 0.1)
    by_id = {b.id: b for b in broadcast}
    for o in res.observations:
        assert f.add(o, by_id[o.neighbour_id])
    assert np.linalg.norm(np.asarray(f.estimate().pos_map_m) - own) < 0.05
