# paper-10 (the paper's Fig. 8) scaled by 1.25: 0.5 m between stacked vehicles and 0.2 m between
# their surfaces, for flights by daemons on shared CPUs (see corridor-10-uwb.yaml).
version: 1
name: paper-10-wide
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.6875, q_m: 0.0, h_m: -0.25}
  - {id: 2, p_m: 0.6875, q_m: 0.0, h_m: 0.25}
  - {id: 3, p_m: 0.375, q_m: -0.5, h_m: 0.25}
  - {id: 4, p_m: 0.375, q_m: -0.5, h_m: -0.25}
  - {id: 5, p_m: 0.375, q_m: 0.5, h_m: 0.25}
  - {id: 6, p_m: 0.375, q_m: 0.5, h_m: -0.25}
  - {id: 7, p_m: 1.0, q_m: 0.5, h_m: 0.25}
  - {id: 8, p_m: 1.0, q_m: 0.5, h_m: -0.25}
  - {id: 9, p_m: 1.0, q_m: -0.5, h_m: 0.25}
  - {id: 10, p_m: 1.0, q_m: -0.5, h_m: -0.25}
