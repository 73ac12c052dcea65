"""Planner parameters: the mission's `planner:` section, validated, with units in the names."""

from __future__ import annotations

from pydantic import Field, model_validator

from swarmpilot.schema import Float, Int, StrictModel


class PlannerParams(StrictModel):
    """Weights, radii, horizons and limits of the MPC (DESIGN 5). Every field can be overridden
    in a mission's `planner:` section; docs/configuration.md lists them."""

    c1: Float = Field(75.0, ge=0.0, description="turn penalty weight per maneuver (Table I), -")
    c_osc: Float = Field(1.0, ge=0.0, description="weight of input oscillation, -")
    n_steps: Int = Field(10, ge=1, le=200, description="N: control steps of fixed duration dt_s")
    dt_s: Float = Field(0.25, gt=0.0, le=5.0, description="duration of a control step, s")
    m_steps: Int = Field(10, ge=1, le=200, description="M: planning steps of variable duration")
    delta_min_s: Float = Field(0.1, gt=0.0, description="minimum duration of a planning step, s")
    delta_max_s: Float = Field(5.0, gt=0.0, description="maximum duration of a planning step, s")
    r_a_m: Float = Field(0.25, gt=0.0, description="hard clearance: vehicle centre to obstacle, m")
    r_s_m: Float = Field(0.6, gt=0.0, description="obstacle cost is zero beyond this clearance, m")
    r_min_m: Float | None = Field(None, gt=0.0, description="minimum turning radius, m (None: from shape)")
    rho_max: Float = Field(1.4, gt=1.0, description="max speed of the outer follower / leader speed")
    lambda_min: Float = Field(0.5, gt=0.0, le=1.0, description="smallest lateral scale of the shape")
    v_h_max_m_s: Float = Field(1.0, gt=0.0, description="maximum horizontal leader speed, m/s")
    v_v_min_m_s: Float = Field(-0.5, le=0.0, description="minimum vertical leader speed, m/s")
    v_v_max_m_s: Float = Field(0.5, ge=0.0, description="maximum vertical leader speed, m/s")
    a_max_m_s2: Float = Field(0.5, gt=0.0, description="maximum horizontal leader acceleration, m/s^2")
    max_turns: Int = Field(2, ge=0, le=8, description="most turning maneuvers in one plan")
    replan_period_s: Float = Field(0.5, gt=0.0, description="time between replans, s")

    @model_validator(mode="after")
    def _check_order(self) -> PlannerParams:
        if self.delta_max_s < self.delta_min_s:
            raise ValueError("delta_max_s must be >= delta_min_s")
        if self.r_s_m <= self.r_a_m:
            raise ValueError("r_s_m must be greater than r_a_m")
        return self
