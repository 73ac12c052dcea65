"""Symbolic (CasADi) leader model: exact arcs with a safe sinc, migration turns, smooth obstacle distance.

It mirrors formation.LeaderTrajectory (the numeric model); tests/unit/planning/test_model.py checks
that they agree.
"""

from __future__ import annotations

import casadi as ca

_TAYLOR_BELOW = 1e-3


def sinc(x):
    """Unnormalised sin(x)/x, NaN-free at 0 in value and derivatives (both branches are evaluated)."""
    small = ca.fabs(x) < _TAYLOR_BELOW
    safe = ca.if_else(small, 1.0, x)
    x2 = x * x
    return ca.if_else(small, 1.0 - x2 / 6.0 + x2 * x2 / 120.0, ca.sin(safe) / safe)


def turn(pos, phi, alpha, r_mig):
    """Migration (DESIGN 4) by alpha: pivot the leader about the envelope centre r_mig behind it.

    pos: 3-vector, phi: heading. Returns (pos, phi) after the turn; identity for alpha = 0.
    """
    psi = phi + alpha
    new = ca.vertcat(pos[0] + r_mig * (ca.cos(psi) - ca.cos(phi)),
                     pos[1] + r_mig * (ca.sin(psi) - ca.sin(phi)),
                     pos[2])
    return new, psi


def arc(pos, phi, v_h, v_v, omega, tau):
    """Constant inputs for tau: exact arc (chord v_h*tau*sinc(omega*tau/2) at phi + omega*tau/2)."""
    half = 0.5 * omega * tau
    chord = v_h * tau * sinc(half)
    new = ca.vertcat(pos[0] + chord * ca.cos(phi + half),
                     pos[1] + chord * ca.sin(phi + half),
                     pos[2] + v_v * tau)
    return new, phi + omega * tau


def smooth_polytope_distance(point, normals, offsets, beta):
    """Smooth signed distance of a 3-vector to the polytope {x: normals x <= offsets}.

    Log-sum-exp of the face slacks (the max of the half-space distances: exact inside and on
    faces, a lower bound near edges, never more than log(F)/beta above it). The running max is
    subtracted for stability; it cancels exactly in value and derivatives.
    normals: (F, 3) numeric or symbolic, offsets: (F,); padded faces use normal 0, offset 1e3.
    """
    slack = ca.mtimes(normals, point) - offsets
    m = ca.mmax(slack)
    return m + ca.log(ca.sum1(ca.exp(beta * (slack - m)))) / beta


def smooth_segment_distance(a, b, normals, offsets, beta, ref=None):
    """Smooth lower bound of the distance from the segment [a, b] to {x: normals x <= offsets}.

    Each face slack is linear along the segment, so its minimum is at an end: a smooth min of the
    two end slacks per face (never above the true min), then the smooth max over faces as in
    smooth_polytope_distance. The smooth min is written as sa - softplus(beta (sa - sb)) / beta,
    exact and overflow-free while the ends' slacks differ by less than 700 / beta (14 m at the
    default 50/m; a segment is one clearance sample long). ref: a number near the largest face
    slack (the planner passes it per pair as a parameter) used instead of the running max to keep
    the log-sum-exp in range; without min/max nodes the derivatives cost a third less. Exact as
    long as the largest slack stays within 700 / beta of ref (the solver moves points by far less).
    """
    sa = ca.mtimes(normals, a) - offsets
    sb = ca.mtimes(normals, b) - offsets
    smin = sa - ca.log1p(ca.exp(beta * (sa - sb))) / beta
    m = ca.mmax(smin) if ref is None else ref
    return m + ca.log(ca.sum1(ca.exp(beta * (smin - m)))) / beta
