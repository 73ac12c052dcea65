# expect: formation-missing-key.yaml: vehicle_radius_m: required key is missing
version: 1
name: noradius
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
