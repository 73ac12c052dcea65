version: 1
name: paper-10-long
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.6, q_m: 0.0, h_m: -0.2}
  - {id: 2, p_m: 0.6, q_m: 0.0, h_m: 0.2}
  - {id: 3, p_m: 0.3, q_m: -0.4, h_m: 0.2}
  - {id: 4, p_m: 0.3, q_m: -0.4, h_m: -0.2}
  - {id: 5, p_m: 0.3, q_m: 0.4, h_m: 0.2}
  - {id: 6, p_m: 0.3, q_m: 0.4, h_m: -0.2}
  - {id: 7, p_m: 0.9, q_m: 0.4, h_m: 0.2}
  - {id: 8, p_m: 0.9, q_m: 0.4, h_m: -0.2}
  - {id: 9, p_m: 0.9, q_m: -0.4, h_m: 0.2}
  - {id: 10, p_m: 0.9, q_m: -0.4, h_m: -0.2}
