"""The MPC's nonlinear program (DESIGN 5) with a fixed structure: patterns and obstacles are data.

Decision vector x = [w_1 .. w_{N+M}, delta_{N+1} .. delta_{N+M}, lambda] with w_k = [v_v, v_h, omega,
alpha]. The turn pattern enters only through the variable bounds (a turn step has v_h = omega = 0 and
free alpha; every other step has alpha = 0), and the obstacles nearest to each sample enter as
parameters (face normals and offsets), so one compiled solver serves every replan of a mission.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from swarmpilot.planning.model import arc, smooth_segment_distance, turn

#: A padded face: zero normal, slack -1e3, contributes exp(-huge) = 0 to the log-sum-exp.
PAD_OFFSET = 1.0e3
#: An unused obstacle slot: one face with slack +1e3 (distance 1 km), inactive everywhere.
FAR_OFFSET = -1.0e3
#: Constraint relaxation for (sample, follower) pairs that the follower never reaches, m.
RELAX_M = 10.0


@dataclass(frozen=True)
class Layout:
    """Sizes that fix the NLP structure (one compiled solver per layout)."""

    n_ctrl: int       # N: control steps of dt
    n_plan: int       # M: planning steps of variable delta
    n_fol: int        # followers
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
        return 9 * self.n_steps + self.n_plan + 1

    def sample_steps(self) -> tuple[np.ndarray, np.ndarray]:
        """(S,) step index and (S,) fraction of the step at which each clearance sample sits."""
        steps = list(range(self.n_ctrl))
        frac = [1.0] * self.n_ctrl
        for j in range(self.n_plan):
            for i in range(self.n_sub):
                steps.append(self.n_ctrl + j)
                frac.append((i + 1) / self.n_sub)
        return np.array(steps), np.array(frac)


# Parameter vector layout: name -> size (ordered).
def param_sizes(lay: Layout) -> list[tuple[str, int]]:
    return [
        ("x0", 4), ("v_now", 1), ("r_mig", 1), ("r_min", 1), ("a_max", 1), ("dt", 1),
        ("o", 2 * lay.n_fol), ("h", lay.n_fol), ("target", 3), ("r_target", 1),
        ("bmin", 3), ("bmax", 3), ("m_xy", 1), ("h_lo", 1), ("h_hi", 1),
        ("r_a", 1), ("r_s", 1), ("w_obs", 1), ("c_osc", 1), ("w_omega", 1), ("w_lam", 1),
        ("pair_w", lay.n_samples * lay.k_pairs * lay.n_fol),
        ("pair_obs", lay.n_samples * lay.k_pairs * lay.n_faces * 4),
        ("pair_act", lay.n_samples * lay.k_pairs), ("seg_on", lay.n_samples),
    ]


def pack_params(lay: Layout, values: dict[str, np.ndarray | float]) -> np.ndarray:
    out = []
    for name, size in param_sizes(lay):
        v = np.asarray(values[name], dtype=float).reshape(-1)
        if v.size != size:
            raise ValueError(f"parameter {name}: expected {size} values, got {v.size}")
        out.append(v)
    return np.concatenate(out)


@dataclass
class Nlp:
    """The built problem: symbolic functions and the solver for one layout."""

    layout: Layout
    solver: ca.Function
    lbg: np.ndarray
    ubg: np.ndarray
    traj_fn: ca.Function   # (x, p) -> (states (5, N+M+1), sample positions (3, S), headings, A)
    clear_fn: ca.Function  # (x, p) -> smooth distances (S*n*K,)
    cost_fn: ca.Function   # (x, p) -> [total, obstacle, time, oscillation, lambda]
    solver_name: str


def unpack_x(lay: Layout, x):
    """x -> (W (N+M) x 4 inputs, X (N+M) x 5 states after each step, delta (M,), lambda)."""
    ns = lay.n_steps
    blk = x[:9 * ns]
    if isinstance(x, np.ndarray):
        b = blk.reshape(ns, 9)
        return b[:, :4], b[:, 4:], x[9 * ns:9 * ns + lay.n_plan], x[9 * ns + lay.n_plan]
    W = [blk[9 * k:9 * k + 4] for k in range(ns)]
    X = [blk[9 * k + 4:9 * k + 9] for k in range(ns)]
    return W, X, x[9 * ns:9 * ns + lay.n_plan], x[9 * ns + lay.n_plan]


def pack_x(lay: Layout, W: np.ndarray, X: np.ndarray, delta: np.ndarray, lam: float) -> np.ndarray:
    return np.concatenate([np.hstack([W, X]).reshape(-1), np.asarray(delta, float), [float(lam)]])


def build(lay: Layout, beta: float, solver: str = "ipopt", opts: dict | None = None) -> Nlp:
    """Build the multiple-shooting NLP for `lay` with a CasADi plugin (ipopt, sqpmethod, ...).

    States X_k = (x, y, z, phi, A) after each step are variables tied by gap constraints
    X_{k+1} - F(X_k, w_k) = 0 (A is the cumulative turn), so every clearance term depends on one
    step only and the Jacobian and Hessian stay sparse.
    """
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
    g, lbg, ubg = [], [], []

    def leq(expr):  # expr <= 0
        g.append(expr)
        lbg.append(-np.inf)
        ubg.append(0.0)

    prev_state = ca.vertcat(P["x0"], 0)
    states = [prev_state]
    samples_pos, samples_phi, samples_A = [], [], []
    step_ids, fracs = lay.sample_steps()
    for k in range(lay.n_steps):
        vv, vh, om, al = W[k][0], W[k][1], W[k][2], W[k][3]
        pos, phi, A = prev_state[0:3], prev_state[3], prev_state[4]
        pos_t, phi_t = turn(pos, phi, al, r_mig)
        A_t = A + al
        for s in np.nonzero(step_ids == k)[0]:
            sp, sphi = arc(pos_t, phi_t, vh, vv, om, taus[k] * float(fracs[s]))
            samples_pos.append(sp)
            samples_phi.append(sphi)
            samples_A.append(A_t)
        pos_e, phi_e = arc(pos_t, phi_t, vh, vv, om, taus[k])
        g.append(X[k] - ca.vertcat(pos_e, phi_e, A_t))  # gap constraint, exactly as fatrop wants it
        lbg += [0.0] * 5
        ubg += [0.0] * 5
        prev_state = X[k]
        states.append(X[k])

    # C_inputs: |omega| <= v_h / R_min.
    for k in range(lay.n_steps):
        leq(W[k][2] * P["r_min"][0] - W[k][1])
        leq(-W[k][2] * P["r_min"][0] - W[k][1])
    # C_acc with the corrected indexing: the change into step k is bounded by a_max * tau_k.
    prev = P["v_now"][0]
    for k in range(lay.n_steps):
        dv = W[k][1] - prev
        leq(dv - P["a_max"][0] * taus[k])
        leq(-dv - P["a_max"][0] * taus[k])
        prev = W[k][1]
    # C_target.
    d_end = states[-1][0:3] - P["target"]
    leq(ca.dot(d_end, d_end) - P["r_target"][0] ** 2)
    # World bounds (floor and ceiling with the formation's height spread).
    for sp in samples_pos:
        leq(sp[0] - (P["bmax"][0] - P["m_xy"][0]))
        leq((P["bmin"][0] + P["m_xy"][0]) - sp[0])
        leq(sp[1] - (P["bmax"][1] - P["m_xy"][0]))
        leq((P["bmin"][1] + P["m_xy"][0]) - sp[1])
        leq(sp[2] + P["h_hi"][0] - P["bmax"][2])
        leq(P["bmin"][2] - (sp[2] + P["h_lo"][0]))
    # Clearance: at each sample, k_pairs (follower, obstacle) pairs chosen outside (one-hot weights
    # pick the follower). The distance is a lower bound for the whole segment from the previous
    # sample: per face the smooth min of the two end slacks (slack is linear along a segment), then
    # the smooth max over faces. seg_on = 0 (after a turn) reduces it to the end point.
    o = ca.reshape(P["o"], 2, lay.n_fol)
    dists = []
    obs_cost = ca.SX(0)
    r_a, r_s = P["r_a"][0], P["r_s"][0]
    F, K, n = lay.n_faces, lay.k_pairs, lay.n_fol
    pts_prev = None
    start_left = ca.vertcat(-ca.sin(P["x0"][3]), ca.cos(P["x0"][3]), 0)
    q_start = lam * o[1, :].T
    for s, (sp, sphi, sA) in enumerate(zip(samples_pos, samples_phi, samples_A, strict=True)):
        left = ca.vertcat(-ca.sin(sphi), ca.cos(sphi), 0)
        q_all = lam * (-ca.sin(sA) * o[0, :].T + ca.cos(sA) * o[1, :].T)  # (n,)
        on = P["seg_on"][s]
        for kk in range(K):
            j = s * K + kk
            w = P["pair_w"][j * n:(j + 1) * n]
            q_b = ca.dot(w, q_all)
            h = ca.dot(w, P["h"])
            pt_b = sp + q_b * left + ca.vertcat(0, 0, h)
            if s == 0:
                pt_a0 = P["x0"][0:3] + ca.dot(w, q_start) * start_left + ca.vertcat(0, 0, h)
            else:
                sp0, sphi0, sA0 = samples_pos[s - 1], samples_phi[s - 1], samples_A[s - 1]
                q_a = lam * ca.dot(w, -ca.sin(sA0) * o[0, :].T + ca.cos(sA0) * o[1, :].T)
                pt_a0 = sp0 + q_a * ca.vertcat(-ca.sin(sphi0), ca.cos(sphi0), 0) + ca.vertcat(0, 0, h)
            pt_a = on * pt_a0 + (1 - on) * pt_b
            base = j * F * 4
            blk = ca.reshape(P["pair_obs"][base:base + 4 * F], 4, F).T  # (F, 4): nx ny nz b
            d = smooth_segment_distance(pt_a, pt_b, blk[:, 0:3], blk[:, 3], beta)
            a_si = P["pair_act"][j]
            dists.append(d)
            leq(r_a - d - RELAX_M * (1 - a_si))
            pen = ca.fmax(r_s - d, 0) / ca.fmax(d - r_a, 0.02)
            obs_cost = obs_cost + a_si * pen * pen
    del pts_prev
    obs_cost = P["w_obs"][0] * obs_cost / lay.n_fol

    time_cost = ca.sum1(delta)
    osc = ca.SX(0)
    for k in range(lay.n_steps - 1):
        d = W[k + 1] - W[k]
        osc = osc + d[0] ** 2 + d[1] ** 2 + P["w_omega"][0] * d[2] ** 2
    osc = P["c_osc"][0] * osc
    lam_cost = P["w_lam"][0] * (1 - lam) ** 2
    f = obs_cost + time_cost + osc + lam_cost

    gv = ca.vertcat(*g)
    nlp = {"x": x, "p": p, "f": f, "g": gv}
    o_all = dict(opts or {})
    if solver == "ipopt":
        base = {"expand": True, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": 300, "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4,
                "ipopt.acceptable_iter": 5, "ipopt.mu_strategy": "adaptive",
                "ipopt.linear_solver": "mumps"}
    elif solver in ("sqpmethod", "feasiblesqpmethod"):
        base = {"expand": True, "print_time": False, "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                "max_iter": 100, "error_on_fail": False}
        if solver == "sqpmethod":
            base.update({"print_header": False, "print_iteration": False})
    else:
        base = {"expand": True, "print_time": False}
    base.update(o_all)
    slv = ca.nlpsol("mpc", solver, nlp, base)
    traj_fn = ca.Function("traj", [x, p], [ca.horzcat(*states), ca.horzcat(*samples_pos),
                                          ca.vertcat(*samples_phi), ca.vertcat(*samples_A)])
    clear_fn = ca.Function("clear", [x, p], [ca.vertcat(*dists)])
    cost_fn = ca.Function("cost", [x, p], [ca.vertcat(f, obs_cost, time_cost, osc, lam_cost)])
    return Nlp(lay, slv, np.array(lbg), np.array(ubg), traj_fn, clear_fn, cost_fn, solver)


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
