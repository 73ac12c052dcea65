"""Shared scene helpers for the vision tests (rendered with the simulator's camera renderer)."""

import math

import numpy as np
import pytest

from sitl.cameras import PatternPlacement, RenderOptions, render
from swarmpilot.vision.camera import default_camera


def facing(cam_pos, centre, tilt_deg=0.0):
    """Unit normal of a pattern at `centre`, turned `tilt_deg` about the vertical from facing cam_pos."""
    los = np.asarray(cam_pos, float) - np.asarray(centre, float)
    los /= np.linalg.norm(los)
    t = math.radians(tilt_deg)
    return np.array([los[0] * math.cos(t) - los[1] * math.sin(t), los[0] * math.sin(t) + los[1] * math.cos(t),
                     los[2]])


class Scene:
    def __init__(self):
        self.cam = default_camera()
        self.rot, self.pos = self.cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))

    def pattern_at_cam(self, p_cam, tilt_deg=0.0, pid=1):
        c = self.pos + self.rot @ np.asarray(p_cam, float)
        return PatternPlacement(tuple(c), tuple(facing(self.pos, c, tilt_deg)), pid)

    def render(self, placements, occluders=(), seed=0, **opts):
        return render(self.cam, (self.rot, self.pos), placements, occluders, np.random.default_rng(seed),
                      RenderOptions(**opts))

    def truth_cam(self, placement):
        return self.rot.T @ (np.asarray(placement.center_map_m) - self.pos)


@pytest.fixture(scope="module")
def scene():
    return Scene()
