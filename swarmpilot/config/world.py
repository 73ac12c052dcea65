"""World files (DESIGN 8): bounds and convex obstacles, validated into geometry objects."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from swarmpilot.config.yamlio import display_path, load_yaml_mapping
from swarmpilot.errors import ConfigError
from swarmpilot.geometry import ConvexPolytope, GeometryError
from swarmpilot.schema import Bool, Str, StrictModel, Vec3, first_error_line

SUPPORTED_VERSION = 1


def check_version(data: dict[str, Any], name: str) -> None:
    """Every file carries `version: 1`; anything else is refused before the schema is applied."""
    if "version" not in data:
        raise ConfigError(f"{name}: version: required key is missing (expected {SUPPORTED_VERSION})")
    v = data["version"]
    if type(v) is not int or v != SUPPORTED_VERSION:
        raise ConfigError(f"{name}: version: unsupported version {v!r}, expected {SUPPORTED_VERSION}")


class _MinMax(StrictModel):
    min_m: Vec3
    max_m: Vec3

    @field_validator("max_m")
    @classmethod
    def _max_above_min(cls, v: tuple[float, float, float], info: Any) -> tuple[float, float, float]:
        lo = info.data.get("min_m")
        if lo is not None:
            for axis, a, b in zip("xyz", lo, v, strict=True):
                if not b > a:
                    raise ValueError(f"must be greater than min_m (axis {axis}: {b} <= {a})")
        return v


class _Polyhedron(StrictModel):
    vertices_m: list[Vec3] = Field(min_length=4)


class _Obstacle(StrictModel):
    id: Str = Field(min_length=1)
    box: _MinMax | None = None
    polyhedron: _Polyhedron | None = None
    hidden: Bool = False

    @model_validator(mode="after")
    def _one_shape(self) -> _Obstacle:
        if (self.box is None) == (self.polyhedron is None):
            raise ValueError("needs exactly one of 'box' or 'polyhedron'")
        return self


class _World(StrictModel):
    version: int
    bounds: _MinMax
    obstacles: list[_Obstacle] = Field(default_factory=list)


@dataclass(frozen=True, eq=False)
class Bounds:
    """Axis-aligned world bounds in the map frame (ENU), m; z bounds are floor and ceiling."""

    min_m: np.ndarray
    max_m: np.ndarray

    def contains(self, pos_m: np.ndarray, margin_m: float = 0.0) -> bool:
        p = np.asarray(pos_m, dtype=float)
        return bool(np.all(p >= self.min_m + margin_m) and np.all(p <= self.max_m - margin_m))


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One convex obstacle; `hidden` ones are unknown to the planner until a vehicle senses them."""

    id: str
    polytope: ConvexPolytope
    hidden: bool = False
    kind: str = "box"  # "box" or "polyhedron", as written in the file


@dataclass(frozen=True, eq=False)
class World:
    bounds: Bounds
    obstacles: tuple[Obstacle, ...] = ()
    path: Path | None = field(default=None, compare=False)

    @property
    def known_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if not o.hidden)

    @property
    def hidden_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.hidden)

    def obstacle(self, oid: str) -> Obstacle:
        for o in self.obstacles:
            if o.id == oid:
                return o
        raise KeyError(oid)


def world_from_mapping(data: dict[str, Any], name: str, path: Path | None = None) -> World:
    """Validate a parsed world file; `name` prefixes every error message."""
    check_version(data, name)
    try:
        model = _World.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{name}: {first_error_line(exc)}") from None
    bounds = Bounds(np.array(model.bounds.min_m, float), np.array(model.bounds.max_m, float))
    seen: dict[str, int] = {}
    obstacles = []
    for i, ob in enumerate(model.obstacles):
        if ob.id in seen:
            raise ConfigError(f"{name}: obstacles[{i}].id: duplicate id {ob.id!r} (also obstacles[{seen[ob.id]}])")
        seen[ob.id] = i
        try:
            if ob.box is not None:
                poly = ConvexPolytope.from_box(ob.box.min_m, ob.box.max_m)
                kind = "box"
            else:  # _one_shape guarantees the polyhedron
                poly = ConvexPolytope.from_vertices(np.array(ob.polyhedron.vertices_m, float))  # type: ignore[union-attr]
                kind = "polyhedron"
        except GeometryError as exc:
            where = "box" if ob.box is not None else "polyhedron.vertices_m"
            why = str(exc).removeprefix("vertices_m: ")
            raise ConfigError(f"{name}: obstacles[{i}].{where}: {why}") from None
        obstacles.append(Obstacle(ob.id, poly, ob.hidden, kind))
    return World(bounds, tuple(obstacles), path)


def load_world(path: str | os.PathLike[str]) -> World:
    """Load and validate a world file (DESIGN 8); raises ConfigError with one line on bad input."""
    resolved, data = load_yaml_mapping(path)
    return world_from_mapping(data, display_path(Path(path)), resolved)
