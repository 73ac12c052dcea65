"""The receding-horizon shift of a solved NLP keeps the motion (exactly where the grids allow it)
and carries the multipliers with their steps and pairs; a warm re-solve from it is short."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpilot.planning import nlp as nlpmod
from swarmpilot.planning.shift import SolverState, _advance, _g_blocks, carry_clearance, shift

LAY = nlpmod.Layout(n_ctrl=4, n_plan=4, n_fol=2, n_sub=2, k_pairs=2, n_faces=3)
DT = 0.25
R_MIG = 0.6


def _solution(deltas, flags=None, vh=0.8, om=0.1):
    """A synthetic 'solution': constant speed, a gentle arc, states integrated exactly."""
    ns = LAY.n_steps
    flags = np.zeros(ns, bool) if flags is None else np.asarray(flags, bool)
    W = np.zeros((ns, 4))
    for k in range(ns):
        W[k] = (0.05, 0.0, 0.0, 0.7) if flags[k] else (0.05, vh + 0.01 * k, om, 0.0)
    taus = np.concatenate([np.full(LAY.n_ctrl, DT), deltas])
    X = np.zeros((ns, 5))
    prev = np.array([1.0, 2.0, 1.0, 0.3, 0.0])
    for k in range(ns):
        prev = X[k] = _advance(prev, W[k], taus[k], R_MIG, bool(flags[k]))
    x = nlpmod.pack_x(LAY, W, X, np.asarray(deltas, float), 0.9)
    S, K = LAY.n_samples, LAY.k_pairs
    ng = _g_blocks(LAY)["clr"][0] + S * K
    rng = np.random.default_rng(1)
    lam_g = rng.normal(size=ng)
    lam_x = rng.normal(size=LAY.n_x)
    ids = np.arange(S * K).reshape(S, K) % 5
    st = SolverState(("lay",), 10.0, R_MIG, x, lam_x, lam_g, flags, ids, 10.0 + float(taus.sum()))
    return st, W, X, taus


def _states_along(W, X, taus, t0, x0, flags, times):
    """The motion of (W, taus) from x0 at t0, evaluated at absolute times (exact arcs)."""
    T = t0 + np.concatenate([[0.0], np.cumsum(taus)])
    out = []
    for t in times:
        k = int(np.clip(np.searchsorted(T, t, side="right") - 1, 0, len(W) - 1))
        start = x0 if k == 0 else X[k - 1]
        out.append(_advance(start, W[k], t - T[k], R_MIG, bool(flags[k])))
    return np.array(out)


def test_a_shift_by_two_control_steps_keeps_the_motion_and_the_step_count():
    st, W, X, taus = _solution([1.2, 0.9, 0.7, 1.1])
    x_now = X[1].copy()  # the state at t0 + 2 dt
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, x_now, (-0.5, 0.5), 1.0)
    assert sh is not None and sh.exact
    nW, nX, nd, lam = nlpmod.unpack_x(LAY, sh.x0)
    assert len(nd) == LAY.n_plan and lam == pytest.approx(0.9)
    assert np.allclose(sh.taus[:LAY.n_ctrl], DT)
    # the first planning step lost what the new control steps took from it; the others are kept
    # (one halved to restore the count)
    assert sh.taus.sum() == pytest.approx(taus.sum() - 2 * DT)
    times = 10.0 + 2 * DT + np.linspace(0.0, sh.taus.sum() - 1e-6, 60)
    old = _states_along(W, X, taus, 10.0, np.array([1.0, 2.0, 1.0, 0.3, 0.0]), st.flags, times)
    new = _states_along(nW, nX, sh.taus, 10.0 + 2 * DT, x_now, sh.flags, times)
    assert np.allclose(new[:, :4], old[:, :4], atol=1e-9)
    # and the states are consistent with the inputs (no gap to repair)
    prev = x_now
    for k in range(LAY.n_steps):
        prev_next = _advance(prev, nW[k], sh.taus[k], R_MIG, bool(sh.flags[k]))
        assert np.allclose(prev_next[:4], nX[k][:4], atol=1e-9)
        prev = nX[k]


def test_the_multipliers_follow_their_steps():
    st, *_ = _solution([1.2, 0.9, 0.7, 1.1])
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, np.zeros(5), (-0.5, 0.5), 1.0)
    assert sh is not None
    nb = nlpmod.NW + nlpmod.NX
    # new step 0 is old step 2 (whole): its gap multipliers and its input bounds' multipliers
    gap = slice(0, nlpmod.NX)
    assert np.allclose(sh.lam_g0[gap], st.lam_g[2 * nlpmod.NX:3 * nlpmod.NX])
    assert np.allclose(sh.lam_x0[:nb], st.lam_x[2 * nb:3 * nb])
    # the last planning step is the old last one, unsplit: its delta bound multiplier is kept
    ns = LAY.n_steps
    assert sh.lam_x0[nb * ns + LAY.n_plan - 1] == pytest.approx(st.lam_x[nb * ns + LAY.n_plan - 1])


def test_a_planning_step_too_short_to_cut_gives_an_approximate_start_on_the_same_path():
    st, W, X, taus = _solution([0.3, 1.0, 0.8, 1.1])  # the new control horizon ends 0.2 s into it
    x_now = X[1].copy()
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, x_now, (-0.5, 0.5), 1.0)
    assert sh is not None and not sh.exact
    nW, nX, _, _ = nlpmod.unpack_x(LAY, sh.x0)
    # the end of the plan is where it was (the target constraint holds at the start point)
    assert np.allclose(nX[-1][:3], X[-1][:3], atol=1e-9)
    assert np.all(sh.taus[LAY.n_ctrl:] >= 0.1 - 1e-12)


def test_a_turn_keeps_its_step_and_its_angle_through_the_shift():
    flags = [False] * LAY.n_steps
    flags[LAY.n_ctrl + 1] = True
    st, W, X, taus = _solution([1.0, 0.6, 0.8, 1.1], flags)
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, X[1].copy(), (-0.5, 0.5), 1.0)
    assert sh is not None
    nW, _, _, _ = nlpmod.unpack_x(LAY, sh.x0)
    assert sh.flags.sum() == 1
    k = int(np.nonzero(sh.flags)[0][0])
    assert nW[k, 3] == pytest.approx(0.7)


def test_a_solution_that_ends_inside_the_new_control_horizon_is_not_shifted():
    st, *_ = _solution([0.2, 0.2, 0.2, 0.2])
    assert shift(LAY, st, 10.0 + 3 * DT, DT, 0.1, 3.0, np.zeros(5), (-0.5, 0.5), 1.0) is None


def test_clearance_multipliers_move_with_the_identity_of_their_pair():
    S, K = LAY.n_samples, LAY.k_pairs
    o = _g_blocks(LAY)["clr"][0]
    lam_g = np.zeros(o + S * K)
    old_ids = np.full((S, K), -1)
    old_ids[3] = (7, 9)
    lam_g[o + 3 * K:o + 4 * K] = (0.5, 0.25)
    new_ids = np.full((S, K), -1)
    new_ids[1] = (9, 11)  # sample 1 is where old sample 3 was; pair 9 moved to slot 0
    smap = np.arange(S)
    smap[1] = 3
    out = carry_clearance(LAY, lam_g, old_ids, new_ids, smap)
    assert out[o + 1 * K] == 0.25 and out[o + 1 * K + 1] == 0.0
    assert np.count_nonzero(out[o:]) == 1


def test_a_turn_whose_start_falls_inside_a_control_step_moves_to_the_next_step_boundary():
    flags = [False] * LAY.n_steps
    flags[LAY.n_ctrl + 1] = True
    st, W, X, taus = _solution([0.3, 0.6, 0.8, 1.1], flags)  # the turn starts 0.05 s into new step 3
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, X[1].copy(), (-0.5, 0.5), 1.0)
    assert sh is not None and not sh.exact
    nW, _, _, _ = nlpmod.unpack_x(LAY, sh.x0)
    assert sh.flags.sum() == 1 and int(np.nonzero(sh.flags)[0][0]) == LAY.n_ctrl
    assert nW[LAY.n_ctrl, 3] == pytest.approx(0.7) and nW[LAY.n_ctrl, 1] == 0.0


def test_a_short_turn_step_that_starts_on_a_new_control_boundary_keeps_its_turn():
    # the turn is the first planning step and shorter than dt: a shift by whole control steps puts
    # its start exactly on a new control boundary (tight-corner's replan at 6 s dropped it)
    flags = [False] * LAY.n_steps
    flags[LAY.n_ctrl] = True
    st, W, X, taus = _solution([0.1, 0.6, 0.8, 1.1], flags)
    sh = shift(LAY, st, 10.0 + 2 * DT, DT, 0.1, 3.0, X[1].copy(), (-0.5, 0.5), 1.0)
    assert sh is not None and not sh.exact
    nW, nX, _, _ = nlpmod.unpack_x(LAY, sh.x0)
    k = LAY.n_ctrl - 2
    assert sh.flags.sum() == 1 and bool(sh.flags[k])
    assert nW[k, 3] == pytest.approx(0.7) and nW[k, 1] == 0.0 and nW[k, 2] == 0.0
    # the pivot puts the leader where the old turn did, and the inputs stay within their bounds
    np.testing.assert_allclose(nX[k, :2], X[LAY.n_ctrl, :2], atol=1e-9)
    assert np.all(nW[:, 1] <= 1.0 + 1e-12)
