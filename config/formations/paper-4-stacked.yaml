# paper-4 with the rear pair 0.35 m above the front pair (paper: 0.2 m). On an arc the inner pair's
# along-track gap shrinks (0.4 m -> ~0.28 m at R_min 1 m); with 0.2 m of height that left 0.04 m of
# clearance and flown vehicles touched in corners (/tmp/srL1, srM1); 0.35 m keeps them apart by height.
# p: arc length behind the virtual leader, q: lateral offset (left positive), h: height offset.
version: 1
name: paper-4-stacked
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
  - {id: 2, p_m: 0.5, q_m: -0.4, h_m: 0.0}
  - {id: 3, p_m: 0.9, q_m: 0.4, h_m: 0.35}
  - {id: 4, p_m: 0.9, q_m: -0.4, h_m: 0.35}
