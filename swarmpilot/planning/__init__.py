"""Pure MPC planner for the migrating virtual leader (CasADi)."""
