"""Planner parameters: the mission's `planner:` section, validated, with units in the names."""

from __future__ import annotations

from pydantic import Field, model_validator

from swarmpilot.schema import Bool, Float, Int, Str, StrictModel


class PlannerParams(StrictModel):
    """Weights, radii, horizons and limits of the MPC (DESIGN 5). Every field can be overridden
    in a mission's `planner:` section; docs/configuration.md lists them."""

    c1: Float = Field(75.0, ge=0.0, description="turn penalty weight per maneuver (Table I), -")
    c_osc: Float = Field(1.0, ge=0.0, description="weight of input oscillation, -")
    n_steps: Int = Field(10, ge=1, le=200, description="N: control steps of fixed duration dt_s")
    dt_s: Float = Field(0.25, gt=0.0, le=5.0, description="duration of a control step, s")
    m_steps: Int = Field(12, ge=1, le=200, description="M: planning steps of variable duration")
    delta_min_s: Float = Field(0.1, gt=0.0, description="minimum duration of a planning step, s")
    delta_max_s: Float = Field(3.0, gt=0.0, description="maximum duration of a planning step, s")
    r_a_m: Float = Field(0.25, gt=0.0, description="hard clearance: vehicle centre to obstacle, m")
    r_s_m: Float = Field(0.6, gt=0.0, description="obstacle cost is zero beyond this clearance, m")
    r_min_m: Float | None = Field(None, gt=0.0, description="minimum turning radius, m (None: from shape)")
    rho_max: Float = Field(1.4, gt=1.0, description="max speed of the outer follower / leader speed")
    arc_separation_margin_m: Float = Field(0.05, ge=0.0, le=1.0, description="R_min (when r_min_m is None) "
                                           "is raised until steady arcs keep followers this much farther "
                                           "apart than the shape's minimum separation (and the narrowing "
                                           "is limited so that those arcs keep it too), m")
    shape_separation_margin_m: Float = Field(0.1, ge=0.0, le=1.0, description="the loop never narrows "
                                             "the shape below the formation's minimum separation plus "
                                             "this (tracking and estimation errors), m")
    lateral_rate_m_s: Float = Field(0.25, gt=0.0, le=5.0, description="the loop changes the followers' "
                                    "lateral offsets (narrowing or restoring the shape) at most this fast, m/s")
    lambda_min: Float = Field(0.5, gt=0.0, le=1.0, description="smallest lateral scale of the shape")
    v_h_max_m_s: Float = Field(1.0, gt=0.0, description="maximum horizontal leader speed, m/s")
    v_v_min_m_s: Float = Field(-0.5, le=0.0, description="minimum vertical leader speed, m/s")
    v_v_max_m_s: Float = Field(0.5, ge=0.0, description="maximum vertical leader speed, m/s")
    a_max_m_s2: Float = Field(0.5, gt=0.0, description="maximum horizontal leader acceleration, m/s^2")
    slot_speed_step_max_m_s: Float | None = Field(None, gt=0.0, description="largest step of a follower "
                                                 "slot's speed at a step of the path's curvature (C_curv: "
                                                 "a follower at lateral offset q moves at v (1 - q kappa)), "
                                                 "m/s (None: curvature steps unbounded, the paper's model)")
    max_turns: Int = Field(3, ge=0, le=8, description="most turning maneuvers in one plan")
    replan_period_s: Float = Field(0.5, gt=0.0, description="time between replans, s")
    w_obs: Float = Field(0.05, ge=0.0, description="weight of the obstacle term (sum over the NLP's "
                         "(follower, obstacle) pairs and samples), -")
    w_lambda: Float = Field(20.0, ge=0.0, description="weight of (1 - lambda)^2, the shape deformation, -")
    w_omega: Float = Field(0.2, ge=0.0, description="weight of omega changes inside the oscillation term, "
                           "s^2")
    beta_1_m: Float = Field(50.0, gt=0.0, description="sharpness of the smooth max over faces, 1/m")
    nlp_margin_m: Float = Field(0.01, ge=0.0, description="extra clearance inside the NLP over r_a, m")
    check_tol_m: Float = Field(0.02, ge=0.0, description="a plan passes the exact check at >= r_a - this, m")
    n_sub: Int = Field(3, ge=1, le=10, description="clearance samples per planning step")
    k_pairs: Int = Field(3, ge=1, le=40, description="nearest (follower, obstacle) pairs per sample in the "
                         "NLP")
    n_faces: Int = Field(3, ge=1, le=32, description="faces per obstacle in the NLP (largest slacks)")
    select_range_m: Float = Field(1.5, gt=0.0, description="obstacles farther than this from a guessed "
                                  "follower point stay out of the NLP, m")
    migration_eps_m: Float | None = Field(None, ge=0.0, description="leader margin outside the envelope "
                                          "sphere, m (None: the vehicle radius)")
    v_cruise_frac: Float = Field(0.8, gt=0.0, le=1.0, description="guess speed / v_h_max")
    corner_min_deg: Float = Field(40.0, gt=0.0, lt=180.0, description="global-path bends sharper than this "
                                  "are candidate turn places, deg")
    grid_resolution_m: Float = Field(0.1, gt=0.0, le=1.0, description="global-path grid cell, m")
    max_candidates: Int = Field(8, ge=1, le=64, description="most turn patterns solved in a cold replan")
    solver: Str = Field("ipopt", description="CasADi NLP plugin: ipopt, sqpmethod, feasiblesqpmethod")
    reuse_tol_m: Float = Field(0.02, ge=0.0, description="a warm replan keeps the rest of the previous "
                               "plan without solving when nothing changed and the leader is within this of "
                               "it, m (0: always solve)")
    warm_shift: Bool = Field(True, description="a warm replan restarts the solver at the previous solution "
                             "shifted exactly on its own step grid, with its multipliers (False: the "
                             "previous plan re-gridded on its knots, the solver started cold there)")
    max_iter: Int = Field(200, ge=5, le=3000, description="iteration limit of one NLP solve")
    max_solve_s: Float = Field(0.0, ge=0.0, description="wall-clock budget of one replan, s: once it is "
                               "spent and a safe plan was found, no further turn pattern is tried (0: no "
                               "budget, so simulate and eval stay deterministic; the planner service "
                               "flies with 2 s)")

    @model_validator(mode="after")
    def _check_order(self) -> PlannerParams:
        if self.delta_max_s < self.delta_min_s:
            raise ValueError("delta_max_s must be >= delta_min_s")
        if self.r_s_m <= self.r_a_m:
            raise ValueError("r_s_m must be greater than r_a_m")
        if self.solver not in ("ipopt", "sqpmethod", "feasiblesqpmethod"):
            raise ValueError(f"solver must be ipopt, sqpmethod or feasiblesqpmethod, got {self.solver!r}")
        return self
