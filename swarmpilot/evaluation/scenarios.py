"""Seeded generator of random cluttered scenarios like the paper's Fig. 10 (for the Table-I study).

Scenario i of seed S is drawn from numpy's default_rng(SeedSequence([S, i])), so any scenario can be
regenerated alone. Each is written as ordinary world + mission files, so a single run can be
repeated with `swarmpilot simulate DIR/scenarios/sNNN.yaml --c1 C`.

The recipe (all numbers are GeneratorParams fields):
- world: a box of size_m (default 12 x 12 x 4 m); the bounds are its walls, floor and ceiling;
- start: the virtual leader at a uniform point of the central square (margin start_margin_m from
  the walls) at height z_m, heading uniform in [-pi, pi);
- target: at distance U(target_dist_m) and bearing (relative to the start heading) +-U(bearing_deg),
  so that the formation must change its direction (by an arc or by a migration), radius
  target_radius_m, at least target_margin_m from the walls;
- obstacles: U{n_obstacles} floor-to-ceiling boxes with sides U(side_m); a share band_share of them
  is centred in the band between start and target (along the segment at U(band_along) of its
  length, across it at U(-band_half_width_m, +band_half_width_m)), the rest anywhere in the world;
  each is kept clear_start_m from the start formation and clear_target_m from the target;
- planner: the `planner:` section every scenario's mission carries (see TABLE1_PLANNER);
- accepted when the mission loads (start/target feasibility, as for every mission file) and a grid
  path joins start and target in the map inflated by the formation envelope plus r_a (otherwise the
  next draw of the same generator is used, up to max_attempts).
"""

from __future__ import annotations

import collections
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from swarmpilot.errors import ConfigError, InputError

#: The cost setting of the Table-I missions. c1 competes with the NLP cost a turn saves, and with
#: the planner's defaults (r_s 0.6 m, w_obs 0.05) that is the flight time a turn saves plus a
#: clearance term that vanishes 0.6 m from obstacles: 0.5-5 over the first replans of seed 7's
#: scenarios, so from c1 = 25 on a turn was flown only where no turn-free plan existed and every
#: row of Table I was the same. The paper's c1 range (25-1000) and its mean minimal obstacle
#: distances (1.1-1.25 m) show an obstacle term that acts beyond 1.2 m and is worth hundreds:
#: r_s 1.5 m with weight 1 makes the clearance a turn buys worth 1-400 on the same scenarios.
#: select_range_m follows r_s (an obstacle the cost sees must be eligible for the NLP's pairs).
#: (arc_separation_margin_m 0.10, as corridor-10.yaml, removes an arc-entry transient that closed
#: followers 2 and 4 to 0.2976 m < 2 * 0.15 m in s000 at c1 >= 25, but its larger R_min leaves
#: fewer turn-free plans: on scenarios 0-7 the 0-maneuver count at c1 >= 25 fell from 3 to 1 and
#: s006 holds at the start. Not used.)
TABLE1_PLANNER: tuple[tuple[str, float], ...] = (("r_s_m", 1.5), ("w_obs", 1.0), ("select_range_m", 2.0))


@dataclass(frozen=True)
class GeneratorParams:
    # 4 m high, flown at 2 m: floor and ceiling stay beyond r_s (they are obstacles to the planner)
    size_m: tuple[float, float, float] = (12.0, 12.0, 4.0)
    z_m: float = 2.0
    start_margin_m: float = 3.0
    target_dist_m: tuple[float, float] = (4.5, 7.5)
    bearing_deg: tuple[float, float] = (45.0, 180.0)
    target_radius_m: float = 0.5
    target_margin_m: float = 1.5
    n_obstacles: tuple[int, int] = (5, 10)
    band_share: float = 0.75
    band_along: tuple[float, float] = (-0.1, 1.1)
    band_half_width_m: float = 2.5
    side_m: tuple[float, float] = (0.3, 1.2)
    clear_start_m: float = 0.8
    clear_target_m: float = 1.2
    grid_step_m: float = 0.1
    max_attempts: int = 200
    planner: tuple[tuple[str, float], ...] = TABLE1_PLANNER


@dataclass(frozen=True)
class Scenario:
    index: int
    mission_path: Path
    world_path: Path


