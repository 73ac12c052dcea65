"""One replan of the migrating-virtual-leader MPC: candidate turn patterns, NLP solves, safety check."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.planning.params import PlannerParams
from swarmpilot.planning.types import LeaderState, Plan, PlanStatus, failed


class Planner:
    """The MPC of DESIGN 5 for one formation in one world box.

    params: PlannerParams (the mission's `planner:` section).
    shape: formation.FormationShape now (after migrations); its leader must sit on the envelope
        sphere in the direction of motion (formation.migrate guarantees it).
    bounds_min_m, bounds_max_m: (3,) world box, floor and ceiling included, m.
    Building is cheap; the CasADi solver is built on the first replan and cached.
    """

    def __init__(self, params: PlannerParams, shape: Any, bounds_min_m: Sequence[float],
                 bounds_max_m: Sequence[float]) -> None:
        self.params = params
        self.shape = shape
        self.bounds_min_m = np.asarray(bounds_min_m, dtype=float).reshape(3)
        self.bounds_max_m = np.asarray(bounds_max_m, dtype=float).reshape(3)
        if np.any(self.bounds_max_m <= self.bounds_min_m):
            raise InputError("planner bounds: max_m must exceed min_m on every axis")

    def replan(self, now_s: float, leader: LeaderState, obstacles: Sequence[Any],
               target_pos_m: Sequence[float], target_radius_m: float, *, warm: Plan | None = None,
               shape: Any | None = None, follower_pos_map_m: np.ndarray | None = None) -> Plan:
        """Plan from `leader` at absolute time now_s into the target sphere.

        obstacles: the known map, geometry.ConvexPolytope each.
        warm: the previous plan (its solution, shifted to now_s, seeds the solver and its turn
            pattern is tried first); None for a cold start (global path, all patterns).
        shape: the formation shape now if it changed since construction (migration, lambda).
        follower_pos_map_m: (n, 3) followers' current positions, used for the start check
            (default: their straight slots behind the leader).
        Returns a Plan; never raises for an infeasible or failed problem (see PlanStatus).
        """
        t_start = time.perf_counter()
        return failed(PlanStatus.SOLVER_FAILED, now_s, time.perf_counter() - t_start,
                      "planner not implemented yet (issue 5, in progress)")
