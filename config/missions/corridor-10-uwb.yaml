# corridor-10 as flown by the daemons on the simulated PX4s (`swarmpilot sim run`): the same world,
# start and target as corridor-10.yaml, the formation paper-10-wide (paper-10 scaled by 1.25) and
# corridor-uwb's flight settings: a
# 10 Hz / 2 cm absolute fix standing in for the relative localization (with corridor-10.yaml's 1 Hz /
# 5 cm fix the corrected estimate is ~5.5 cm rms, too coarse for paper-10's 0.3-0.4 m spacing),
# w_lambda 200, corridor-10.yaml's arc_separation_margin_m 0.10 (planned slots >= 0.40 m apart on
# arcs), and slower than corridor.yaml: 0.5 m/s, 0.25 m/s^2, r_a 0.30 m (at 0.7 m/s a front follower
# trailing its slot by 0.2 m while accelerating met the one behind it at 9 s, /tmp/s10i; at 0.5 m/s
# with r_a 0.25 an outer follower hit s2-east after the first corner, s10j). Fly it with
# `sim run --camera-rate 0 --candidates gcs`: ten daemons fusing camera frames on two cores were
# starved (ticks 0.3-0.7 s apart, /tmp/srT1, srT2), and a second planner candidate warming up beside
# the first doubled the wait for the first plan (45-80 s). paper-10 leaves 0.10 m between stacked
# vehicles' surfaces; with ten daemons on two cores running their loops at 4-8 Hz the corner pairs
# met at 0.30 m in every run (/tmp/s10i..s10t, s11a, s11b); paper-10-wide leaves 0.20 m.
version: 1
name: corridor-10
world: ../worlds/corridor-10.yaml
formation: ../formations/paper-10-wide.yaml
start: {position_m: [1.8, 1.1, 1.25], yaw_deg: 0}
target: {position_m: [12.6, 5.1, 1.25], radius_m: 0.4}
sensing_range_m: 2.0
global_fix: {rate_hz: 10.0, sigma_m: 0.02}
planner: {w_lambda: 200.0, v_h_max_m_s: 0.5, a_max_m_s2: 0.25, r_a_m: 0.3, arc_separation_margin_m: 0.10}