def _rect_dist(pts_xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    d = np.maximum(np.maximum(lo - pts_xy, pts_xy - hi), 0.0)
    return np.linalg.norm(d, axis=-1)


def _draw(rng: np.random.Generator, gp: GeneratorParams, shape) -> dict | None:
    from swarmpilot.formation import straight_slots_map_m

    sx, sy, sz = gp.size_m
    m = gp.start_margin_m
    start = np.array([rng.uniform(m, sx - m), rng.uniform(m, sy - m), gp.z_m])
    yaw = rng.uniform(-math.pi, math.pi)
    for _ in range(50):
        d = rng.uniform(*gp.target_dist_m)
        b = math.radians(rng.uniform(*gp.bearing_deg)) * (1 if rng.random() < 0.5 else -1)
        tgt = start + d * np.array([math.cos(yaw + b), math.sin(yaw + b), 0.0])
        tm = gp.target_margin_m
        if tm <= tgt[0] <= sx - tm and tm <= tgt[1] <= sy - tm:
            break
    else:
        return None
    slots = straight_slots_map_m(shape, start, yaw)
    keep = np.vstack([start[None, :2], slots[:, :2]])
    boxes = []
    n = int(rng.integers(gp.n_obstacles[0], gp.n_obstacles[1] + 1))
    tries = 0
    while len(boxes) < n and tries < 100 * n:
        tries += 1
        side = rng.uniform(*gp.side_m, size=2)
        if rng.random() < gp.band_share:
            seg = tgt[:2] - start[:2]
            normal = np.array([-seg[1], seg[0]]) / max(float(np.linalg.norm(seg)), 1e-9)
            c = (start[:2] + rng.uniform(*gp.band_along) * seg
                 + rng.uniform(-gp.band_half_width_m, gp.band_half_width_m) * normal)
        else:
            c = rng.uniform([0.0, 0.0], [sx, sy])
        lo, hi = np.maximum(c - side / 2, 0.0), np.minimum(c + side / 2, [sx, sy])
        if np.min(_rect_dist(keep, lo, hi)) < gp.clear_start_m:
            continue
        if _rect_dist(tgt[None, :2], lo, hi)[0] < gp.clear_target_m:
            continue
        boxes.append((lo, hi))
    return {"start": start, "yaw": yaw, "target": tgt, "boxes": boxes}


def _connected(draw: dict, gp: GeneratorParams, inflate_m: float) -> bool:
    """Grid BFS from start to target over cells farther than inflate_m from every box and wall."""
    sx, sy, _ = gp.size_m
    h = gp.grid_step_m
    xs = np.arange(h / 2, sx, h)
    ys = np.arange(h / 2, sy, h)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy], axis=-1)
    free = (np.minimum.reduce([gx, gy, sx - gx, sy - gy]) > inflate_m)
    for lo, hi in draw["boxes"]:
        free &= _rect_dist(pts, lo, hi) > inflate_m

    def cell(p):
        return (min(int(p[0] / h), len(xs) - 1), min(int(p[1] / h), len(ys) - 1))

    a, b = cell(draw["start"]), cell(draw["target"])
    if not free[a] or not free[b]:
        return False
    seen = np.zeros_like(free)
    seen[a] = True
    q = collections.deque([a])
    while q:
        i, j = q.popleft()
        if (i, j) == b:
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            u, v = i + di, j + dj
            if 0 <= u < free.shape[0] and 0 <= v < free.shape[1] and free[u, v] and not seen[u, v]:
                seen[u, v] = True
                q.append((u, v))
    return False


def _r3(v) -> list[float]:
    return [round(float(x), 3) for x in v]


def generate_scenario(out_dir: str | Path, seed: int, index: int, formation_path: str | Path,
                      gp: GeneratorParams | None = None, planner_overrides: dict | None = None) -> Scenario:
    """Write scenario `index` of `seed` into out_dir (sNNN.yaml + sNNN.world.yaml) and return it."""
    from swarmpilot.config import load_formation, load_mission
    from swarmpilot.planning.params import PlannerParams

    gp = gp or GeneratorParams()
    planner_overrides = {**dict(gp.planner), **(planner_overrides or {})}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    formation_path = Path(formation_path).resolve()
    shape = load_formation(formation_path)
    _, r_env = shape.envelope()
    r_a = PlannerParams(**(planner_overrides or {})).r_a_m
    inflate = r_env + r_a
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
    name = f"s{index:03d}"
    world_path, mission_path = out / f"{name}.world.yaml", out / f"{name}.yaml"
    for _ in range(gp.max_attempts):
        draw = _draw(rng, gp, shape)
        if draw is None or not _connected(draw, gp, inflate):
            continue
        world = {
            "version": 1,
            "bounds": {"min_m": [0.0, 0.0, 0.0], "max_m": _r3(gp.size_m)},
            "obstacles": [{"id": f"box-{k}",
                           "box": {"min_m": _r3([*lo, 0.0]), "max_m": _r3([*hi, gp.size_m[2]])}}
                          for k, (lo, hi) in enumerate(draw["boxes"])],
        }
        mission = {
            "version": 1,
            "name": f"table1-{seed}-{name}",
            "world": world_path.name,
            "formation": os.path.relpath(formation_path, out.resolve()),
            "start": {"position_m": _r3(draw["start"]), "yaw_deg": round(math.degrees(draw["yaw"]), 2)},
            "target": {"position_m": _r3(draw["target"]), "radius_m": gp.target_radius_m},
            "sensing_range_m": 2.0,
        }
        if planner_overrides:
            mission["planner"] = dict(planner_overrides)
        world_path.write_text(f"# table1 scenario {index} of seed {seed} (swarmpilot eval table1)\n"
                              + yaml.safe_dump(world, sort_keys=False, default_flow_style=None))
        mission_path.write_text(yaml.safe_dump(mission, sort_keys=False, default_flow_style=None))
        try:
            load_mission(mission_path)
        except ConfigError:
            continue
        return Scenario(index, mission_path, world_path)
    raise InputError(f"scenario {index} of seed {seed}: no valid draw in {gp.max_attempts} attempts")
