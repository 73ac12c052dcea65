"""Formation files (DESIGN 8): followers (p, q, h) and vehicle radius, validated into a FormationShape."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError

from swarmpilot.config.world import check_version
from swarmpilot.config.yamlio import display_path, load_yaml_mapping
from swarmpilot.errors import ConfigError
from swarmpilot.formation import FollowerSlot, FormationError, FormationShape
from swarmpilot.schema import Float, Int, Str, StrictModel, first_error_line


class _Follower(StrictModel):
    id: Int = Field(ge=1, description="vehicle id; 0 is reserved for the virtual leader")
    p_m: Float = Field(gt=0.0, description="arc length behind the virtual leader, m")
    q_m: Float = Field(description="lateral offset, positive to the left, m")
    h_m: Float = Field(description="height offset from the leader, m")


class _Formation(StrictModel):
    version: int
    name: Str = Field(min_length=1)
    vehicle_radius_m: Float = Field(gt=0.0)
    min_separation_m: Float | None = Field(None, gt=0.0)
    followers: list[_Follower] = Field(min_length=1)


def formation_from_mapping(data: dict[str, Any], name: str) -> FormationShape:
    check_version(data, name)
    try:
        model = _Formation.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{name}: {first_error_line(exc)}") from None
    seen: dict[int, int] = {}
    for i, f in enumerate(model.followers):
        if f.id in seen:
            raise ConfigError(f"{name}: followers[{i}].id: duplicate id {f.id} (also followers[{seen[f.id]}])")
        seen[f.id] = i
    try:
        return FormationShape(
            name=model.name,
            vehicle_radius_m=model.vehicle_radius_m,
            followers=tuple(FollowerSlot(f.id, f.p_m, f.q_m, f.h_m) for f in model.followers),
            min_separation_m=model.min_separation_m,
        )
    except FormationError as exc:
        raise ConfigError(f"{name}: followers: {exc}") from None


def load_formation(path: str | os.PathLike[str]) -> FormationShape:
    """Load and validate a formation file (DESIGN 8); raises ConfigError with one line on bad input."""
    _, data = load_yaml_mapping(path)
    return formation_from_mapping(data, display_path(Path(path)))
