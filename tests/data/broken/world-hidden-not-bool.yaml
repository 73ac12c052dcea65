# expect: world-hidden-not-bool.yaml: obstacles[0].hidden: must be true or false, got str
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: late, box: {min_m: [8, 4, 0], max_m: [8.2, 6, 3]}, hidden: "yes"}
