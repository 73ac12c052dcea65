"""Typed, validated configuration: worlds, formations, missions, planner parameters."""
