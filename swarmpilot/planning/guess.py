"""Initial guesses for the NLP: a step plan (turns and end points) from the global path or from the
previous plan shifted to now, turned into inputs by chasing each end point with an exact arc."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmpilot.formation.mathutil import sinc_unnormalised, wrap_angle


@dataclass(frozen=True)
class Step:
    """One transition of a guess: a turn (hover, heading becomes heading_out) or a move to target."""

    turn: bool
    tau_s: float
    target_m: np.ndarray | None = None
    heading_out_rad: float = 0.0


def legs_from_path(p0: np.ndarray, poly_xy: np.ndarray, z_target: float,
                   corners: list[tuple[int, int, np.ndarray, float]], r_mig: float
                   ) -> tuple[list[np.ndarray], list[float]]:
    """Leader legs (polylines, (L, 3)) split at the given corners, and the heading after each turn.

    At a turn corner V the leader stops at V + r*dir_in (envelope centre on V) and resumes from
    V + r*dir_out. z goes linearly from p0's height to z_target along the path.
    """
    poly = np.asarray(poly_xy, float).copy()
    poly[0] = p0[:2]
    seg = np.hypot(*np.diff(poly, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = max(cum[-1], 1e-9)

    def z_at(arc: float) -> float:
        return float(p0[2] + (z_target - p0[2]) * min(max(arc / total, 0.0), 1.0))

    legs: list[np.ndarray] = []
    heads: list[float] = []
    cur = [np.array([p0[0], p0[1], p0[2]])]
    k_next = 1
    for k1, k2, v, _ang in corners:
        din = poly[k1] - poly[k1 - 1]
        din /= max(np.hypot(*din), 1e-12)
        dout = poly[k2 + 1] - poly[k2]
        dout /= max(np.hypot(*dout), 1e-12)
        arc_v = cum[k1]
        for k in range(k_next, k1):
            cur.append(np.array([poly[k][0], poly[k][1], z_at(cum[k])]))
        stop = v + r_mig * din
        cur.append(np.array([stop[0], stop[1], z_at(arc_v)]))
        legs.append(np.array(cur))
        heads.append(math.atan2(dout[1], dout[0]))
        start = v + r_mig * dout
        cur = [np.array([start[0], start[1], z_at(arc_v)])]
        k_next = k2 + 1
        # skip outgoing vertices the leader has already passed
        while k_next < len(poly) - 1 and np.dot(poly[k_next] - start, dout) <= 0.05:
            k_next += 1
    for k in range(k_next, len(poly)):
        cur.append(np.array([poly[k][0], poly[k][1], z_at(cum[k])]))
    legs.append(np.array(cur))
    return legs, heads


def _leg_length(leg: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(leg[:, :2], axis=0), axis=1))])


def _point_at(leg: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    s = min(max(s, 0.0), cum[-1])
    j = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(leg) - 2)) if len(leg) > 1 else 0
    if len(leg) == 1:
        return leg[0].copy()
    d = cum[j + 1] - cum[j]
    f = 0.0 if d <= 1e-12 else (s - cum[j]) / d
    return leg[j] + f * (leg[j + 1] - leg[j])


def cold_steps(legs: list[np.ndarray], heads: list[float], n_ctrl: int, n_plan: int, v_now: float,
               dt: float, v_cruise: float, a_max: float, delta_min: float, delta_max: float
               ) -> list[Step] | None:
    """Steps that follow the legs with a braking profile before each turn; None if M is too short."""
    steps: list[Step] = []
    cums = [_leg_length(leg) for leg in legs]
    j, s, v = 0, 0.0, v_now
    n_legs = len(legs)
    for _ in range(n_ctrl):
        L = cums[j][-1]
        if s >= L - 1e-6 and j < n_legs - 1:
            steps.append(Step(True, dt, heading_out_rad=heads[j]))
            j, s, v = j + 1, 0.0, 0.0
            continue
        rem = L - s
        v_new = min(v_cruise, v + a_max * dt)
        if j < n_legs - 1:
            v_new = min(v_new, math.sqrt(2.0 * a_max * max(rem, 0.0)) + 0.5 * a_max * dt)
        s = min(L, s + v_new * dt)
        v = v_new if s < L else 0.0
        steps.append(Step(False, dt, target_m=_point_at(legs[j], cums[j], s)))
    # planning horizon
    portions = []
    for jj in range(j, n_legs):
        start = s if jj == j else 0.0
        portions.append((jj, start, cums[jj][-1]))
    n_turns = n_legs - 1 - j
    avail = n_plan - n_turns
    lens = np.array([b - a for _, a, b in portions])
    moving = [k for k in range(len(portions)) if lens[k] > 1e-3]
    if avail < max(len(moving), 0):
        return None
    alloc = np.zeros(len(portions), dtype=int)
    if moving:
        tot = lens[moving].sum()
        for k in moving:
            alloc[k] = max(1, int(round(avail * lens[k] / tot)))
        while alloc.sum() > avail:
            k = max(moving, key=lambda m: alloc[m] if alloc[m] > 1 else -1)
            alloc[k] -= 1
        while alloc.sum() < avail:
            k = max(moving, key=lambda m: lens[m] / alloc[m])
            alloc[k] += 1
    spare = avail - int(alloc.sum())  # only when nothing is left to move: hover steps
    v_prev = v
    for k, (jj, a, b) in enumerate(portions):
        n = int(alloc[k])
        for i in range(n):
            piece = (b - a) / n
            tau = max(piece / v_cruise, delta_min)
            if v_prev < 1e-6 or i == 0 and k > 0:
                tau = max(tau, math.sqrt(piece / a_max))
            tau = min(tau, delta_max)
            steps.append(Step(False, tau, target_m=_point_at(legs[jj], cums[jj], a + (i + 1) * piece)))
            v_prev = piece / tau
        if jj < n_legs - 1:
            steps.append(Step(True, min(max(delta_min, v_prev / a_max), delta_max), heading_out_rad=heads[jj]))
            v_prev = 0.0
    end = legs[-1][-1] if not steps or steps[-1].target_m is None else steps[-1].target_m
    for _ in range(spare):
        steps.append(Step(False, delta_min, target_m=np.array(end)))
    return steps


def warm_steps(prev, now_s: float, n_ctrl: int, n_plan: int, dt: float, delta_min: float) -> list[Step]:
    """The previous plan (a formation.LeaderTrajectory) shifted to now_s, on the new step grid."""
    segs = prev.segments
    kt = prev.knot_times_s
    pphi = [float(prev.knot_headings_rad[j]) + sg.alpha_rad for j, sg in enumerate(segs)]  # after its turn
    turns = [(float(kt[j]), float(pphi[j])) for j, sg in enumerate(segs) if sg.alpha_rad != 0.0]
    steps: list[Step] = []
    t = now_s
    used = set()
    for _ in range(n_ctrl):
        t1 = t + dt
        hit = [i for i, (tm, _) in enumerate(turns) if i not in used and tm < t1 - 1e-6 and tm >= now_s - 1e-6]
        if hit:
            used.add(hit[0])
            steps.append(Step(True, dt, heading_out_rad=turns[hit[0]][1]))
        else:
            steps.append(Step(False, dt, target_m=prev.state_at(t1).pos_map_m))
        t = t1
    t_c = t
    plan: list[Step] = []
    carry = 0.0
    for j, sg in enumerate(segs):
        t_a, t_b = float(kt[j]), float(kt[j + 1])
        if t_b <= t_c + 1e-6:
            continue
        if sg.alpha_rad != 0.0 and t_a >= t_c - 1e-6:
            plan.append(Step(True, max(t_b - t_a, delta_min), heading_out_rad=float(pphi[j])))
            continue
        tau = t_b - max(t_a, t_c) + carry
        if tau < delta_min:
            carry = tau
            continue
        carry = 0.0
        plan.append(Step(False, tau, target_m=prev.state_at(t_b - 1e-9).pos_map_m))
    while len(plan) > n_plan:  # merge the two shortest adjacent moves
        best, k_best = None, -1
        for k in range(len(plan) - 1):
            if not plan[k].turn and not plan[k + 1].turn:
                d = plan[k].tau_s + plan[k + 1].tau_s
                if best is None or d < best:
                    best, k_best = d, k
        if k_best < 0:
            break
        a, b = plan[k_best], plan[k_best + 1]
        plan[k_best:k_best + 2] = [Step(False, a.tau_s + b.tau_s, target_m=b.target_m)]
    t_start = {}
    tt = t_c
    for k, st in enumerate(plan):
        t_start[k] = tt
        tt += st.tau_s
    while len(plan) < n_plan:
        moves = [k for k, st in enumerate(plan) if not st.turn]
        if not moves:
            end = prev.state_at(prev.end_time_s).pos_map_m
            plan.append(Step(False, delta_min, target_m=end))
            continue
        k = max(moves, key=lambda m: plan[m].tau_s)
        st = plan[k]
        ts = sum(p.tau_s for p in plan[:k]) + t_c
        half = 0.5 * st.tau_s
        mid = prev.state_at(ts + half).pos_map_m
        plan[k:k + 1] = [Step(False, half, target_m=mid), Step(False, half, target_m=st.target_m)]
    return steps + plan[:n_plan]


def chase(steps: list[Step], pos0: np.ndarray, phi0: float, r_mig: float, v_bounds: tuple[float, float],
          v_h_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inputs W (K, 4) [v_v, v_h, omega, alpha], durations (K,), turn flags (K,) reaching each target,
    and the states X (K, 5) [x, y, z, phi, cumulative turn] after each step."""
    pos = np.asarray(pos0, float).copy()
    phi = float(phi0)
    n = len(steps)
    W = np.zeros((n, 4))
    taus = np.array([st.tau_s for st in steps])
    flags = np.array([st.turn for st in steps])
    X = np.zeros((n, 5))
    A = 0.0
    for k, st in enumerate(steps):
        tau = st.tau_s
        if st.turn:
            alpha = wrap_angle(st.heading_out_rad - phi)
            psi = phi + alpha
            pos[0] += r_mig * (math.cos(psi) - math.cos(phi))
            pos[1] += r_mig * (math.sin(psi) - math.sin(phi))
            phi = psi
            A += alpha
            W[k] = (0.0, 0.0, 0.0, alpha)
            X[k] = (*pos, phi, A)
            continue
        d = st.target_m - pos
        chord = math.hypot(d[0], d[1])
        vv = float(np.clip(d[2] / tau, v_bounds[0], v_bounds[1]))
        if chord < 1e-6:
            vh, om = 0.0, 0.0
        else:
            delta = 2.0 * wrap_angle(math.atan2(d[1], d[0]) - phi)
            delta = float(np.clip(delta, -2.8, 2.8))
            vh = min(chord / (tau * sinc_unnormalised(0.5 * delta)), 1.5 * v_h_max)
            om = delta / tau
        half = 0.5 * om * tau
        ch = vh * tau * sinc_unnormalised(half)
        pos = pos + np.array([ch * math.cos(phi + half), ch * math.sin(phi + half), vv * tau])
        phi += om * tau
        W[k] = (vv, vh, om, 0.0)
        X[k] = (*pos, phi, A)
    return W, taus, flags, X
