"""The MPC's nonlinear program (DESIGN 5) with a fixed structure: patterns and obstacles are data.

Decision vector x = [w_1, X_1, .., w_{N+M}, X_{N+M}, delta_{N+1} .. delta_{N+M}, lambda] with inputs
w_k = [v_v, v_h, omega, alpha] and states X_k = [x, y, z, phi, A] after step k (multiple shooting;
A is the cumulative turn). The turn pattern enters only through the variable bounds (a turn step has
v_h = omega = 0 and free alpha; every other step has alpha = 0), and the (follower, obstacle) pairs
nearest to each clearance sample enter as parameters (the follower's body offset, the obstacle's
faces), so one solver serves every replan of a mission.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from swarmpilot.planning.model import arc, smooth_segment_distance, turn

_log = logging.getLogger(__name__)

#: A padded face: zero normal, slack -1e3, contributes exp(-huge) = 0 to the log-sum-exp.
PAD_OFFSET = 1.0e3
#: An unused obstacle slot: one face with slack +1e3 (distance 1 km), inactive everywhere.
FAR_OFFSET = -1.0e3
#: Constraint relaxation for pairs that are not active (the follower never reaches the sample), m.
RELAX_M = 10.0
#: Slacks of C_curv: of its cross form, m^2/s^2 (a curvature step of 1e-4 / (v v') more), and of its
#: form after a stop, rad/s (1e-4 / v). The cross form is zero on both sides where both speeds are
#: zero (into and out of a turn); its slack keeps those rows strictly feasible.
CURV_EPS = 1e-4
CURV_REST_EPS = 1e-4
#: Inputs per step, states per step.
NW, NX = 4, 5


@dataclass(frozen=True)
class Layout:
    """Sizes that fix the NLP structure (one solver per layout)."""

    n_ctrl: int       # N: control steps of dt
    n_plan: int       # M: planning steps of variable delta
    n_fol: int        # followers (only for bookkeeping: pairs carry the follower as data)
    n_sub: int        # clearance samples per planning step (control steps have one, at their end)
    k_pairs: int      # (follower, obstacle) pairs checked per sample
    n_faces: int      # faces per obstacle slot (padded)
    curv: bool = False  # C_curv, the curvature-step bound (PlannerParams.slot_speed_step_max_m_s set)

    @property
    def n_steps(self) -> int:
        return self.n_ctrl + self.n_plan

    @property
    def n_samples(self) -> int:
        return self.n_ctrl + self.n_plan * self.n_sub

    @property
    def n_x(self) -> int:
        return (NW + NX) * self.n_steps + self.n_plan + 1

    def sample_steps(self) -> tuple[np.ndarray, np.ndarray]:
        """(S,) step index and (S,) fraction of the step at which each clearance sample sits."""
        steps = list(range(self.n_ctrl))
        frac = [1.0] * self.n_ctrl
        for j in range(self.n_plan):
            for i in range(self.n_sub):
                steps.append(self.n_ctrl + j)
                frac.append((i + 1) / self.n_sub)
        return np.array(steps), np.array(frac)


def param_sizes(lay: Layout) -> list[tuple[str, int]]:
    """Parameter vector layout: (name, size), in order."""
    sk = lay.n_samples * lay.k_pairs
    return [
        ("x0", 4), ("v_now", 1), ("r_mig", 1), ("r_min", 1), ("a_max", 1), ("dt", 1),
        ("target", 3), ("r_target", 1), ("r_a", 1), ("r_s", 1), ("w_obs", 1), ("c_osc", 1),
        ("w_omega", 1), ("w_lam", 1),
        ("pair_fol", sk * 3),                   # per pair: follower body offset (o_x, o_y) and h
        ("pair_obs", sk * lay.n_faces * 4),     # per pair: F faces [nx ny nz b]
        ("pair_act", sk), ("seg_on", lay.n_samples),
        ("pair_ref", sk),                       # per pair: the face slack the log-sum-exp is centred on
        ("turn_on", lay.n_steps),               # per step: 1 for a turn step (C_acc into it uses dt)
        ("om_now", 1),                          # the leader's turn rate now (C_curv into step 0), rad/s
        ("dkappa", lay.n_steps),                # per step: largest curvature step into it (C_curv), 1/m
        ("restart_on", lay.n_steps),            # per step: 1 where the path restarts straight before it
        ("g_rest", 1),                          # C_curv after a stop: 2 v_h_max / (R_min (a_max dt)^2), s/m^2
    ]


def pack_params(lay: Layout, values: dict[str, Any]) -> np.ndarray:
    out = []
    for name, size in param_sizes(lay):
        v = np.asarray(values[name], dtype=float).reshape(-1)
        if v.size != size:
            raise ValueError(f"parameter {name}: expected {size} values, got {v.size}")
        out.append(v)
    return np.concatenate(out)


@dataclass
class Nlp:
    """The built problem: the solver and helper functions for one layout."""

    layout: Layout
    solver: ca.Function
    lbg: np.ndarray
    ubg: np.ndarray
    traj_fn: ca.Function   # (x, p) -> (states (5, N+M+1), sample positions (3, S), headings, A)
    cost_fn: ca.Function   # (x, p) -> [total, obstacle, time, oscillation, lambda]
    solver_name: str
    build_time_s: float = 0.0
    #: the same problem with a solver tuned for a start at a (shifted) solution and its multipliers
    #: (IPOPT warm_start_init_point, small barrier); None for the other plugins
    warm_solver: ca.Function | None = None


def unpack_x(lay: Layout, x):
    """x -> (W (N+M) x 4 inputs, X (N+M) x 5 states after each step, delta (M,), lambda)."""
    ns = lay.n_steps
    nb = NW + NX
    blk = x[:nb * ns]
    if isinstance(x, np.ndarray):
        b = blk.reshape(ns, nb)
        return b[:, :NW], b[:, NW:], x[nb * ns:nb * ns + lay.n_plan], x[nb * ns + lay.n_plan]
    W = [blk[nb * k:nb * k + NW] for k in range(ns)]
    X = [blk[nb * k + NW:nb * (k + 1)] for k in range(ns)]
    return W, X, x[nb * ns:nb * ns + lay.n_plan], x[nb * ns + lay.n_plan]


def pack_x(lay: Layout, W: np.ndarray, X: np.ndarray, delta: np.ndarray, lam: float) -> np.ndarray:
    return np.concatenate([np.hstack([W, X]).reshape(-1), np.asarray(delta, float), [float(lam)]])


def solver_options(solver: str, max_iter: int, extra: dict | None = None) -> dict[str, Any]:
    """Plugin options: quiet, tuned for warm starts from a nearby guess (small initial barrier)."""
    if solver == "ipopt":
        base: dict[str, Any] = {
            "expand": True, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 3, "ipopt.mu_strategy": "adaptive", "ipopt.linear_solver": "mumps",
        }
    else:
        base = {"expand": True, "print_time": False, "qpsol": "qrqp", "max_iter": max_iter,
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                "error_on_fail": False}
        if solver == "sqpmethod":
            base.update({"print_header": False, "print_iteration": False})
    base.update(extra or {})
    return base


#: Largest constraint violation a warm solve may end with (m or m^2; the executed trajectory is
#: re-checked exactly anyway: C_inputs, C_acc and the target to 1e-3, clearance by GJK).
WARM_VIOL_TOL = 1e-3
#: IPOPT options of the warm solver: start at the given point and multipliers (pushed off the bounds
#: by little) with a small barrier, so that a shifted optimum converges in a few iterations.
WARM_IPOPT: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_slack_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
    # mu_init 1e-4 took 11-13 % fewer iterations in replayed corridor/office re-solves, but in closed
    # loop it changed corridor's c1 = 0 plan from three migrations to none (simulate --c1 0 --seed 1)
    "ipopt.mu_init": 1e-5, "ipopt.mu_strategy": "monotone", "ipopt.tol": 1e-3,
    # stop once the objective stalls (relative change < 3e-4) at a point feasible to WARM_VIOL_TOL:
    # the shifted problem differs a little from the last one (samples, pairs), and chasing the last
    # 0.1-0.5 % of cost costs 10-20 iterations; the next replan continues from here
    "ipopt.acceptable_tol": 1.0, "ipopt.acceptable_obj_change_tol": 3e-4, "ipopt.acceptable_iter": 1,
    "ipopt.acceptable_constr_viol_tol": WARM_VIOL_TOL,
    # MUMPS' scaling analysis is a third of a short solve and changes nothing measurable near a
    # solution (same iterations on the corridor)
    "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
}


#: How the clearance pairs enter the NLP: "map" (one small casadi.Function per kind of clearance
#: sample for its K pairs, its value, gradient and Hessian evaluated for all samples through
#: Function.map and compiled with the C compiler; IPOPT gets the assembled derivatives) or "inline"
#: (every pair expanded into one SX graph, whose exact Hessian took 2.9 ms per evaluation on the
#: corridor against 0.44). Both give the same values and derivatives (to rounding); "map" applies
#: to IPOPT only (the other plugins always inline).
PAIR_MODE = "map"
#: Where compiled pair functions are cached (keyed by a hash of their C code).
JIT_CACHE_ENV = "SWARMPILOT_JIT_CACHE"
#: C compiler flags: -O1 compiles the pair functions in ~5 s of CPU (once per layout: cached) and
#: evaluates them as fast as -O2 here.
JIT_CFLAGS = ("-O1", "-fPIC", "-shared")


def build(lay: Layout, beta: float, solver: str = "ipopt", opts: dict | None = None,
          warm_opts: dict | None = None, pairs: str | None = None) -> Nlp:
    """Build the multiple-shooting NLP for `lay` with a CasADi plugin (ipopt, sqpmethod, ...).

    The gap constraints X_{k+1} - F(X_k, w_k) = 0 keep every clearance term a function of one step,
    so the Jacobian and the Hessian of the Lagrangian stay sparse and cheap. pairs: PAIR_MODE if None.
    """
    import time

    t_build = time.perf_counter()
    mode = PAIR_MODE if pairs is None else pairs
    if mode not in ("map", "inline"):
        raise ValueError(f"pairs must be 'map' or 'inline', not {mode!r}")
    if solver != "ipopt":
        mode = "inline"
    core = _Core(lay)
    if mode == "inline":
        obs_cost, g_pairs = core.inline_pairs(beta)
        f = obs_cost + core.time_cost + core.osc + core.lam_cost
        nlp = {"x": core.x, "p": core.p, "f": f, "g": ca.vertcat(*core.g, *g_pairs)}
        if solver == "none":  # the symbolic problem only (size studies, tests)
            return nlp  # type: ignore[return-value]
        extra: dict[str, Any] = {}
        cost_fn = ca.Function("cost", [core.x, core.p],
                              [ca.vertcat(f, obs_cost, core.time_cost, core.osc, core.lam_cost)])
    else:
        nlp, extra, cost_fn = _MappedPairs(core, beta).problem()
    lbg = np.array(core.lbg + [-np.inf] * lay.n_samples * lay.k_pairs)
    ubg = np.array(core.ubg + [0.0] * lay.n_samples * lay.k_pairs)
    base_opts = dict(opts or solver_options(solver, 200))
    if mode == "map":
        base_opts["expand"] = False  # the compiled pair functions cannot be expanded to SX
    slv = ca.nlpsol("mpc", solver, nlp, {**base_opts, **extra})
    warm = None
    if solver == "ipopt":
        warm = ca.nlpsol("mpc_warm", solver, nlp, {**base_opts, **WARM_IPOPT, **(warm_opts or {}), **extra})
    samples = core.samples
    traj_fn = ca.Function("traj", [core.x, core.p],
                          [ca.horzcat(*core.states), ca.horzcat(*[s[0] for s in samples]),
                           ca.vertcat(*[s[1] for s in samples]), ca.vertcat(*[s[2] for s in samples])])
    return Nlp(lay, slv, lbg, ubg, traj_fn, cost_fn, solver, time.perf_counter() - t_build, warm)


class _Core:
    """Everything of the NLP but the clearance pairs, in SX: dynamics, input, acceleration and target
    constraints, time, oscillation and shape costs, and the clearance samples."""

    def __init__(self, lay: Layout):
        self.lay = lay
        x = self.x = ca.SX.sym("x", lay.n_x)
        sizes = param_sizes(lay)
        p = self.p = ca.SX.sym("p", sum(s for _, s in sizes))
        P: dict[str, ca.SX] = {}
        self.p_off: dict[str, int] = {}
        off = 0
        for name, size in sizes:
            P[name] = p[off:off + size]
            self.p_off[name] = off
            off += size
        self.P = P
        W, X, delta, lam = unpack_x(lay, x)
        self.lam = lam
        taus = [P["dt"][0]] * lay.n_ctrl + [delta[j] for j in range(lay.n_plan)]
        r_mig = P["r_mig"][0]
        g: list[ca.SX] = []
        lbg: list[float] = []
        ubg: list[float] = []

        def leq(expr):  # expr <= 0
            g.append(expr)
            lbg.append(-np.inf)
            ubg.append(0.0)

        prev_state = ca.vertcat(P["x0"], 0)
        states = [prev_state]
        samples: list[tuple[ca.SX, ca.SX, ca.SX]] = []  # (leader position, heading, cumulative turn)
        step_ids, fracs = lay.sample_steps()
        self.step_ids, self.fracs = step_ids, fracs
        for k in range(lay.n_steps):
            vv, vh, om, al = W[k][0], W[k][1], W[k][2], W[k][3]
            pos, phi, A = prev_state[0:3], prev_state[3], prev_state[4]
            pos_t, phi_t = turn(pos, phi, al, r_mig)
            A_t = A + al
            for si in np.nonzero(step_ids == k)[0]:
                if fracs[si] < 1.0:
                    sp, sphi = arc(pos_t, phi_t, vh, vv, om, taus[k] * float(fracs[si]))
                    samples.append((sp, sphi, A_t))
                else:
                    samples.append((X[k][0:3], X[k][3], X[k][4]))  # the step's end state
            pos_e, phi_e = arc(pos_t, phi_t, vh, vv, om, taus[k])
            g.append(X[k] - ca.vertcat(pos_e, phi_e, A_t))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            prev_state = X[k]
            states.append(X[k])

        # C_inputs: |omega| <= v_h / R_min (the other input bounds are variable bounds).
        for k in range(lay.n_steps):
            leq(W[k][2] * P["r_min"][0] - W[k][1])
            leq(-W[k][2] * P["r_min"][0] - W[k][1])
        # C_acc with the corrected indexing: the change into step k is bounded by a_max * tau_k. Into a
        # turn step it is bounded by a_max * dt: the leader stands still during the turn, so a long turn
        # step would otherwise let it stop dead from up to a_max * delta_max, and the followers
        # overshot their stopped slots (towards the corner's wall) by their braking distance.
        prev = P["v_now"][0]
        for k in range(lay.n_steps):
            dv = W[k][1] - prev
            on = P["turn_on"][k]
            tau_acc = on * P["dt"][0] + (1 - on) * taus[k]
            leq(dv - P["a_max"][0] * tau_acc)
            leq(-dv - P["a_max"][0] * tau_acc)
            prev = W[k][1]
        # C_curv: a follower at lateral offset q moves at v (1 - q kappa), so a step in the path's
        # curvature kappa = omega / v_h is a step in its slot's speed, by up to v_h_max q dkappa when
        # it gets there, which no vehicle can follow (Table I: two followers met at 0.29 m after an
        # omega step). The planner sets dkappa = slot_speed_step_max / (q_max v_h_max) per step, the
        # bound is on lambda kappa.
        # Written without the division: lambda |omega_k v_{k-1} - omega_{k-1} v_k| <= dkappa v_k v_{k-1}.
        # That says nothing after a stop (v_{k-1} = 0): there the path restarts (after a turn, from
        # rest) or goes on as it was, so lambda |omega_k| <= dkappa v_k + g_rest v_{k-1}^2, where
        # g_rest v_{k-1}^2 makes it vacuous from a control step's speed change a_max dt on (restart_on:
        # the path restarts straight before step k, the second term is off). Quadratic, so that
        # creeping steps (mm/s) cannot carry a curvature into the next one.
        if lay.curv:
            prev_v, prev_om = P["v_now"][0], P["om_now"][0]
            g_stop = P["g_rest"][0]
            for k in range(lay.n_steps):
                vh, om, dk, rs = W[k][1], W[k][2], P["dkappa"][k], P["restart_on"][k]
                cross = lam * (om * prev_v - prev_om * vh)  # the narrowed shape's offsets are lambda q
                leq(cross - dk * vh * prev_v - CURV_EPS)
                leq(-cross - dk * vh * prev_v - CURV_EPS)
                slack = dk * vh + (1 - rs) * g_stop * prev_v * prev_v + CURV_REST_EPS
                leq(lam * om - slack)
                leq(-lam * om - slack)
                prev_v, prev_om = vh, om
        # C_target.
        d_end = states[-1][0:3] - P["target"]
        leq(ca.dot(d_end, d_end) - P["r_target"][0] ** 2)
        self.g, self.lbg, self.ubg = g, lbg, ubg
        self.states, self.samples, self.taus = states, samples, taus

        self.time_cost = ca.sum1(delta)
        osc = ca.SX(0)
        for k in range(lay.n_steps - 1):
            dw = W[k + 1] - W[k]
            osc = osc + dw[0] ** 2 + dw[1] ** 2 + P["w_omega"][0] * dw[2] ** 2
        self.osc = P["c_osc"][0] * osc
        self.lam_cost = P["w_lam"][0] * (1 - lam) ** 2

    def inline_pairs(self, beta: float) -> tuple[ca.SX, list[ca.SX]]:
        """The obstacle cost and the clearance constraints with every pair written out in SX."""
        lay, P, lam = self.lay, self.P, self.lam
        # Clearance: per sample, K (follower, obstacle) pairs chosen outside. The distance is a smooth
        # lower bound over the segment from the follower's point at the previous sample (face slacks
        # are linear along a segment); seg_on = 0 (the first sample after a turn) reduces it to the
        # end point.
        F, K = lay.n_faces, lay.k_pairs
        r_a, r_s = P["r_a"][0], P["r_s"][0]
        g: list[ca.SX] = []
        obs_cost = ca.SX(0)
        prev_s = (P["x0"][0:3], P["x0"][3], ca.SX(0))
        for s, (sp, sphi, sA) in enumerate(self.samples):
            on = P["seg_on"][s]
            k = int(self.step_ids[s])
            wt = sample_time_weight(self.taus[k], P["dt"][0], lay.n_sub if k >= lay.n_ctrl else 1)
            for kk in range(K):
                j = s * K + kk
                q_fol = P["pair_fol"][3 * j:3 * j + 3]
                blk = P["pair_obs"][j * F * 4:(j + 1) * F * 4]
                d, pen = pair_distance((sp, sphi, sA), prev_s, lam, q_fol, on, blk, P["pair_ref"][j],
                                       r_a, r_s, F, beta)
                act = P["pair_act"][j]
                g.append(r_a - d - RELAX_M * (1 - act))
                obs_cost = obs_cost + act * pen * pen * wt
            prev_s = (sp, sphi, sA)
        return P["w_obs"][0] * obs_cost, g


def sample_time_weight(tau, dt, n_in_step: int):
    """The weight of a clearance sample's obstacle penalty: the time it stands for (its step's
    duration over the step's samples) in units of dt, so that clutter costs the same per second in the
    control and in the planning horizon. Summed per sample, a plan that hovered through the dense
    control samples and crossed the clutter in a few long planning steps was cheaper, and the warm MPC
    postponed the crossing replan after replan (Table I's rows went flat from c1 = 50). Control
    samples weigh exactly 1."""
    return tau * (1.0 / n_in_step) / dt


def pair_distance(sample_b, sample_a, lam, fol, seg_on, obs_blk, ref, r_a, r_s, n_faces: int, beta: float):
    """One (follower, obstacle) pair of a clearance sample: (smooth distance, penalty ratio).

    sample_b, sample_a: (leader position, heading, cumulative turn) at the sample and at the one
    before; fol: the follower's body offset (o_x, o_y) and height h; obs_blk: 4 F values [nx ny nz b]
    per face. The penalty ratio's square, times the pair's weight, is its obstacle cost.
    """
    sp, sphi, sA = sample_b
    pp, pphi, pA = sample_a
    left = ca.vertcat(-ca.sin(sphi), ca.cos(sphi), 0)
    left_a = ca.vertcat(-ca.sin(pphi), ca.cos(pphi), 0)
    cb, sb = ca.cos(sA), ca.sin(sA)
    ca_, sa_ = ca.cos(pA), ca.sin(pA)
    ox, oy, h = fol[0], fol[1], fol[2]
    up = ca.vertcat(0, 0, h)
    pt_b = sp + lam * (-sb * ox + cb * oy) * left + up
    pt_a = pp + lam * (-sa_ * ox + ca_ * oy) * left_a + up
    pt_a = seg_on * pt_a + (1 - seg_on) * pt_b
    blk = ca.reshape(obs_blk, 4, n_faces).T  # (F, 4): nx ny nz b
    d = smooth_segment_distance(pt_a, pt_b, blk[:, 0:3], blk[:, 3], beta, ref)
    pen = ca.fmax(r_s - d, 0) / ca.fmax(d - r_a, 0.02)
    return d, pen


#: Local variables z of a sample function: the state before the sample's step (5), its inputs (4)
#: and duration, the state after it (5), lambda. A sample and the one before it depend on these only.
_NZ = 16
#: Sample parameters: seg_on, r_mig, r_a, r_s, fraction of the sample and of the sample before it,
#: dt and the number of samples of the sample's step (its penalty's time weight); then per pair the
#: follower's offset (ox, oy, h), ref and the obstacle block.
_NQ0 = 8


class _MappedPairs:
    """The clearance pairs as one small function per kind of sample, mapped over the samples.

    A sample's K pairs at step k depend on z = [X_{k-1}, w_k, tau_k, X_k, lambda] only: the sample is
    the step's end state ("end") or a fraction of the step's arc ("frac"); the sample before it is
    the step's start ("start", X_{k-1}; x0 for k = 0) or another fraction. One function per (before,
    sample) kind, so the derivatives keep their exact sparsity, and per sample rather than per pair,
    so its K pairs share the sample's arc and its derivatives. IPOPT gets the gradient, the Jacobian
    and the Hessian of the Lagrangian assembled from the samples' local ones (z is 16 values) plus
    the SX derivatives of the rest. The pairs' weights (pair_act) multiply outside the functions.
    """

    def __init__(self, core: _Core, beta: float):
        self.core, self.beta = core, beta
        lay = core.lay
        self.n_x, self.n_p = lay.n_x, core.p.numel()
        nb, ns = NW + NX, lay.n_steps
        po = core.p_off
        F, K = lay.n_faces, lay.k_pairs
        # the gather vector v = [x; p; constants]: constants 0 (A before the first step) and fractions
        consts = [0.0] + sorted({float(f) for f in core.fracs} | {1.0, float(lay.n_sub)})
        c_at = {c: self.n_x + self.n_p + i for i, c in enumerate(consts)}
        self.consts = np.array(consts)
        groups: dict[tuple[str, str], list[tuple[list[int], list[int], list[int]]]] = {}
        for s in range(lay.n_samples):
            k, fb = int(core.step_ids[s]), float(core.fracs[s])
            first = s == 0 or int(core.step_ids[s - 1]) != k
            kind = ("start" if first else "frac", "end" if fb >= 1.0 else "frac")
            fa = 1.0 if first else float(core.fracs[s - 1])
            if k == 0:
                xp = [po["x0"] + i + self.n_x for i in range(4)] + [c_at[0.0]]
            else:
                xp = list(range(nb * (k - 1) + NW, nb * k))
            tau = po["dt"] + self.n_x if k < lay.n_ctrl else nb * ns + (k - lay.n_ctrl)
            z = xp + list(range(nb * k, nb * k + NW)) + [tau] + list(range(nb * k + NW, nb * (k + 1))) \
                + [nb * ns + lay.n_plan]
            q = [i + self.n_x for i in (po["seg_on"] + s, po["r_mig"], po["r_a"], po["r_s"])]
            n_in = float(lay.n_sub if k >= lay.n_ctrl else 1)
            q += [c_at[fb], c_at[fa], po["dt"] + self.n_x, c_at[n_in]]
            js = [s * K + kk for kk in range(K)]
            for j in js:
                q += [i + self.n_x for i in (po["pair_fol"] + 3 * j, po["pair_fol"] + 3 * j + 1,
                                             po["pair_fol"] + 3 * j + 2, po["pair_ref"] + j)]
                q += [po["pair_obs"] + self.n_x + j * 4 * F + i for i in range(4 * F)]
            groups.setdefault(kind, []).append((js, z, q))
        self.groups = groups

    def sample_function(self, kind: tuple[str, str]) -> ca.Function:
        """(z, q) -> (d, pen2), K each: the sample's pairs' distances and time-weighted squared penalty
        ratios (sample_time_weight)."""
        lay, beta = self.core.lay, self.beta
        F, K = lay.n_faces, lay.k_pairs
        nq_pair = 4 + 4 * F
        z = ca.SX.sym("z", _NZ)
        q = ca.SX.sym("q", _NQ0 + K * nq_pair)
        xp, w, tau, xe, lam = z[0:5], z[5:9], z[9], z[10:15], z[15]
        seg_on, r_mig, r_a, r_s, f_b, f_a, dt, n_in = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7]

        def at(which, frac):
            if which == "start":
                return xp[0:3], xp[3], xp[4]
            if which == "end":
                return xe[0:3], xe[3], xe[4]
            pos_t, phi_t = turn(xp[0:3], xp[3], w[3], r_mig)
            sp, sphi = arc(pos_t, phi_t, w[1], w[0], w[2], tau * frac)
            return sp, sphi, xp[4] + w[3]

        sb, sa = at(kind[1], f_b), at(kind[0], f_a)
        wt = tau * (1.0 / n_in) / dt  # sample_time_weight with the step's sample count as data
        ds, pens = [], []
        for kk in range(K):
            qk = q[_NQ0 + kk * nq_pair:_NQ0 + (kk + 1) * nq_pair]
            d, pen = pair_distance(sb, sa, lam, qk[0:3], seg_on, qk[4:], qk[3], r_a, r_s, F, beta)
            ds.append(d)
            pens.append(pen * pen * wt)
        return ca.Function("pairs_" + "_".join(kind), [z, q], [ca.vertcat(*ds), ca.vertcat(*pens)])

    def problem(self):
        core, lay = self.core, self.core.lay
        n_x, n_rest, K = self.n_x, len(core.lbg), lay.k_pairs
        n_pairs = lay.n_samples * K
        x, p = ca.MX.sym("x", n_x), ca.MX.sym("p", self.n_p)
        v = ca.vertcat(x, p, ca.DM(self.consts))
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_rest + n_pairs)
        po = core.p_off
        w_obs, r_a = p[po["w_obs"]], p[po["r_a"]]
        act_p = p[po["pair_act"]:po["pair_act"] + n_pairs]  # each pair's weight in the obstacle cost
        # the rest, SX
        xs, ps = core.x, core.p
        f_rest = core.time_cost + core.osc + core.lam_cost
        g_rest = ca.vertcat(*core.g)
        lf_s, lg_s = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", n_rest)
        rest_f = ca.Function("rest_f", [xs, ps], [f_rest, ca.densify(ca.gradient(f_rest, xs))])
        rest_g = ca.Function("rest_g", [xs, ps], [g_rest, ca.jacobian(g_rest, xs)])
        rest_h = ca.Function("rest_h", [xs, ps, lf_s, lg_s],
                             [ca.triu(ca.hessian(lf_s * f_rest + ca.dot(lg_s, g_rest), xs)[0])])
        rest_c = ca.Function("rest_c", [xs, ps], [core.time_cost, core.osc, core.lam_cost])
        # per kind: values; values and gradients; Hessian, each mapped over the kind's samples
        sx_funs, plan = [], []
        for kind, members in self.groups.items():
            fn = self.sample_function(kind)
            zs, qs = fn.sx_in(0), fn.sx_in(1)
            d, pen2 = fn(zs, qs)
            wd, wp = ca.SX.sym("wd", K), ca.SX.sym("wp", K)
            hz = ca.triu(ca.hessian(ca.dot(wd, d) + ca.dot(wp, pen2), zs)[0])
            n, name = len(members), fn.name()
            ev = ca.Function(name + "_v", [zs, qs], [d, pen2])
            gr = ca.Function(name + "_g", [zs, qs], [d, pen2, ca.densify(ca.jacobian(d, zs).T),
                                                     ca.densify(ca.jacobian(pen2, zs).T)])
            he = ca.Function(name + "_h", [zs, qs, wd, wp], [hz.nz[:]])
            sx_funs += [f.map(f.name() + "_map", "serial", n, [], []) for f in (ev, gr, he)]
            dep = ca.jacobian(ca.vertcat(d, pen2), zs).sparsity()
            deps = [[i for i in range(_NZ) if dep.has_nz(kk, i) or dep.has_nz(K + kk, i)] for kk in range(K)]
            plan.append((name, members, hz.sparsity(), deps))
        fmap = {f.name(): f for f in _compile(sx_funs)}
        order: list[int] = []
        vals, grads, hess_parts = [], [], []
        h_rc, h_cols = [], []  # the Hessian's local nonzeros -> upper triangle of x
        src: dict[tuple[int, int], int] = {}  # (pair, x index) -> position in the stacked gradients
        off_h = off_g = 0
        for name, members, hsp, deps in plan:
            n = len(members)
            js = [j for m in members for j in m[0]]  # sample by sample, its K pairs
            zi = np.array([m[1] for m in members])  # (n, 16) indices into v
            qi = np.array([m[2] for m in members])
            Z = ca.reshape(v[zi.reshape(-1).tolist()], _NZ, n)  # column m: sample m's z
            Q = ca.reshape(v[qi.reshape(-1).tolist()], qi.shape[1], n)
            order += js
            vals.append(fmap[name + "_v_map"](Z, Q))
            grads.append(fmap[name + "_g_map"](Z, Q))
            wd = ca.reshape(-lam_g[[n_rest + j for j in js]], K, n)  # c = r_a - d - ...: -d
            wp = lam_f * w_obs * ca.reshape(act_p[js], K, n)
            hess_parts.append(ca.vec(fmap[name + "_h_map"](Z, Q, wd, wp)))
            hr, hc = hsp.get_triplet()
            for m in range(n):
                for t, (a, b) in enumerate(zip(hr, hc, strict=True)):
                    ga, gb = int(zi[m, a]), int(zi[m, b])
                    if ga < n_x and gb < n_x:
                        h_rc.append((min(ga, gb), max(ga, gb)))
                        h_cols.append(off_h + m * len(hr) + t)
                for kk in range(K):
                    for i in deps[kk]:
                        if zi[m, i] < n_x:
                            src[(js[m * K + kk], int(zi[m, i]))] = off_g + (m * K + kk) * _NZ + i
            off_h += n * len(hr)
            off_g += n * K * _NZ
        perm = np.argsort(np.array(order)).tolist()

        def pair_order(parts):  # (K, n) per kind -> (n_pairs, 1) in pair order
            return ca.vertcat(*[ca.vec(q) for q in parts])[perm]

        def f_and_g(d, pen2):
            return w_obs * ca.dot(act_p, pen2), r_a - d - RELAX_M * (1 - act_p)

        obs_cost, g_pairs = f_and_g(pair_order([a[0] for a in vals]), pair_order([a[1] for a in vals]))
        # values only: an SX function computes all its outputs, used or not
        fr = ca.Function("rest_fv", [xs, ps], [f_rest])(x, p)
        gr_ = ca.Function("rest_gv", [xs, ps], [g_rest])(x, p)
        f = obs_cost + fr
        nlp = {"x": x, "p": p, "f": f, "g": ca.vertcat(gr_, g_pairs)}
        # gradient of f and Jacobian of g: local gradients (16 per pair) scattered into x
        obs2, g_pairs2 = f_and_g(pair_order([a[0] for a in grads]), pair_order([a[1] for a in grads]))
        gd = ca.vertcat(*[ca.vec(a[2]) for a in grads])  # pair by pair, 16 each, in kind order
        gp = ca.vertcat(*[ca.vec(a[3]) for a in grads])
        keys = sorted(src, key=lambda jc: (jc[1], jc[0]))  # column-major order of the Jacobian
        sp_j = ca.Sparsity.triplet(n_pairs, n_x, [k[0] for k in keys], [k[1] for k in keys])
        J_pairs = ca.MX(sp_j, -gd[[src[k] for k in keys]])
        fr2, dfr = rest_f(x, p)
        # d obs / dx = w_obs sum_j act_j dpen2_j/dx: the Jacobian's pattern with pen2's gradients
        pen_jac = ca.MX(sp_j, gp[[src[k] for k in keys]])
        grad = ca.densify(dfr + w_obs * ca.mtimes(pen_jac.T, act_p))
        grad_f = ca.Function("nlp_grad_f", [x, p], [obs2 + fr2, grad])
        g2, jr = rest_g(x, p)
        jac_g = ca.Function("nlp_jac_g", [x, p], [ca.vertcat(g2, g_pairs2), ca.vertcat(jr, J_pairs)])
        # Hessian of the Lagrangian, upper triangle: the rest's plus the samples' local ones
        hkeys = sorted(set(h_rc), key=lambda rc: (rc[1], rc[0]))
        hidx = {rc: i for i, rc in enumerate(hkeys)}
        sp_h = ca.Sparsity.triplet(n_x, n_x, [rc[0] for rc in hkeys], [rc[1] for rc in hkeys])
        S_h = ca.DM(ca.Sparsity.triplet(len(hkeys), off_h, [hidx[rc] for rc in h_rc], h_cols), 1.0)
        H_pairs = ca.MX(sp_h, ca.mtimes(S_h, ca.vertcat(*hess_parts)))
        hess_lag = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g],
                               [rest_h(x, p, lam_f, lam_g[:n_rest]) + H_pairs])
        tc, oc, lc = rest_c(x, p)
        cost_fn = ca.Function("cost", [x, p], [ca.vertcat(f, obs_cost, tc, oc, lc)])
        # calc_*: off, IPOPT's interface would differentiate f and g once more (in MX) for
        # multipliers and values it already has
        extra = {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag, "calc_lam_p": False,
                 "calc_lam_x": False, "calc_f": False, "calc_g": False}
        return nlp, extra, cost_fn


def _jit_cache_dir() -> Path:
    env = os.environ.get(JIT_CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "swarmpilot" / "nlp"


def _compile(funs: list[ca.Function]) -> list[ca.Function]:
    """funs compiled to one shared library (cached by the hash of its C code), or funs themselves
    when that fails (no compiler, a read-only cache): slower, never wrong."""
    try:
        with tempfile.TemporaryDirectory() as tmp:
            gen = ca.CodeGenerator("pairs.c", {"with_header": False})
            for f in funs:
                gen.add(f)
                if f.name().endswith("_v_map"):  # casadi.external finds "jac_<name>": the NLP
                    gen.add(f.jacobian())        # interface builds (never calls) a gradient of f, g
            gen.generate(tmp + os.sep)
            code = Path(tmp, "pairs.c").read_bytes()
        digest = hashlib.sha256(code + " ".join(JIT_CFLAGS).encode()).hexdigest()[:20]
        cache = _jit_cache_dir()
        lib = cache / f"pairs_{digest}.so"
        if not lib.exists():
            cache.mkdir(parents=True, exist_ok=True)
            src = cache / f"pairs_{digest}_{os.getpid()}.c"
            src.write_bytes(code)
            tmp_lib = cache / f"pairs_{digest}_{os.getpid()}.so"
            cc = os.environ.get("CC", "cc")
            try:
                subprocess.run([cc, *JIT_CFLAGS, "-o", str(tmp_lib), str(src), "-lm"], check=True,
                               capture_output=True, timeout=300)
                os.replace(tmp_lib, lib)  # atomic: concurrent builders never load a partial file
            finally:
                src.unlink(missing_ok=True)
                tmp_lib.unlink(missing_ok=True)
        return [ca.external(f.name(), str(lib)) for f in funs]
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        _log.warning("compiling the pair functions failed (%s); using them uncompiled", exc)
        return funs


def obstacle_block(normals: np.ndarray, offsets: np.ndarray, n_faces: int) -> np.ndarray:
    """(n_faces, 4) padded [nx ny nz b] rows of one polytope."""
    out = np.zeros((n_faces, 4))
    out[:, 3] = PAD_OFFSET
    f = len(offsets)
    if f > n_faces:
        raise ValueError(f"obstacle has {f} faces, the layout allows {n_faces}")
    out[:f, 0:3] = normals
    out[:f, 3] = offsets
    return out


def far_block(n_faces: int) -> np.ndarray:
    out = np.zeros((n_faces, 4))
    out[:, 3] = PAD_OFFSET
    out[0, 3] = FAR_OFFSET
    return out
