"""Identity of detections: the four-camera ring to body to map, and gating of each detected pattern against
the neighbours' broadcast positions (Mahalanobis), with ambiguous and duplicate matches rejected.

A detection gives a pattern centre; the patterns sit on the faces of a 0.2 m cube, so the neighbour's centre
is 0.1 m behind the pattern along the normal of the face that looks at the observer (taken from the
neighbour's broadcast yaw). The result is the filter's NeighbourObservation (swarmpilot.estimation.types).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from swarmpilot.errors import InputError
from swarmpilot.estimation.types import NeighbourEstimate, NeighbourObservation
from swarmpilot.vision.camera import PATTERN_CUBE_SIZE_M, CameraModel
from swarmpilot.vision.detector import DetectorParams, PatternDetector
from swarmpilot.vision.localization import RelativePosition, relative_position

F64 = NDArray[np.float64]


class CameraRing:
    """One detector per camera (each tracks on its own); detections come out relative to the vehicle
    centre in body axes and, given the attitude, in map axes."""

    def __init__(self, cameras: Sequence[CameraModel], params: DetectorParams | None = None) -> None:
        if not cameras:
            raise InputError("CameraRing: needs at least one camera")
        self.cameras = {c.name: c for c in cameras}
        if len(self.cameras) != len(cameras):
            raise InputError("CameraRing: camera names must be unique")
        self.detectors = {c.name: PatternDetector(params) for c in cameras}

    def observe(self, images: Mapping[str, NDArray], rot_map_from_body: ArrayLike) -> list[RelativePosition]:
        out: list[RelativePosition] = []
        for name, img in images.items():
            cam = self.cameras.get(name)
            if cam is None:
                raise InputError(f"CameraRing.observe: no camera named {name!r}")
            for det in self.detectors[name].detect(img):
                out.append(relative_position(det, cam, rot_map_from_body))
        return out


@dataclass(frozen=True)
class AssociationParams:
    gate_probability: float = 0.997  # chi-square (3 dof) gate on detection vs predicted neighbour
    ambiguity_margin: float = 4.0  # the second-best neighbour must be this much farther (Mahalanobis^2)
    face_offset_m: float = PATTERN_CUBE_SIZE_M / 2
    yaw_sigma_rad: float = 0.1  # of the neighbour's broadcast yaw (moves the centre offset sideways)

    def __post_init__(self) -> None:
        if not 0.5 < self.gate_probability < 1 or not self.ambiguity_margin >= 0:
            raise InputError("AssociationParams: gate_probability in (0.5, 1), ambiguity_margin >= 0")


@dataclass
class Association:
    observations: list[NeighbourObservation]
    rejected: Counter = field(default_factory=Counter)  # unassociated, ambiguous, duplicate, no_map_frame


def centre_offset(rel_pattern_map_m: F64, yaw_rad: float, offset_m: float) -> tuple[F64, F64]:
    """Pattern centre -> vehicle centre: along the inward normal of the cube face most turned towards the
    observer. Returns the offset vector and the unit outward normal."""
    look = -rel_pattern_map_m[:2]  # from the pattern towards the observer
    best, n_best = -math.inf, np.zeros(3)
    for k in range(4):
        a = yaw_rad + k * math.pi / 2
        n = np.array([math.cos(a), math.sin(a), 0.0])
        s = float(n[:2] @ look)
        if s > best:
            best, n_best = s, n
    return -offset_m * n_best, n_best


def associate(detections: Sequence[RelativePosition], t_s: float, own_pos_map_m: ArrayLike,
              own_pos_cov_m2: ArrayLike, neighbours: Sequence[NeighbourEstimate],
              params: AssociationParams | None = None) -> Association:
    """Match detections (with rel_pos_map_m set) to neighbours; one observation per neighbour at most."""
    p = params or AssociationParams()
    gate = float(chi2.ppf(p.gate_probability, 3))
    own = np.asarray(own_pos_map_m, float).reshape(3)
    own_cov = np.asarray(own_pos_cov_m2, float).reshape(3, 3)
    res = Association([])
    cands = []  # (d2, detection index, neighbour index, rel centre, covariance)
    preds = [nb.predicted(t_s) for nb in neighbours]
    for di, det in enumerate(detections):
        if det.rel_pos_map_m is None or det.rel_cov_map_m2 is None:
            res.rejected["no_map_frame"] += 1
            continue
        rel = np.asarray(det.rel_pos_map_m, float)
        scored = []
        for ni, nb in enumerate(neighbours):
            off, normal = centre_offset(rel, nb.yaw_rad, p.face_offset_m)
            rel_c = rel + off
            side = np.cross([0.0, 0.0, 1.0], normal)
            c_off = (p.face_offset_m * p.yaw_sigma_rad) ** 2 * np.outer(side, side)
            r_obs = np.asarray(det.rel_cov_map_m2) + c_off
            y = rel_c - (preds[ni][0] - own)
            s = r_obs + preds[ni][1] + own_cov
            d2 = float(y @ np.linalg.solve(s, y))
            scored.append((d2, ni, rel_c, r_obs))
        scored.sort(key=lambda x: x[0])
        if not scored or scored[0][0] > gate:
            res.rejected["unassociated"] += 1
            continue
        if len(scored) > 1 and scored[1][0] <= gate and scored[1][0] - scored[0][0] < p.ambiguity_margin:
            res.rejected["ambiguous"] += 1
            continue
        d2, ni, rel_c, r_obs = scored[0]
        cands.append((d2, di, ni, rel_c, r_obs))
    used: set[int] = set()
    for _d2, _di, ni, rel_c, r_obs in sorted(cands, key=lambda c: c[0]):
        if ni in used:
            res.rejected["duplicate"] += 1  # another face of the same cube, already matched better
            continue
        used.add(ni)
        res.observations.append(NeighbourObservation(t_s, neighbours[ni].id, tuple(rel_c), r_obs))
    return res
