# expect: formation-p-not-positive.yaml: followers[1].p_m: must be > 0.0, got -0.2
version: 1
name: behind
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
  - {id: 2, p_m: -0.2, q_m: -0.4, h_m: 0.0}
