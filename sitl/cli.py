"""Entry point of `swarmpilot-sitl`, the simulated vehicles."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np

from swarmpilot.errors import InputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarmpilot-sitl",
        description="Simulated PX4 multirotors over MAVLink 2 (instance i: sends to 14540+i, listens on "
                    "14580+i; from i = 10: 15540+i / 15580+i; ground station to 14550 from 18570+i).")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--mission", help="mission file: world + one vehicle per formation slot, spawned landed")
    src.add_argument("--world", help="world file; use with --vehicles")
    p.add_argument("--vehicles", type=int, default=1, help="number of vehicles with --world (default 1)")
    p.add_argument("--spawn", action="append", default=[], metavar="X,Y[,YAW_DEG]",
                   help="map-frame spawn point (repeat per vehicle); default a 1 m grid inside the bounds")
    p.add_argument("--vehicle", default="sih-quadx", help="vehicle file or name in config/vehicles/")
    p.add_argument("--autopilot", default="px4", metavar="NAME",
                   help="flight-stack personality: px4 (default) or a module sitl/NAME.py with FLIGHT_STACK")
    p.add_argument("--speed-factor", type=float, default=1.0, help="sim seconds per wall second (no daemons!)")
    p.add_argument("--first-instance", type=int, default=0, help="instance number of the first vehicle")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="override a PX4 parameter for every vehicle (e.g. COM_OBL_RC_ACT=5)")
    p.add_argument("--wind", default=None, metavar="E,N,U[,GUST_SIGMA]", help="wind in the map frame, m/s")
    p.add_argument("--ground-truth", default=None, metavar="FILE",
                   help="write ground truth as JSON lines (side channel for tests and summaries)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many sim seconds")
    p.add_argument("--no-gcs-link", action="store_true", help="do not open the ground-station link")
    p.add_argument("--no-global-fix", action="store_true",
                   help="with --mission: do not send the mission's global fixes (perception channel)")
    p.add_argument("--cameras", type=float, default=0.0, metavar="RATE_HZ",
                   help="each vehicle's four-camera ring at this rate, measurement-level (the patterns the "
                        "detector would report, with its noise), sent as pattern_detections datagrams on the "
                        "perception channel (0: off, the default)")
    return p


def _floats(text: str, n_min: int, n_max: int, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not (n_min <= len(vals) <= n_max) or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what}: expected {n_min}-{n_max} finite numbers, got {text!r}")
    return vals


def build(args: argparse.Namespace):  # -> Simulator
    from sitl.simulator import Simulator, SpawnPose
    from sitl.vehicle_config import Wind, load_vehicle
    from sitl.world import SimWorld
    from swarmpilot.config import load_mission, load_world

    cfg = load_vehicle(args.vehicle)
    overrides: dict[str, float] = {}
    for item in args.param:
        name, _, val = item.partition("=")
        try:
            overrides[name.strip()] = float(val)
        except ValueError:
            raise InputError(f"--param {item!r}: expected NAME=NUMBER") from None
    wind = None
    global_fix = None
    if args.wind:
        w = _floats(args.wind, 3, 4, "--wind")
        wind = Wind((w[0], w[1], w[2]), w[3] if len(w) > 3 else 0.0)
    if args.mission:
        mission = load_mission(args.mission)
        cfg = cfg.with_(radius_m=float(mission.formation.vehicle_radius_m))  # collisions as the summary counts them
        world = SimWorld(mission.world, mission.sensing_range_m)
        spawns = [SpawnPose(tuple(map(float, p)), mission.start_yaw_rad) for p in mission.spawn_positions_map_m()]
        if mission.global_fix is not None and not args.no_global_fix:
            global_fix = (float(mission.global_fix.rate_hz), float(mission.global_fix.sigma_m))
    else:
        w = load_world(args.world)
        world = SimWorld(w)
        if args.vehicles < 1:
            raise InputError(f"--vehicles must be >= 1, got {args.vehicles}")
        if args.spawn:
            if len(args.spawn) != args.vehicles:
                raise InputError(f"{len(args.spawn)} --spawn points for {args.vehicles} vehicles")
            spawns = []
            for s in args.spawn:
                v = _floats(s, 2, 3, "--spawn")
                spawns.append(SpawnPose((v[0], v[1], float(w.bounds.min_m[2])),
                                        math.radians(v[2]) if len(v) > 2 else 0.0))
        else:
            spawns = _grid_spawns(world, args.vehicles, cfg.radius_m)
    pos = np.array([s.pos_map_m for s in spawns])
    if world.world is not None and len(world.obstacle_ids):
        cl = world.clearances(pos + np.array([0, 0, cfg.radius_m]), np.full(len(pos), cfg.radius_m))
        bad = np.nonzero((cl < 0).any(axis=1))[0]
        if len(bad):
            raise InputError(f"spawn point {pos[bad[0]].tolist()} is inside an obstacle")
    camera_factory = None
    if args.cameras:
        if not (math.isfinite(args.cameras) and 0 < args.cameras <= 60):
            raise InputError(f"--cameras: a rate in (0, 60] Hz, got {args.cameras!r}")
        from sitl.cameras import MeasurementFleet

        camera_factory = MeasurementFleet(rate_hz=args.cameras, seed=args.seed + 1000).source
    return Simulator(world=world, vehicles=spawns, camera_factory=camera_factory, vehicle_config=cfg,
                     speed_factor=args.speed_factor,
                     first_instance=args.first_instance, seed=args.seed, wind=wind,
                     param_overrides=overrides or None, ground_truth_path=args.ground_truth,
                     gcs_link=not args.no_gcs_link, personality=args.autopilot, global_fix=global_fix)


def _grid_spawns(world, n: int, radius_m: float):
    from sitl.simulator import SpawnPose

    lo = world.world.bounds.min_m
    hi = world.world.bounds.max_m
    cols = max(1, int((hi[0] - lo[0] - 1.0) // 1.0) + 1)
    out = []
    k = 0
    y = lo[1] + 0.5
    while len(out) < n and y < hi[1]:
        for c in range(cols):
            x = lo[0] + 0.5 + c
            if x >= hi[0]:
                break
            p = np.array([[x, y, lo[2] + radius_m]])
            if world.obstacle_ids and (world.clearances(p, np.array([radius_m * 2])) < 0).any():
                continue
            out.append(SpawnPose((float(x), float(y), float(lo[2])), 0.0))
            k += 1
            if len(out) == n:
                break
        y += 1.0
    if len(out) < n:
        raise InputError(f"no room for {n} vehicles on a 1 m grid in this world; give --spawn points")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        sim = build(args)
    except InputError as exc:
        print(f"swarmpilot-sitl: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def _sig(*_: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _sig)
    signal.signal(signal.SIGTERM, _sig)
    try:
        sim.start()
    except OSError as exc:
        print(f"swarmpilot-sitl: {exc}", file=sys.stderr)
        return 1
    first = args.first_instance
    print(f"swarmpilot-sitl: {sim.n} vehicle(s), instances {first}..{first + sim.n - 1}, "
          f"speed x{args.speed_factor:g}", file=sys.stderr, flush=True)
    try:
        while not stop.is_set():
            if args.duration is not None and sim.t >= args.duration:
                break
            time.sleep(0.05)
    finally:
        sim.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
