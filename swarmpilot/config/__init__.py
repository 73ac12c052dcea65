"""Typed, validated configuration: worlds, formations, missions, planner parameters."""

from swarmpilot.config.formation_file import formation_from_mapping, load_formation
from swarmpilot.config.mission import GlobalFix, Mission, load_mission, mission_from_mapping
from swarmpilot.config.world import Bounds, Obstacle, World, load_world, world_from_mapping
from swarmpilot.config.yamlio import display_path, load_yaml_mapping
from swarmpilot.errors import ConfigError

__all__ = [
    "Bounds", "ConfigError", "GlobalFix", "Mission", "Obstacle", "World", "display_path",
    "formation_from_mapping", "load_formation", "load_mission", "load_world", "load_yaml_mapping",
    "mission_from_mapping", "world_from_mapping",
]
