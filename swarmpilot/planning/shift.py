"""Exact receding-horizon shift of a solved NLP: primal and multipliers on the previous step grid.

The previous solution, cut at the new control boundaries now + i dt (i = 0..N), keeps its planning
steps: a step that a new boundary falls inside is split into pieces with the same constant inputs
(the motion is unchanged, only the bookkeeping), executed steps are dropped, and the step count is
restored by halving the longest moves. The result is the same trajectory, so the previous optimum
is (nearly) optimal again and an interior-point solver warm-started there with its multipliers
needs a few iterations instead of the twenty-odd that a re-gridded guess costs. Where a step
shorter than the piece that has to be cut from it makes an exact cut impossible, the pieces are
approximated (the state from the previous trajectory, the inputs of the step it mostly lies in):
a slightly infeasible start that the solver repairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmpilot.formation.mathutil import sinc_unnormalised
from swarmpilot.planning import nlp as nlpmod
from swarmpilot.planning.guess import Step, chase

_EPS_S = 1e-6


@dataclass(frozen=True)
class SolverState:
    """What the next replan needs to restart the solver where this one ended (opaque to callers).

    key: the NLP cache key it was solved with (layout and build settings).
    t0_s: the replan time of the solution.  r_mig_m: migration radius of its shape, m.
    x, lam_x, lam_g: primal solution and multipliers (CasADi sign convention).
    flags: (N+M,) turn steps.  pair_ids: (S, K) identity of each clearance pair (follower and
    obstacle), -1 for an unused slot, so multipliers follow their pair when the selection changes.
    end_time_s: end of its trajectory (a plan whose trajectory was edited does not match).
    """

    key: tuple
    t0_s: float
    r_mig_m: float
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    flags: np.ndarray
    pair_ids: np.ndarray
    end_time_s: float
    p: np.ndarray | None = None  # the parameter vector it was solved with (x0 = its first 4)


@dataclass(frozen=True)
class Shifted:
    """The shifted start: primal x0 (the new problem's layout), multipliers, turn flags, and
    the step durations; exact is False when some piece had to be approximated. The clearance
    multipliers in lam_g0 are still the old ones: carry_clearance moves them onto the new pairs
    (pair_ids: the old pairs, sample_map: the old sample nearest to each new one)."""

    x0: np.ndarray
    lam_x0: np.ndarray
    lam_g0: np.ndarray
    flags: np.ndarray
    taus: np.ndarray
    exact: bool
    pair_ids: np.ndarray
    sample_map: np.ndarray


def _advance(state: np.ndarray, w: np.ndarray, tau: float, r_mig: float, turn: bool) -> np.ndarray:
    """State [x, y, z, phi, A] after a step (its turn first when `turn`), the NLP's model."""
    x, y, z, phi, A = (float(v) for v in state)
    vv, vh, om, al = (float(v) for v in w)
    if turn and al != 0.0:
        psi = phi + al
        x += r_mig * (math.cos(psi) - math.cos(phi))
        y += r_mig * (math.sin(psi) - math.sin(phi))
        phi, A = psi, A + al
    half = 0.5 * om * tau
    chord = vh * tau * float(sinc_unnormalised(half))
    return np.array([x + chord * math.cos(phi + half), y + chord * math.sin(phi + half), z + vv * tau,
                     phi + om * tau, A])


def _g_blocks(lay: nlpmod.Layout) -> dict[str, tuple[int, int]]:
    """Offsets of the constraint groups in g (the order nlp.build appends them)."""
    ns = lay.n_steps
    blocks = {"gap": (0, nlpmod.NX), "cin": (nlpmod.NX * ns, 2), "cacc": ((nlpmod.NX + 2) * ns, 2)}
    tgt = (nlpmod.NX + 4) * ns
    if lay.curv:
        blocks["ccurv"] = (tgt, 4)
        tgt += 4 * ns
    return {**blocks, "tgt": (tgt, 1), "clr": (tgt + 1, lay.k_pairs)}


def shift(lay: nlpmod.Layout, st: SolverState, now_s: float, dt_s: float, delta_min_s: float,
          delta_max_s: float, x0_state: np.ndarray, v_v_bounds: tuple[float, float],
          v_h_max: float) -> Shifted | None:
    """The solution in `st` shifted to now_s on lay's grid (N steps of dt_s, then M planning steps),
    or None when it cannot be (its trajectory ends inside the new control horizon, now_s outside it).

    x0_state: the state [x, y, z, phi, A] at now_s (the leader now; A in the old solution's frame,
    re-based to 0).
    """
    nb = nlpmod.NW + nlpmod.NX
    ns = lay.n_steps
    if len(st.x) != lay.n_x or len(st.lam_g) != _g_blocks(lay)["clr"][0] + lay.n_samples * lay.k_pairs:
        return None
    W, X, delta, lam = nlpmod.unpack_x(lay, st.x)
    taus = np.concatenate([np.full(lay.n_ctrl, dt_s), delta])
    T = st.t0_s + np.concatenate([[0.0], np.cumsum(taus)])  # old boundaries
    if not (st.t0_s - _EPS_S <= now_s and T[-1] > now_s + lay.n_ctrl * dt_s + delta_min_s):
        return None
    k_now = int(np.clip(np.searchsorted(T, now_s, side="right") - 1, 0, ns - 1))
    base = np.asarray(x0_state, float).copy()
    A0 = base[4]
    # pieces [start, end, source step, carries the source's start (its turn), approximate]
    pieces: list[list] = []
    exact = True
    pending = -1  # a turn whose start fell inside an approximate piece: the next piece makes it

    def step_of(t: float) -> int:
        return int(np.clip(np.searchsorted(T, t + _EPS_S, side="right") - 1, 0, ns - 1))

    # new control steps
    for i in range(lay.n_ctrl):
        a, b = now_s + i * dt_s, now_s + (i + 1) * dt_s
        ka, kb = step_of(a), step_of(b - 2 * _EPS_S)
        if pending >= 0:
            pieces.append([a, b, pending, True, True])
            pending = -1
            continue
        if ka == kb:
            pieces.append([a, b, ka, abs(a - T[ka]) < _EPS_S, False])
            continue
        # an old boundary inside a control step: no exact cut; the inputs of the step it mostly
        # lies in (those before a turn, which moves to the next piece)
        exact = False
        turns_in = [j for j in range(ka + 1, kb + 1) if st.flags[j]]
        if st.flags[ka] and abs(a - T[ka]) < _EPS_S:
            # a turn step shorter than dt that starts on this boundary (a turn in the first planning
            # step lands on a control boundary of every shift by whole dt): this piece makes the turn
            # and stands for dt. It used to take the inputs of the step after, which dropped the turn
            # and chased the pivoted position in one arc (tight-corner, c1 75, the replan at 6 s:
            # v_h 1.5, omega 11; infeasible, and every later replan held at the wall)
            if turns_in:
                return None
            pieces.append([a, b, ka, True, True])
            continue
        if len(turns_in) > 1:
            return None
        src = ka if turns_in else step_of(0.5 * (a + b))
        pending = turns_in[0] if turns_in else -1
        pieces.append([a, b, src, src == ka and abs(a - T[ka]) < _EPS_S, True])
    # planning steps: the rest of the old steps from the end of the new control horizon
    c = now_s + lay.n_ctrl * dt_s
    k = step_of(c)
    plan: list[list] = []
    if pending >= 0:
        k = pending
        plan.append([c, max(T[k + 1], c + delta_min_s), k, True, True])
    elif T[k + 1] - c >= delta_min_s - _EPS_S:
        plan.append([c, T[k + 1], k, abs(c - T[k]) < _EPS_S, False])
    elif k + 1 < ns:  # too short to be a planning step: absorbed by the next one
        exact = False
        k += 1
        plan.append([c, T[k + 1], k, True, True])
    else:
        return None
    for j in range(k + 1, ns):
        plan.append([T[j], T[j + 1], j, True, False])
    while len(plan) < lay.n_plan:  # halve the longest move (exact: same inputs in both halves)
        moves = [q for q, pc in enumerate(plan) if not (st.flags[pc[2]] and pc[3]) and not pc[4]]
        if not moves:
            return None
        q = max(moves, key=lambda m: plan[m][1] - plan[m][0])
        s0, s1, src, at0, _ = plan[q]
        if s1 - s0 < 2 * delta_min_s:
            return None
        mid = 0.5 * (s0 + s1)
        plan[q:q + 1] = [[s0, mid, src, at0, False], [mid, s1, src, False, False]]
    if len(plan) > lay.n_plan:
        return None
    pieces += plan

    # primal: inputs of the source (the turn only on the piece that carries its start), states
    # advanced exactly; an approximate piece chases the old trajectory's position at its end
    nW = np.zeros((ns, nlpmod.NW))
    nX = np.zeros((ns, nlpmod.NX))
    nflags = np.zeros(ns, dtype=bool)
    ntaus = np.array([pc[1] - pc[0] for pc in pieces])
    prev = base
    for i, (a, b, src, at0, approx) in enumerate(pieces):
        w = W[src].copy()
        turn = bool(st.flags[src]) and at0
        if not turn:
            w[3] = 0.0
        nflags[i] = turn
        if i >= lay.n_ctrl:
            ntaus[i] = float(np.clip(ntaus[i], delta_min_s, delta_max_s))
        if approx:
            if turn:
                step = Step(True, ntaus[i], heading_out_rad=float(X[src][3]))
            elif i + 1 < ns and pieces[i + 1][4] and pieces[i + 1][3] and st.flags[pieces[i + 1][2]]:
                # the turn moved to the next piece: stop where it started (before its pivot)
                step = Step(False, ntaus[i], target_m=X[pieces[i + 1][2] - 1][:3])
            else:
                step = Step(False, ntaus[i], target_m=state_at_traj(W, X, T, st, b, base, now_s, k_now)[:3])
            cw, _t, _f, cx = chase([step], prev[:3], float(prev[3]), st.r_mig_m, v_v_bounds, v_h_max)
            w = cw[0]
            nxt = cx[0].copy()
            nxt[4] += prev[4]
        elif abs(b - T[src + 1]) < _EPS_S:
            nxt = X[src].copy()  # an old variable: exactly the old state
        else:
            nxt = _advance(prev, w, b - a, st.r_mig_m, turn)
        nW[i] = w
        nX[i] = nxt
        prev = nxt
    nX[:, 4] -= A0
    x0 = nlpmod.pack_x(lay, nW, nX, ntaus[lay.n_ctrl:], float(lam))

    # multipliers
    lam_x0 = np.zeros(lay.n_x)
    lam_g0 = np.zeros(len(st.lam_g))
    olx = st.lam_x
    gb = _g_blocks(lay)
    for i, (a, b, src, at0, _approx) in enumerate(pieces):
        r = (b - a) / max(taus[src], 1e-9)
        whole = at0 and abs(b - T[src + 1]) < _EPS_S
        lam_x0[nb * i:nb * i + nlpmod.NW] = olx[nb * src:nb * src + nlpmod.NW] * r
        lam_x0[nb * i + nlpmod.NW:nb * (i + 1)] = olx[nb * src + nlpmod.NW:nb * (src + 1)]
        if i >= lay.n_ctrl and src >= lay.n_ctrl and whole:
            lam_x0[nb * ns + i - lay.n_ctrl] = olx[nb * ns + src - lay.n_ctrl]
        for name, scale in (("gap", 1.0), ("cin", r)):
            o, w_ = gb[name]
            lam_g0[o + w_ * i:o + w_ * (i + 1)] = st.lam_g[o + w_ * src:o + w_ * (src + 1)] * scale
        if at0:
            for name in [n for n in ("cacc", "ccurv") if n in gb]:  # C_curv only when built
                o, w_ = gb[name]
                lam_g0[o + w_ * i:o + w_ * (i + 1)] = st.lam_g[o + w_ * src:o + w_ * (src + 1)]
    lam_x0[-1] = olx[-1]
    o, _ = gb["tgt"]
    lam_g0[o] = st.lam_g[o]
    o, _ = gb["clr"]
    lam_g0[o:] = st.lam_g[o:]
    old_t = _sample_times(lay, taus, st.t0_s)
    new_t = _sample_times(lay, ntaus, now_s)
    smap = np.argmin(np.abs(old_t[None, :] - new_t[:, None]), axis=1)
    return Shifted(x0, lam_x0, lam_g0, nflags, ntaus, exact, st.pair_ids, smap)


def carry_clearance(lay: nlpmod.Layout, lam_g: np.ndarray, old_ids: np.ndarray | None, new_ids: np.ndarray,
                    sample_map: np.ndarray | None = None) -> np.ndarray:
    """lam_g with its clearance multipliers moved from the old pairs to the new ones: new pair
    (s, k) takes the multiplier of the pair with the same identity at old sample sample_map[s]
    (default: s), 0 when that sample had no such pair."""
    o, K = _g_blocks(lay)["clr"]
    out = np.asarray(lam_g, float).copy()
    if old_ids is None:
        out[o:] = 0.0
        return out
    old_l = out[o:].reshape(-1, K)
    smap = np.arange(len(new_ids)) if sample_map is None else sample_map
    src = old_ids[smap]                                               # (S, K) old ids per new sample
    match = (new_ids[:, :, None] == src[:, None, :]) & (new_ids[:, :, None] >= 0)  # (S, K, K)
    vals = old_l[smap]                                                # (S, K)
    new_l = np.where(match.any(axis=2), np.take_along_axis(vals, match.argmax(axis=2), axis=1), 0.0)
    out[o:] = new_l.reshape(-1)
    return out



def state_at_traj(W, X, T, st: SolverState, t: float, base: np.ndarray, now_s: float,
                  k_now: int) -> np.ndarray:
    """The old solution's state at time t >= now_s, advanced exactly within its step from the
    step's start state (the given state at now_s for the step that contains now_s)."""
    ns = len(W)
    k = int(np.clip(np.searchsorted(T, t - _EPS_S, side="right") - 1, 0, ns - 1))
    if k == k_now:
        start, t_start, turn = base, now_s, bool(st.flags[k]) and abs(now_s - T[k]) < _EPS_S
    else:
        start, t_start, turn = X[k - 1], T[k], bool(st.flags[k])
    if abs(t - T[k + 1]) < _EPS_S:
        return X[k].copy()
    return _advance(start, W[k], t - t_start, st.r_mig_m, turn)


def state_at_time(lay: nlpmod.Layout, st: SolverState, t: float, dt_s: float) -> np.ndarray | None:
    """The state [x, y, z, phi, A] of the solution in st at absolute time t (exact arcs from its
    start state, the x0 it was solved from), or None outside it or without its parameters."""
    if st.p is None:
        return None
    W, X, delta, _lam = nlpmod.unpack_x(lay, st.x)
    taus = np.concatenate([np.full(lay.n_ctrl, dt_s), delta])
    T = st.t0_s + np.concatenate([[0.0], np.cumsum(taus)])
    if not (T[0] - _EPS_S <= t <= T[-1] + _EPS_S):
        return None
    k = int(np.clip(np.searchsorted(T, t, side="right") - 1, 0, lay.n_steps - 1))
    start = np.array([*st.p[0:4], 0.0]) if k == 0 else X[k - 1]
    return _advance(start, W[k], t - T[k], st.r_mig_m, bool(st.flags[k]))


def _sample_times(lay: nlpmod.Layout, taus: np.ndarray, t0: float) -> np.ndarray:
    """(S,) absolute times of the clearance samples for step durations taus."""
    step_ids, fracs = lay.sample_steps()
    starts = t0 + np.concatenate([[0.0], np.cumsum(taus)])[:-1]
    return starts[step_ids] + fracs * taus[step_ids]
