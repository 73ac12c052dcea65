# A 1.35 m corridor with one 90-degree corner: wide enough for the 4-MAV formation to fly straight
# with the planner's hard clearance r_a = 0.25 m (0.8 m + 2 * 0.25 m = 1.3 m), too narrow to turn on
# an arc of the classic leader-follower's R_min = 1 m (that needs >= 1.40 m: the outer follower runs
# on R + 0.4, the inner one on R - 0.4 around the inner corner). Only a migration (stop, turn the
# virtual leader, go on) passes: the claim of the paper's Fig. 5, isolated.
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 8, 2.5]}
obstacles:
  - {id: start-cap, box: {min_m: [0.0, 0.8, 0], max_m: [0.2, 2.55, 2.5]}}
  - {id: s1-south,  box: {min_m: [0.0, 0.8, 0], max_m: [8.2, 1.0, 2.5]}}
  - {id: s1-north,  box: {min_m: [0.0, 2.35, 0], max_m: [6.65, 2.55, 2.5]}}
  - {id: s2-east,   box: {min_m: [8.0, 0.8, 0], max_m: [8.2, 7.0, 2.5]}}
  - {id: s2-west,   box: {min_m: [6.45, 2.35, 0], max_m: [6.65, 7.0, 2.5]}}
  - {id: end-cap,   box: {min_m: [6.45, 6.8, 0], max_m: [8.2, 7.0, 2.5]}}
