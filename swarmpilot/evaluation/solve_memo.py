"""Exact reuse of NLP solves between the c1 runs of one Table-I scenario.

The seven runs of a scenario differ only in c1, and c1 does not enter the NLP: it is added to the
NLP cost when the planner compares turn patterns (planning.planner). So every run solves the same
NLPs from the same inputs until c1 changes a decision, and the cold enumeration of the first
replan (most of a run's CPU time) solves the same candidates at every c1. IPOPT is deterministic
for identical inputs in one process, so a solve whose inputs (x0, p, bounds, multipliers) are
bit-identical to an earlier one returns the earlier outputs and statistics: the runs' results are
unchanged, only the repeated CPU time goes. What is not reproduced is the solve's wall time: a
reused solve shows as ~0 ms in the run's planner_solve_ms.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import numpy as np

_INPUTS = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0")


class _MemoFunction:
    """A CasADi nlpsol Function called with keyword arrays, answering repeated inputs from memory."""

    def __init__(self, fn: Any, memo: SolveMemo) -> None:
        self._fn = fn
        self._memo = memo
        self._stats: dict[str, Any] = {}

    def __call__(self, **kw: Any) -> dict[str, np.ndarray]:
        h = hashlib.blake2b(digest_size=20)
        h.update(str(id(self._fn)).encode())
        for name in _INPUTS:
            if name in kw:
                h.update(name.encode())
                h.update(np.ascontiguousarray(np.asarray(kw[name], dtype=float)).tobytes())
        extra = sorted(set(kw) - set(_INPUTS))
        if extra:  # an input this memo does not know: always solve
            return self._solve(kw, None)
        return self._solve(kw, h.digest())

    def _solve(self, kw: dict[str, Any], key: bytes | None) -> dict[str, np.ndarray]:
        hit = self._memo.store.get(key) if key is not None else None
        if hit is not None:
            self._memo.hits += 1
            out, stats = hit
            self._stats = dict(stats)
            return {k: v.copy() for k, v in out.items()}
        sol = self._fn(**kw)
        out = {k: np.array(v, dtype=float) for k, v in sol.items()}
        self._stats = dict(self._fn.stats())
        self._memo.solves += 1
        if key is not None:
            self._memo.store[key] = (out, dict(self._stats))
        return {k: v.copy() for k, v in out.items()}

    def stats(self) -> dict[str, Any]:
        return dict(self._stats)


class SolveMemo:
    """Outputs of the NLP solves of one scenario, by their inputs (clear it between scenarios)."""

    def __init__(self) -> None:
        self.store: dict[bytes, tuple[dict[str, np.ndarray], dict[str, Any]]] = {}
        self._wrapped: dict[int, tuple[Any, Any]] = {}
        self.hits = 0
        self.solves = 0

    def wrap(self, nlp: Any) -> Any:
        """The planning.nlp.Nlp with its solvers answering through this memo (one wrapper per NLP)."""
        got = self._wrapped.get(id(nlp))
        if got is not None and got[0] is nlp:
            return got[1]
        fields = {"solver": _MemoFunction(nlp.solver, self)}
        if getattr(nlp, "warm_solver", None) is not None:
            fields["warm_solver"] = _MemoFunction(nlp.warm_solver, self)
        wrapped = dataclasses.replace(nlp, **fields)
        self._wrapped[id(nlp)] = (nlp, wrapped)
        return wrapped

    def clear(self) -> None:
        self.store.clear()
        self.hits = self.solves = 0


def memo_loop_factory(memo: SolveMemo):
    """A simulation loop factory (simulation.closed_loop.default_loop_factory's twin) whose planner
    solves through memo."""
    from swarmpilot.planning import MissionPlannerLoop, Planner

    class _MemoPlanner(Planner):
        def _nlp(self, lay):  # the process-wide built NLP, its solvers behind the memo
            return memo.wrap(super()._nlp(lay))

    def factory(mission, params):
        known = {o.id: o.polytope for o in mission.world.known_obstacles}
        planner = _MemoPlanner(params, mission.formation, mission.world.bounds.min_m,
                               mission.world.bounds.max_m)
        return MissionPlannerLoop(params, mission.formation, mission.world.bounds.min_m,
                                  mission.world.bounds.max_m, known, mission.target_pos_m,
                                  mission.target_radius_m, mission.start_pos_m, mission.start_yaw_rad,
                                  planner=planner)

    return factory
