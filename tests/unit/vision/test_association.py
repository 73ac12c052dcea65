"""Identity association against broadcast neighbours, and the four-camera ring to body to map transform."""

import math

import numpy as np
import pytest

from sitl.cameras import cube_occluder, render, vehicle_patterns
from swarmpilot.estimation.types import NeighbourEstimate
from swarmpilot.vision.association import AssociationParams, CameraRing, associate, centre_offset
from swarmpilot.vision.camera import ring_cameras, rot_z
from swarmpilot.vision.localization import RelativePosition

OWN = np.array([0.0, 0.0, 1.0])


def _det(rel_pattern_map, sigma=0.01):
    cov = np.eye(3) * sigma**2
    return RelativePosition("front", 0.0, 0.0, (0, 0, 1), cov, (1, 0, 0), cov, tuple(rel_pattern_map), cov)


def _nb(id_, pos, yaw=0.0, sigma=0.03):
    return NeighbourEstimate(id_, 0.0, tuple(pos), (0, 0, 0), np.eye(3) * sigma**2, yaw)


def _pattern_seen_from_own(centre, yaw):
    """Relative position (map axes) of the neighbour's pattern facing the observer."""
    rel_c = np.asarray(centre) - OWN
    off, _ = centre_offset(rel_c, yaw, 0.1)
    return rel_c - off  # the pattern is 0.1 m in front of the centre, towards the observer


def test_detections_are_matched_to_the_right_neighbours_with_the_centre_offset():
    nbs = [_nb(11, [1.5, 0.3, 1.0], 0.3), _nb(12, [-1.2, 0.8, 1.1], 1.0), _nb(13, [0.2, -1.6, 0.9], -0.5)]
    rng = np.random.default_rng(0)
    dets = [_det(_pattern_seen_from_own(nb.pos_map_m, nb.yaw_rad) + rng.normal(size=3) * 0.01) for nb in nbs]
    res = associate(dets[::-1], 0.0, OWN, np.eye(3) * 0.03**2, nbs)
    assert sorted(o.neighbour_id for o in res.observations) == [11, 12, 13]
    for o in res.observations:
        nb = next(n for n in nbs if n.id == o.neighbour_id)
        assert np.linalg.norm(np.asarray(o.rel_pos_map_m) - (np.asarray(nb.pos_map_m) - OWN)) < 0.04


def test_detection_far_from_every_neighbour_is_unassociated():
    res = associate([_det([3.0, 3.0, 0.0])], 0.0, OWN, np.eye(3) * 0.03**2, [_nb(1, [1.5, 0.0, 1.0])])
    assert res.observations == [] and res.rejected["unassociated"] == 1


def test_ambiguous_detection_between_two_close_neighbours_is_rejected():
    nbs = [_nb(1, [1.5, 0.05, 1.0], sigma=0.1), _nb(2, [1.5, -0.05, 1.0], sigma=0.1)]
    res = associate([_det(_pattern_seen_from_own([1.5, 0.0, 1.0], 0.0))], 0.0, OWN, np.eye(3) * 0.05**2, nbs)
    assert res.observations == [] and res.rejected["ambiguous"] == 1
    # the same geometry with precise estimates is not ambiguous
    nbs = [_nb(1, [1.5, 0.2, 1.0], sigma=0.01), _nb(2, [1.5, -0.2, 1.0], sigma=0.01)]
    det = _det(_pattern_seen_from_own([1.5, 0.2, 1.0], 0.0), sigma=0.01)
    res = associate([det], 0.0, OWN, np.eye(3) * 0.01**2, nbs)
    assert [o.neighbour_id for o in res.observations] == [1]


def test_two_faces_of_one_neighbour_give_one_observation_at_its_centre():
    nb = _nb(5, [1.5, 1.5, 1.0], yaw=0.0)
    # faces with normals -x and -y both look at the observer at 45 degrees
    c = np.asarray(nb.pos_map_m) - OWN
    dets = [_det(c + [-0.1, 0.0, 0.0]), _det(c + [0.0, -0.1, 0.0])]
    res = associate(dets, 0.0, OWN, np.eye(3) * 0.03**2, [nb], AssociationParams(yaw_sigma_rad=0.8))
    assert len(res.observations) == 1 and res.rejected["duplicate"] == 0
    assert res.observations[0].rel_pos_map_m == pytest.approx(tuple(c), abs=1e-9)


