"""Identity of detections: the four-camera ring to body to map, and gating of each detected pattern against
the neighbours' broadcast positions (Mahalanobis), with ambiguous and duplicate matches rejected.

A detection gives a pattern centre; the patterns sit on the faces of a 0.2 m cube, so the neighbour's centre
is 0.1 m behind the pattern along the normal of the face that looks at the observer (taken from the
neighbour's broadcast yaw). The result is the filter's NeighbourObservation (swarmpilot.estimation.types).
"""

from __future__ import annotations

import functools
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
    consistency_m: float = 0.04  # faces of one cube in one frame agree on its centre within this, m

    def __post_init__(self) -> None:
        if not self.consistency_m > 0:
            raise InputError("AssociationParams: consistency_m > 0")
        if not 0.5 < self.gate_probability < 1 or not self.ambiguity_margin >= 0:
            raise InputError("AssociationParams: gate_probability in (0.5, 1), ambiguity_margin >= 0")


@dataclass
class Association:
    observations: list[NeighbourObservation]
    rejected: Counter = field(default_factory=Counter)  # unassociated, ambiguous, duplicate, no_map_frame


def centre_offset(rel_pattern_map_m: F64, yaw_rad: float, offset_m: float) -> tuple[F64, F64]:
    """Pattern centre -> vehicle centre: along the inward normal of the cube face most turned towards the
    observer. Returns the offset vector and the unit outward normal."""
    return face_offsets(rel_pattern_map_m, yaw_rad, offset_m)[0]


def face_offsets(rel_pattern_map_m: F64, yaw_rad: float, offset_m: float) -> list[tuple[F64, F64]]:
    """(offset to the vehicle centre, unit outward normal) for every cube face the observer can see (its
    normal turned towards the observer), the most turned first. From an oblique view two faces are
    visible; which one a detection is cannot be told from its position, so the caller gates each."""
    look = -rel_pattern_map_m[:2]  # from the pattern towards the observer
    faces = []
    for k in range(4):
        a = yaw_rad + k * math.pi / 2
        n = np.array([math.cos(a), math.sin(a), 0.0])
        faces.append((float(n[:2] @ look), n))
    faces.sort(key=lambda f: -f[0])
    return [(-offset_m * n, n) for s, n in faces if s > 0 or s == faces[0][0]]


def _centre(dets: list[list[tuple[float, F64, F64]]], tol_m: float) -> tuple[F64, F64, int]:
    """One neighbour's centre from the detections matched to it, each with a centre per visible face.

    Which face a detection shows is ambiguous from its position (0.14 m between the two hypotheses of an
    oblique view: more than the prediction error tells apart), but the faces of one cube seen in the
    same frame agree on its centre only under the right assignment. The hypothesis with the most
    detections within tol_m wins (ties: the best prior fit); its supporters are averaged."""
    best: tuple[tuple[int, float], list] = ((0, 0.0), [])
    for opts in dets:
        for d2, c, _r in opts:
            sup = []
            for other in dets:
                near = [(float(np.linalg.norm(oc - c)), oc, orr) for _d, oc, orr in other]
                near = [x for x in near if x[0] <= tol_m]
                if near:
                    sup.append(min(near, key=lambda x: x[0]))
            key = (len(sup), -d2)
            if not best[1] or key > best[0]:
                best = (key, sup)
    sup = best[1]
    rel_c = np.mean([x[1] for x in sup], axis=0)
    # averaged views of one pattern share most of their error: the covariance is not divided by n
    r_obs = min((x[2] for x in sup), key=lambda r: float(np.trace(r)))
    return rel_c, r_obs, len(sup)


@functools.lru_cache(maxsize=8)
def _gate(probability: float) -> float:
    return float(chi2.ppf(probability, 3))


def associate(detections: Sequence[RelativePosition], t_s: float, own_pos_map_m: ArrayLike,
              own_pos_cov_m2: ArrayLike, neighbours: Sequence[NeighbourEstimate],
              params: AssociationParams | None = None) -> Association:
    """Match detections (with rel_pos_map_m set) to neighbours; one observation per neighbour at most."""
    p = params or AssociationParams()
    gate = _gate(p.gate_probability)
    own = np.asarray(own_pos_map_m, float).reshape(3)
    own_cov = np.asarray(own_pos_cov_m2, float).reshape(3, 3)
    res = Association([])
    per_nb: dict[int, list[list[tuple[float, F64, F64]]]] = {}  # neighbour -> per detection: face options
    preds = [nb.predicted(t_s) for nb in neighbours]
    for det in detections:
        if det.rel_pos_map_m is None or det.rel_cov_map_m2 is None:
            res.rejected["no_map_frame"] += 1
            continue
        rel = np.asarray(det.rel_pos_map_m, float)
        scored = []
        for ni, nb in enumerate(neighbours):
            faces = []  # (d2, rel centre, covariance) per visible face
            for off, normal in face_offsets(rel, nb.yaw_rad, p.face_offset_m):
                rel_c = rel + off
                side = np.cross([0.0, 0.0, 1.0], normal)
                c_off = (p.face_offset_m * p.yaw_sigma_rad) ** 2 * np.outer(side, side)
                r_obs = np.asarray(det.rel_cov_map_m2) + c_off
                y = rel_c - (preds[ni][0] - own)
                s = r_obs + preds[ni][1] + own_cov
                faces.append((float(y @ np.linalg.solve(s, y)), rel_c, r_obs))
            if faces:
                scored.append((min(f[0] for f in faces), ni, faces))
        scored.sort(key=lambda x: x[0])
        if not scored or scored[0][0] > gate:
            res.rejected["unassociated"] += 1
            continue
        if len(scored) > 1 and scored[1][0] <= gate and scored[1][0] - scored[0][0] < p.ambiguity_margin:
            res.rejected["ambiguous"] += 1
            continue
        _d2, ni, faces = scored[0]
        per_nb.setdefault(ni, []).append([f for f in faces if f[0] <= gate])
    for ni, dets in per_nb.items():
        rel_c, r_obs, n_used = _centre(dets, p.consistency_m)
        res.rejected["duplicate"] += len(dets) - n_used  # faces that did not agree, or extra views
        res.observations.append(NeighbourObservation(t_s, neighbours[ni].id, tuple(rel_c), r_obs))
    return res
