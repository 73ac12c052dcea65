# expect: formation-duplicate-id.yaml: followers[2].id: duplicate id 1 (also followers[0])
version: 1
name: dup
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
  - {id: 2, p_m: 0.5, q_m: -0.4, h_m: 0.0}
  - {id: 1, p_m: 0.9, q_m: 0.4, h_m: 0.2}
