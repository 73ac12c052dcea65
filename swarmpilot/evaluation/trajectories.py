"""The trajectories table (DESIGN 8): what every vehicle did, sampled at common times; CSV I/O."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmpilot.errors import InputError

HEADER = ("t_s", "vehicle_id", "x_m", "y_m", "z_m", "yaw_rad")
LEADER_ID = 0  # vehicle_id 0 is the virtual leader as executed


@dataclass(frozen=True, eq=False)
class Trajectories:
    """Vehicle poses on a common time grid.

    t_s: (T,) strictly increasing sample times, s (from the leader's first move);
    vehicle_ids: (V,) distinct ids, 0 = virtual leader;
    pos_map_m: (T, V, 3) positions in the map frame (ENU), m; yaw_rad: (T, V) headings, rad.
    """

    t_s: np.ndarray
    vehicle_ids: tuple[int, ...]
    pos_map_m: np.ndarray
    yaw_rad: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        pos = np.asarray(self.pos_map_m, dtype=float)
        yaw = np.asarray(self.yaw_rad, dtype=float)
        ids = tuple(int(i) for i in self.vehicle_ids)
        n_t, n_v = t.shape[0] if t.ndim == 1 else -1, len(ids)
        if t.ndim != 1 or n_t < 1:
            raise InputError("trajectories: t_s must be a non-empty 1-D array")
        if pos.shape != (n_t, n_v, 3):
            raise InputError(f"trajectories: pos_map_m has shape {pos.shape}, expected {(n_t, n_v, 3)}")
        if yaw.shape != (n_t, n_v):
            raise InputError(f"trajectories: yaw_rad has shape {yaw.shape}, expected {(n_t, n_v)}")
        if len(set(ids)) != n_v:
            raise InputError("trajectories: vehicle ids are not distinct")
        if n_t > 1 and not np.all(np.diff(t) > 0):
            raise InputError("trajectories: t_s must be strictly increasing")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(yaw))):
            raise InputError("trajectories: values must be finite")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "pos_map_m", pos)
        object.__setattr__(self, "yaw_rad", yaw)
        object.__setattr__(self, "vehicle_ids", ids)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])

    def index_of(self, vehicle_id: int) -> int:
        try:
            return self.vehicle_ids.index(int(vehicle_id))
        except ValueError:
            raise InputError(f"trajectories: no vehicle with id {vehicle_id}") from None

    @property
    def follower_ids(self) -> tuple[int, ...]:
        return tuple(i for i in self.vehicle_ids if i != LEADER_ID)

    def positions(self, vehicle_id: int) -> np.ndarray:
        """(T, 3) positions of one vehicle, m."""
        return self.pos_map_m[:, self.index_of(vehicle_id), :]

    def select(self, vehicle_ids: Sequence[int]) -> Trajectories:
        idx = [self.index_of(i) for i in vehicle_ids]
        return Trajectories(self.t_s, tuple(vehicle_ids), self.pos_map_m[:, idx], self.yaw_rad[:, idx])

    def sample_rate_hz(self) -> float:
        """The lowest sampling rate in the table (inf for a single sample)."""
        if self.n_samples < 2:
            return math.inf
        return float(1.0 / np.max(np.diff(self.t_s)))


def write_trajectories_csv(path: str | Path, traj: Trajectories) -> None:
    """One row per vehicle per sample, ordered by time then by the table's vehicle order."""
    buf = io.StringIO()
    buf.write(",".join(HEADER) + "\n")
    for k in range(traj.n_samples):
        t = traj.t_s[k]
        for j, vid in enumerate(traj.vehicle_ids):
            x, y, z = traj.pos_map_m[k, j]
            buf.write(f"{t:.3f},{vid},{x:.4f},{y:.4f},{z:.4f},{traj.yaw_rad[k, j]:.5f}\n")
    Path(path).write_text(buf.getvalue())


def read_trajectories_csv(path: str | Path) -> Trajectories:
    """Read and validate a trajectories.csv; raises InputError naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(c.strip() for c in rows[0]) != HEADER:
        raise InputError(f"{path}: header must be '{','.join(HEADER)}'")
    times: list[float] = []
    ids_order: list[int] = []
    data: dict[float, dict[int, tuple[float, ...]]] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(HEADER):
            raise InputError(f"{path}:{lineno}: expected {len(HEADER)} columns, got {len(row)}")
        try:
            t = float(row[0])
            vid = int(row[1])
            vals = tuple(float(c) for c in row[2:])
        except ValueError:
            raise InputError(f"{path}:{lineno}: not a number") from None
        if not all(math.isfinite(v) for v in (t, *vals)):
            raise InputError(f"{path}:{lineno}: values must be finite")
        if t not in data:
            if times and t <= times[-1]:
                raise InputError(f"{path}:{lineno}: t_s must increase from one sample to the next")
            times.append(t)
            data[t] = {}
        if vid in data[t]:
            raise InputError(f"{path}:{lineno}: vehicle {vid} appears twice at t_s={t}")
        if len(times) == 1:
            ids_order.append(vid)
        elif vid not in ids_order:
            raise InputError(f"{path}:{lineno}: vehicle {vid} is not in the first sample")
        data[t][vid] = vals
    if not times:
        raise InputError(f"{path}: no samples")
    pos = np.empty((len(times), len(ids_order), 3))
    yaw = np.empty((len(times), len(ids_order)))
    for k, t in enumerate(times):
        if len(data[t]) != len(ids_order):
            raise InputError(f"{path}: sample t_s={t} lacks some vehicles (all must share sample times)")
        for j, vid in enumerate(ids_order):
            x, y, z, w = data[t][vid]
            pos[k, j] = (x, y, z)
            yaw[k, j] = w
    return Trajectories(np.array(times), tuple(ids_order), pos, yaw)
