"""The seam between the simulator and camera renderers (sitl/cameras.py belongs to the vision engineer)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class WorldSnapshot:
    """Ground truth of all vehicles at one instant, map frame (ENU), for renderers only.

    pos_map_m (N,3), q_wxyz (N,4) body FLU -> map ENU, yaw_rad (N,), radius_m (N,), crashed (N,).
    `world` is the sitl.world.SimWorld (obstacles for occlusion).
    """

    t_s: float
    pos_map_m: np.ndarray
    q_wxyz: np.ndarray
    yaw_rad: np.ndarray
    radius_m: np.ndarray
    crashed: np.ndarray
    world: Any


class CameraSource(Protocol):
    """A per-vehicle camera source the simulator drives. The daemon reads it through the same camera
    interface it uses for real cameras; the simulator only calls update()."""

    rate_hz: float

    def update(self, vehicle_index: int, snapshot: WorldSnapshot) -> None:
        """Render (or project) what vehicle `vehicle_index` sees at snapshot.t_s."""

    def close(self) -> None:
        """Release resources (sockets, shared memory)."""


class CameraSourceFactory(Protocol):
    def __call__(self, vehicle_index: int) -> CameraSource: ...
