# expect: formation-too-close.yaml: followers:
# (followers 1 and 2 are 0.1 m apart, less than twice the vehicle radius)
version: 1
name: tight
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.05, h_m: 0.0}
  - {id: 2, p_m: 0.5, q_m: -0.05, h_m: 0.0}
