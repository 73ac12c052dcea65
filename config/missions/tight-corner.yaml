# The classic leader-follower (swarmpilot simulate --no-migration) cannot turn here within R_min;
# the migrating virtual leader can (see config/worlds/tight-corner.yaml).
version: 1
name: tight-corner
world: ../worlds/tight-corner.yaml
formation: ../formations/paper-4.yaml
start: {position_m: [2.0, 1.675, 1.2], yaw_deg: 0}
target: {position_m: [7.325, 5.8, 1.2], radius_m: 0.4}
sensing_range_m: 2.0
global_fix: {rate_hz: 1.0, sigma_m: 0.05}
# The shape may not compress here (lambda_min 1): with lambda 0.5 the narrowed formation would bend
# through the corner and the comparison would be about deformation, not about migration.
planner: {lambda_min: 1.0}
