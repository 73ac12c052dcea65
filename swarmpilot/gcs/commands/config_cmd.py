"""`swarmpilot config check FILE...`: validate world, formation and mission files and summarise them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from swarmpilot.config import (
    display_path,
    formation_from_mapping,
    load_yaml_mapping,
    mission_from_mapping,
    world_from_mapping,
)
from swarmpilot.config.world import World
from swarmpilot.errors import ConfigError
from swarmpilot.formation import FormationShape, r_min_m


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="validate configuration files and summarise them")
    csub = p.add_subparsers(dest="config_command", metavar="SUBCOMMAND", required=True)
    check = csub.add_parser(
        "check",
        help="validate world, formation or mission files",
        description="Validate world, formation or mission files (the kind is recognised from the "
        "content) and print a short summary of each. Exits 2 if any file is invalid.",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help="YAML file(s) to check")
    check.set_defaults(func=run_check)


def _kind(data: dict) -> str:
    if "world" in data and "formation" in data:
        return "mission"
    if "followers" in data:
        return "formation"
    if "bounds" in data or "obstacles" in data:
        return "world"
    raise ConfigError("cannot tell the kind of file (expected a world, formation or mission file)")


def _vec(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def _world_lines(world: World) -> list[str]:
    hidden = len(world.hidden_obstacles)
    return [
        f"obstacles: {len(world.obstacles)} ({hidden} hidden)",
        f"bounds: {_vec(world.bounds.min_m)} .. {_vec(world.bounds.max_m)} m",
    ]


def _formation_lines(shape: FormationShape, rho_max: float = 1.4) -> list[str]:
    _, radius = shape.envelope()
    return [
        f"formation: {shape.name!r}, {shape.n} followers, vehicle radius {shape.vehicle_radius_m:g} m",
        f"envelope radius: {radius:.3f} m (slots' circumscribed sphere), "
        f"R_min {r_min_m(shape, rho_max):.3f} m at rho_max {rho_max:g}",
    ]


def check_file(path: str) -> list[str]:
    """Validate one file; returns its summary lines or raises ConfigError."""
    resolved, data = load_yaml_mapping(path)
    name = display_path(Path(path))
    try:
        kind = _kind(data)
    except ConfigError as exc:
        raise ConfigError(f"{name}: {exc}") from None
    if kind == "world":
        return ["world", *_world_lines(world_from_mapping(data, name, resolved))]
    if kind == "formation":
        return ["formation file", *_formation_lines(formation_from_mapping(data, name))]
    m = mission_from_mapping(data, name, resolved)
    dist = float(np.linalg.norm(m.target_pos_m - m.start_pos_m))
    return [
        f"mission {m.name!r}",
        f"world: {display_path(m.world_path)}",
        *_world_lines(m.world),
        *_formation_lines(m.formation, m.planner.rho_max),
        f"start: {_vec(m.start_pos_m)} m, yaw {np.degrees(m.start_yaw_rad):g} deg; "
        f"target: {_vec(m.target_pos_m)} m, radius {m.target_radius_m:g} m",
        f"start to target: {dist:.2f} m (straight line)",
    ]


def run_check(args: argparse.Namespace) -> int:
    failed = 0
    for path in args.files:
        try:
            lines = check_file(path)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        print(f"{display_path(Path(path))}: ok, {lines[0]}")
        for line in lines[1:]:
            print(f"  {line}")
    if failed:
        print(f"{failed} of {len(args.files)} file(s) invalid", file=sys.stderr)
        return 2
    return 0
