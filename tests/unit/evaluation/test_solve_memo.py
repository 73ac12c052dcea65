"""The Table-I solve memo: repeated solver inputs are answered from memory, others are solved."""

from dataclasses import dataclass

import numpy as np

from swarmpilot.evaluation.solve_memo import SolveMemo


class _CountingSolver:
    """Stands in for a CasADi nlpsol Function: x = 2 * x0 + p, with stats naming the call."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, **kw):
        self.calls += 1
        x = 2.0 * np.asarray(kw["x0"]) + np.asarray(kw["p"]).sum()
        return {"x": x, "f": np.array([float(self.calls)])}

    def stats(self):
        return {"iter_count": 10 * self.calls, "success": True}


@dataclass
class _Nlp:
    solver: object
    lbg: np.ndarray
    warm_solver: object = None


def test_a_repeated_solve_returns_the_first_outputs_and_statistics_without_solving_again():
    raw = _CountingSolver()
    memo = SolveMemo()
    nlp = memo.wrap(_Nlp(raw, np.zeros(1)))
    a = nlp.solver(x0=np.array([1.0, 2.0]), p=np.array([0.5]), lbx=np.zeros(2))
    st_a = nlp.solver.stats()
    a["x"][0] = 99.0  # a caller editing its result must not edit the memory
    b = nlp.solver(x0=np.array([1.0, 2.0]), p=np.array([0.5]), lbx=np.zeros(2))
    assert raw.calls == 1 and (memo.solves, memo.hits) == (1, 1)
    np.testing.assert_array_equal(b["x"], [2.5, 4.5])
    assert nlp.solver.stats() == st_a == {"iter_count": 10, "success": True}


def test_a_solve_with_any_other_input_bit_is_solved():
    raw = _CountingSolver()
    memo = SolveMemo()
    nlp = memo.wrap(_Nlp(raw, np.zeros(1)))
    nlp.solver(x0=np.array([1.0, 2.0]), p=np.array([0.5]))
    nlp.solver(x0=np.array([1.0, 2.0 + 1e-15]), p=np.array([0.5]))
    nlp.solver(x0=np.array([1.0, 2.0]), p=np.array([0.5]), lam_x0=np.zeros(2))
    assert raw.calls == 3 and memo.hits == 0
    assert nlp.solver.stats()["iter_count"] == 30


def test_the_wrapped_problem_keeps_its_other_fields_and_one_wrapper_per_problem():
    memo = SolveMemo()
    base = _Nlp(_CountingSolver(), np.arange(3.0), warm_solver=_CountingSolver())
    w1, w2 = memo.wrap(base), memo.wrap(base)
    assert w1 is w2 and w1.lbg is base.lbg and w1.warm_solver is not base.warm_solver
    w1.warm_solver(x0=np.ones(1), p=np.ones(1))
    w1.solver(x0=np.ones(1), p=np.ones(1))  # the same inputs to another solver are not its answer
    assert base.solver.calls == 1 and base.warm_solver.calls == 1
    memo.clear()
    w1.solver(x0=np.ones(1), p=np.ones(1))
    assert base.solver.calls == 2
