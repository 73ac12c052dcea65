# The corridor mission as flown by the daemons on the simulated PX4s (`swarmpilot sim run`): the same
# world, formation, start and target as corridor.yaml, with a 10 Hz / 2 cm absolute fix (a UWB or
# total-station system; the sitl sends it) standing in for the camera-based relative localization, which
# does not reach the daemons yet, and a stiffer shape (w_lambda 200: the planner narrows the formation
# only where the corridor needs it; at the default 20 the first plan squeezed it to lambda 0.55 at once)
# and the rear pair flying 0.35 m above the front pair (paper-4-stacked: corners compress the inner pair),
# at 0.7 m/s and 0.35 m/s^2 (at 1 m/s the outer followers overshot out of corners into walls in 4 of 7
# runs; at 0.7 m/s /tmp/srR1 and srR2 both reached the target cleanly).
# With corridor.yaml's 1 Hz / 5 cm fix the corrected estimate is ~5.5 cm rms, too coarse for paper-4's
# 0.15 m gaps (docs/ground_station.md).
version: 1
name: corridor
world: ../worlds/corridor.yaml
formation: ../formations/paper-4-stacked.yaml
start: {position_m: [1.6, 1.0, 1.2], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 1.2], radius_m: 0.4}
sensing_range_m: 2.0
global_fix: {rate_hz: 10.0, sigma_m: 0.02}
planner: {w_lambda: 200.0, v_h_max_m_s: 0.7, a_max_m_s2: 0.35}
