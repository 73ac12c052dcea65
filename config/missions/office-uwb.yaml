# The office mission as flown by the daemons on the simulated PX4s (`swarmpilot sim run`): office.yaml's
# world, start and target with corridor-uwb's flight settings (a 10 Hz / 2 cm absolute fix standing in
# for the relative localization, w_lambda 200, 0.7 m/s and 0.35 m/s^2) and the checkerboard stack
# (paper-4-checker), which keeps the door-narrowed shape apart by height.
version: 1
name: office
world: ../worlds/office.yaml
formation: ../formations/paper-4-checker.yaml
start: {position_m: [1.8, 4.0, 1.2], yaw_deg: 0}
target: {position_m: [12.5, 3.0, 1.2], radius_m: 0.5}
sensing_range_m: 2.0
global_fix: {rate_hz: 10.0, sigma_m: 0.02}
planner: {w_lambda: 200.0, v_h_max_m_s: 0.7, a_max_m_s2: 0.35}