def test_the_face_a_detection_shows_is_taken_from_the_other_faces_seen_not_from_a_poor_prediction():
    """A neighbour predicted 0.15 m off: each face alone would be read as the wrong one (the other
    face's centre lies nearer the prediction), but only the right assignment makes both agree."""
    c = np.array([0.5, -0.6, 0.0])  # its true centre relative to us: faces -x and +y are visible
    nb = _nb(5, list(OWN + c + [-0.15, 0.0, 0.0]), yaw=0.0)  # broadcast 0.15 m short of where it is
    dets = [_det(c + [-0.1, 0.0, 0.0]), _det(c + [0.0, 0.1, 0.0])]
    res = associate(dets, 0.0, OWN, np.eye(3) * 0.1**2, [nb])
    assert res.observations[0].rel_pos_map_m == pytest.approx(tuple(c), abs=1e-9)


def test_detection_without_map_frame_is_counted():
    cov = np.eye(3) * 1e-4
    d = RelativePosition("front", 0.0, 0.0, (0, 0, 1), cov, (1, 0, 0), cov)
    res = associate([d], 0.0, OWN, np.eye(3) * 1e-3, [_nb(1, [1, 0, 1])])
    assert res.rejected["no_map_frame"] == 1


@pytest.mark.parametrize("bearing_deg, camera", [(0, "front"), (90, "left"), (180, "back"), (-90, "right")])
def test_camera_ring_localizes_a_neighbour_in_the_map_frame_through_each_camera(bearing_deg, camera):
    cams = ring_cameras()
    yaw_own = math.radians(20.0)
    r_mb = rot_z(yaw_own)
    own = np.array([0.0, 0.0, 1.0])
    a = yaw_own + math.radians(bearing_deg) + 0.1
    centre = own + 1.8 * np.array([math.cos(a), math.sin(a), 0.0]) + [0, 0, 0.05]
    nb_yaw = a + math.pi + 0.2  # a face turned roughly towards the observer
    pats = vehicle_patterns(centre, nb_yaw, 3)
    occ = [cube_occluder(centre, nb_yaw)]
    images = {}
    for cam in cams:
        images[cam.name] = render(cam, cam.pose_in_map(own, r_mb), pats, occ, np.random.default_rng(1))
    ring = CameraRing(cams)
    dets = ring.observe(images, r_mb)
    assert [d.camera for d in dets] == [camera]
    res = associate(dets, 0.0, own, np.eye(3) * 0.02**2, [_nb(3, centre + [0.03, -0.02, 0.0], nb_yaw)])
    (obs,) = res.observations
    assert np.linalg.norm(np.asarray(obs.rel_pos_map_m) - (centre - own)) < 0.04  # 2 % of 1.8 m


def test_the_batched_association_decides_exactly_as_the_one_at_a_time_reference_on_random_crowds():
    from swarmpilot.vision.association import associate_reference

    rng = np.random.default_rng(7)
    decided = 0
    for trial in range(60):
        k = int(rng.integers(0, 10))
        sig = float(rng.choice([0.01, 0.05, 0.12]))
        nbs = [_nb(i + 1, OWN + rng.uniform([-2.5, -2.5, -0.5], [2.5, 2.5, 0.5]), float(rng.uniform(-4, 4)),
                   sigma=sig) for i in range(k)]
        dets = []
        for nb in nbs:  # each neighbour shows one or two faces (noisy), plus clutter and unmapped ones
            for _ in range(int(rng.integers(1, 3))):
                dets.append(_det(_pattern_seen_from_own(nb.pos_map_m, nb.yaw_rad + rng.normal(0, 0.2))
                                 + rng.normal(size=3) * 0.02, sigma=float(rng.choice([0.01, 0.03]))))
        dets += [_det(rng.uniform(-2.5, 2.5, 3)) for _ in range(int(rng.integers(0, 4)))]
        if trial % 5 == 0:
            dets.append(RelativePosition("front", 0.0, 0.0, (0, 0, 1), np.eye(3), (1, 0, 0), np.eye(3)))
        order = rng.permutation(len(dets))
        dets = [dets[i] for i in order]
        own_cov = np.eye(3) * float(rng.choice([0.01, 0.05])) ** 2
        fast = associate(dets, 0.0, OWN, own_cov, nbs)
        ref = associate_reference(dets, 0.0, OWN, own_cov, nbs)
        assert fast.rejected == ref.rejected, trial
        assert [o.neighbour_id for o in fast.observations] == [o.neighbour_id for o in ref.observations]
        for a, b in zip(fast.observations, ref.observations, strict=True):
            np.testing.assert_allclose(a.rel_pos_map_m, b.rel_pos_map_m, atol=1e-12)
            np.testing.assert_allclose(a.rel_cov_map_m2, b.rel_cov_map_m2, atol=1e-15)
        decided += len(ref.observations) + sum(ref.rejected.values())
    assert decided > 300  # the crowds gave both versions plenty to decide
