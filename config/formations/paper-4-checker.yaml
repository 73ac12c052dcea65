# paper-4 with a checkerboard of heights: followers 1 and 4 at the leader's height, 2 and 3 0.35 m
# above. Every lateral pair and every same-side pair then differs by 0.35 m in height, so a shape
# narrowed for a door (lambda 0.5: the pairs 0.40 m apart laterally) keeps them apart by height; in
# sim run office the paper-4-stacked front pair touched at lambda 0.5 (/tmp/srO2).
# p: arc length behind the virtual leader, q: lateral offset (left positive), h: height offset.
version: 1
name: paper-4-checker
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
  - {id: 2, p_m: 0.5, q_m: -0.4, h_m: 0.35}
  - {id: 3, p_m: 0.9, q_m: 0.4, h_m: 0.35}
  - {id: 4, p_m: 0.9, q_m: -0.4, h_m: 0.0}
