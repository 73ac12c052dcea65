"""The MPC's nonlinear program (DESIGN 5) with a fixed structure: patterns and obstacles are data.

Decision vector x = [w_1, X_1, .., w_{N+M}, X_{N+M}, delta_{N+1} .. delta_{N+M}, lambda] with inputs
w_k = [v_v, v_h, omega, alpha] and states X_k = [x, y, z, phi, A] after step k (multiple shooting;
A is the cumulative turn). The turn pattern enters only through the variable bounds (a turn step has
v_h = omega = 0 and free alpha; every other step has alpha = 0), and the (follower, obstacle) pairs
nearest to each clearance sample enter as parameters (the follower's body offset, the obstacle's
faces), so one solver serves every replan of a mission.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from swarmpilot.planning.model import arc, smooth_segment_distance, turn

#: A padded face: zero normal, slack -1e3, contributes exp(-huge) = 0 to the log-sum-exp.
PAD_OFFSET = 1.0e3
#: An unused obstacle slot: one face with slack +1e3 (distance 1 km), inactive everywhere.
FAR_OFFSET = -1.0e3
#: Constraint relaxation for pairs that are not active (the follower never reaches the sample), m.
RELAX_M = 10.0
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
    # mu_init 1e-4 rather than 1e-5: the corner re-solves, whose new clearance pairs start with no
    # multiplier, took 13 % fewer iterations on the corridor and 11 % on office (replayed solves,
    # objective within 0.03 %); IPOPT then needs fewer tiny steps near the boundary
    "ipopt.mu_init": 1e-4, "ipopt.mu_strategy": "monotone", "ipopt.tol": 1e-3,
    # stop once the objective stalls (relative change < 3e-4) at a point feasible to WARM_VIOL_TOL:
    # the shifted problem differs a little from the last one (samples, pairs), and chasing the last
    # 0.1-0.5 % of cost costs 10-20 iterations; the next replan continues from here
    "ipopt.acceptable_tol": 1.0, "ipopt.acceptable_obj_change_tol": 3e-4, "ipopt.acceptable_iter": 1,
    "ipopt.acceptable_constr_viol_tol": WARM_VIOL_TOL,
    # MUMPS' scaling analysis is a third of a short solve and changes nothing measurable near a
    # solution (same iterations on the corridor)
    "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
}


def build(lay: Layout, beta: float, solver: str = "ipopt", opts: dict | None = None,
          warm_opts: dict | None = None) -> Nlp:
    """Build the multiple-shooting NLP for `lay` with a CasADi plugin (ipopt, sqpmethod, ...).

    The gap constraints X_{k+1} - F(X_k, w_k) = 0 keep every clearance term a function of one step,
    so the Jacobian and the Hessian of the Lagrangian stay sparse and cheap.
    """
    import time

    t_build = time.perf_counter()
    x = ca.SX.sym("x", lay.n_x)
    sizes = param_sizes(lay)
    p = ca.SX.sym("p", sum(s for _, s in sizes))
    P: dict[str, ca.SX] = {}
    off = 0
    for name, size in sizes:
        P[name] = p[off:off + size]
        off += size

    W, X, delta, lam = unpack_x(lay, x)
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
    # C_target.
    d_end = states[-1][0:3] - P["target"]
    leq(ca.dot(d_end, d_end) - P["r_target"][0] ** 2)

    # Clearance: per sample, K (follower, obstacle) pairs chosen outside. The distance is a smooth
    # lower bound over the segment from the follower's point at the previous sample (face slacks are
    # linear along a segment); seg_on = 0 (the first sample after a turn) reduces it to the end point.
    F, K = lay.n_faces, lay.k_pairs
    r_a, r_s = P["r_a"][0], P["r_s"][0]
    obs_cost = ca.SX(0)
    prev_s = (P["x0"][0:3], P["x0"][3], ca.SX(0))
    for s, (sp, sphi, sA) in enumerate(samples):
        left = ca.vertcat(-ca.sin(sphi), ca.cos(sphi), 0)
        pp, pphi, pA = prev_s
        left_a = ca.vertcat(-ca.sin(pphi), ca.cos(pphi), 0)
        cb, sb = ca.cos(sA), ca.sin(sA)
        ca_, sa_ = ca.cos(pA), ca.sin(pA)
        on = P["seg_on"][s]
        for kk in range(K):
            j = s * K + kk
            ox, oy, h = P["pair_fol"][3 * j], P["pair_fol"][3 * j + 1], P["pair_fol"][3 * j + 2]
            up = ca.vertcat(0, 0, h)
            pt_b = sp + lam * (-sb * ox + cb * oy) * left + up
            pt_a = pp + lam * (-sa_ * ox + ca_ * oy) * left_a + up
            pt_a = on * pt_a + (1 - on) * pt_b
            base = j * F * 4
            blk = ca.reshape(P["pair_obs"][base:base + 4 * F], 4, F).T  # (F, 4): nx ny nz b
            d = smooth_segment_distance(pt_a, pt_b, blk[:, 0:3], blk[:, 3], beta, P["pair_ref"][j])
            act = P["pair_act"][j]
            leq(r_a - d - RELAX_M * (1 - act))
            pen = ca.fmax(r_s - d, 0) / ca.fmax(d - r_a, 0.02)
            obs_cost = obs_cost + act * pen * pen
        prev_s = (sp, sphi, sA)
    obs_cost = P["w_obs"][0] * obs_cost

    time_cost = ca.sum1(delta)
    osc = ca.SX(0)
    for k in range(lay.n_steps - 1):
        dw = W[k + 1] - W[k]
        osc = osc + dw[0] ** 2 + dw[1] ** 2 + P["w_omega"][0] * dw[2] ** 2
    osc = P["c_osc"][0] * osc
    lam_cost = P["w_lam"][0] * (1 - lam) ** 2
    f = obs_cost + time_cost + osc + lam_cost

    nlp = {"x": x, "p": p, "f": f, "g": ca.vertcat(*g)}
    if solver == "none":  # the symbolic problem only (size studies, tests)
        return nlp  # type: ignore[return-value]
    base_opts = dict(opts or solver_options(solver, 200))
    slv = ca.nlpsol("mpc", solver, nlp, base_opts)
    warm = None
    if solver == "ipopt":
        warm = ca.nlpsol("mpc_warm", solver, nlp, {**base_opts, **WARM_IPOPT, **(warm_opts or {})})
    traj_fn = ca.Function("traj", [x, p], [ca.horzcat(*states), ca.horzcat(*[s[0] for s in samples]),
                                          ca.vertcat(*[s[1] for s in samples]),
                                          ca.vertcat(*[s[2] for s in samples])])
    cost_fn = ca.Function("cost", [x, p], [ca.vertcat(f, obs_cost, time_cost, osc, lam_cost)])
    return Nlp(lay, slv, np.array(lbg), np.array(ubg), traj_fn, cost_fn, solver,
               time.perf_counter() - t_build, warm)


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
